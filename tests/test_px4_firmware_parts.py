"""The parts of ``flightops sim px4 --firmware`` checked without a PX4 build: the motor layout against PX4's
allocation convention, the sensors against physics and the standard atmosphere, the ground link's frame
filter, and the lockstep loop against a stand-in ``bin/px4`` (a script answering HIL_SENSOR with
HIL_ACTUATOR_CONTROLS at the hover output: the vehicle must hover)."""

from __future__ import annotations

import math
import os
import socket
import stat
import sys
import textwrap
import time

import numpy as np
import pytest

from flightops.errors import InputError
from flightops.sim.px4.geo import GeoOrigin
from flightops.sim.px4_firmware import sensors as hil
from flightops.sim.px4_firmware.bridge import FirmwarePx4, MotorLayout
from flightops.sim.px4_firmware.ground_link import split_frames, without_state
from flightops.sim.px4_firmware.process import find_build
from flightops.vehicle.profiles import get_profile


def _px4_torques(params: dict, outputs) -> np.ndarray:
    """PX4's control allocation read the way its rotor effectiveness defines it, written here from the
    parameters alone: rotor j at (PX, PY) in FRD pushes -z with thrust T_j, giving the moment r x (0, 0, -T)
    plus the yaw moment KM T (positive KM: a counter-clockwise rotor, a clockwise (positive FRD) reaction)."""
    torque = np.zeros(3)
    for j, thrust in enumerate(outputs):
        r = np.array([params[f"CA_ROTOR{j}_PX"], params[f"CA_ROTOR{j}_PY"], 0.0])
        torque += np.cross(r, [0.0, 0.0, -thrust]) + np.array([0.0, 0.0, params[f"CA_ROTOR{j}_KM"] * thrust])
    return torque


@pytest.mark.parametrize("name", ["px4_x500", "paper", "crazyflie21"])
def test_motor_layout_gives_px4_the_torques_our_rotors_make(name):
    profile = get_profile(name)
    layout = MotorLayout.for_profile(profile)
    params = layout.parameters()
    assert sorted(layout.order) == [0, 1, 2, 3]
    rng = np.random.default_rng(7)
    allocation = profile.rotors.allocation()  # ours: [T, tx, ty, tz] in FLU from thrusts in our order
    for _ in range(20):
        px4_thrusts = rng.uniform(0.0, 1.0, 4)
        ours = np.zeros(4)
        ours[list(layout.order)] = px4_thrusts
        wrench = allocation @ ours
        flu_torque = wrench[1:]
        frd_torque = np.array([flu_torque[0], -flu_torque[1], -flu_torque[2]])
        np.testing.assert_allclose(_px4_torques(params, px4_thrusts), frd_torque, atol=1e-3)


def test_motor_layout_hover_output_holds_the_weight():
    profile = get_profile("px4_x500")
    layout = MotorLayout.for_profile(profile)
    hover = layout.parameters()["MPC_THR_HOVER"]
    total = layout.rotor_thrusts([hover] * 4).sum()
    assert total == pytest.approx(profile.mass * 9.81, rel=1e-3)
    assert np.all(layout.rotor_thrusts([float("nan")] * 4) == 0.0)


def test_imu_at_rest_and_turned():
    sensors = hil.HilSensors(GeoOrigin(), np.random.default_rng(0), None, field_ned=np.array([0.2, 0.01, 0.43]))
    rest = sensors.imu(0.004, 0.004, [0, 0, 0], [0, 0, 0], [1, 0, 0, 0], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(rest.accelerometer, [0, 0, -hil.PX4_GRAVITY])
    np.testing.assert_allclose(rest.gyroscope, [0.1, -0.2, -0.3])  # FLU rates -> FRD
    np.testing.assert_allclose(rest.magnetometer, [0.01, -0.2, 0.43])  # nose east: north is to the left
    north = sensors.imu(0.008, 0.004, [0, 0, 0], [0, 0, 0], [math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)],
                        [0, 0, 0])
    np.testing.assert_allclose(north.magnetometer, [0.2, 0.01, 0.43], atol=1e-12)  # nose north: the NED field
    climbing = sensors.imu(0.012, 0.004, [0, 0, 0], [0, 0, 0.04], [1, 0, 0, 0], [0, 0, 0])
    assert climbing.accelerometer[2] == pytest.approx(-hil.PX4_GRAVITY - 10.0)  # 0.04 m/s in 4 ms: 10 m/s^2 up


def test_barometer_follows_the_standard_atmosphere():
    # ISA table values: 1000 m 898.75 hPa 8.5 degC; 2000 m 794.95 hPa
    assert hil.isa_pressure_hpa(1000.0) == pytest.approx(898.75, abs=0.05)
    assert hil.isa_pressure_hpa(2000.0) == pytest.approx(794.95, abs=0.05)
    assert hil.isa_temperature_c(1000.0) == pytest.approx(8.5)


def test_earth_field_is_the_world_magnetic_model():
    field = hil.earth_field_ned(GeoOrigin())  # Zurich: NOAA's WMM2025 calculator gives D ~ 3.7 deg, I ~ 63.5 deg
    declination = math.degrees(math.atan2(field[1], field[0]))
    inclination = math.degrees(math.atan2(field[2], math.hypot(field[0], field[1])))
    assert declination == pytest.approx(3.7, abs=0.4)
    assert inclination == pytest.approx(63.5, abs=0.5)
    assert 0.45 < np.linalg.norm(field) < 0.51


def test_gnss_is_reported_late_by_its_delay_and_where_it_was():
    origin = GeoOrigin()
    sensors = hil.HilSensors(origin, np.random.default_rng(0), None, field_ned=np.ones(3))
    sensors.record_gnss(1.0, [10.0, -20.0, 5.0], [1.0, 2.0, 0.5])
    assert sensors.gnss_due(1.0 + hil.GNSS_DELAY - 0.004) is None
    fix = sensors.gnss_due(1.0 + hil.GNSS_DELAY)
    np.testing.assert_allclose(origin.to_local(fix.latitude, fix.longitude, fix.altitude), [10.0, -20.0, 5.0],
                               atol=1e-6)
    np.testing.assert_allclose(fix.velocity_ned, [2.0, 1.0, -0.5])
    assert hil.course_over_ground_cdeg(fix.velocity_ned) == round(math.degrees(math.atan2(1.0, 2.0)) * 100)
    assert sensors.gnss_due(2.0) is None


def test_ground_link_stall_filter_keeps_every_other_frame():
    from pymavlink.dialects.v20 import common as mavlink2

    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    heartbeat = mav.heartbeat_encode(2, 12, 0, 0, 4).pack(mav)
    position = mav.local_position_ned_encode(1000, 1.0, 2.0, -3.0, 0.0, 0.0, 0.0).pack(mav)
    status = mav.sys_status_encode(0, 0, 0, 500, 12000, -1, 90, 0, 0, 0, 0, 0, 0).pack(mav)
    datagram = heartbeat + position + status
    assert [msgid for msgid, _ in split_frames(datagram)] == [0, 32, 1]
    kept = without_state(datagram)
    assert kept == heartbeat + status
    assert without_state(position) == b""
    assert split_frames(datagram + b"\xfd\x05")[-1] == (None, b"\xfd\x05")  # a torn tail is kept, not dropped


def _udp_socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    return sock


def _received(sock: socket.socket, quiet: float = 0.3) -> list[bytes]:
    got = []
    sock.settimeout(quiet)
    try:
        while True:
            got.append(sock.recv(65535))
    except socket.timeout:
        return got


def test_ground_link_relays_only_px4s_own_socket():
    """A stranger sending to PX4's onboard port (another vehicle on the instance ports) is neither relayed to
    the ground nor sent the ground's commands; PX4's own socket (its onboard_local port) is, both ways."""
    from flightops.sim.faults import FaultPlan
    from flightops.sim.px4_firmware.ground_link import GroundLink

    ground, px4, stranger = _udp_socket(), _udp_socket(), _udp_socket()
    remote = _udp_socket()  # a free port for the relay's firmware side, released for it to bind
    onboard_remote = remote.getsockname()[1]
    remote.close()
    link = GroundLink(onboard_remote, px4.getsockname()[1], "127.0.0.1", ground.getsockname()[1], False,
                      FaultPlan(), np.random.default_rng(1), lambda: None)
    try:
        stranger.sendto(b"stranger", ("127.0.0.1", onboard_remote))
        px4.sendto(b"px4", ("127.0.0.1", onboard_remote))
        assert _received(ground) == [b"px4"]
        assert link.foreign_datagrams == 1
        ground.sendto(b"command", link.ground_address)
        assert _received(px4) == [b"command"] and _received(stranger) == []
    finally:
        link.close()
        for sock in (ground, px4, stranger):
            sock.close()


def test_find_build_names_the_option_and_what_it_wants(tmp_path):
    with pytest.raises(InputError, match="bin/px4"):
        find_build(tmp_path)


STAND_IN = r'''
import os, socket, sys, time
from pymavlink.dialects.v20 import common as mavlink2
instance = int(sys.argv[sys.argv.index("-i") + 1])
hover = float(os.environ["PX4_PARAM_MPC_THR_HOVER"])
for _ in range(200):
    try:
        sock = socket.create_connection(("127.0.0.1", 4560 + instance))
        break
    except OSError:
        time.sleep(0.05)
mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
print("Ready for takeoff", flush=True)
sensors = 0
while True:
    data = sock.recv(4096)
    if not data:
        break
    for message in mav.parse_buffer(data) or ():
        if message.get_type() == "HIL_SENSOR":
            sensors += 1
            armed = sensors > 250  # one second on the ground, then 10 % above the hover output
            controls = [1.1 * hover if armed else 0.0] * 4 + [0.0] * 12
            sock.sendall(mav.hil_actuator_controls_encode(message.time_usec, controls, 128 if armed else 0, 0).pack(mav))
'''


@pytest.fixture
def stand_in_build(tmp_path):
    """A build folder whose bin/px4 answers like PX4's simulator link (for the lockstep loop only)."""
    (tmp_path / "bin").mkdir()
    (tmp_path / "etc" / "init.d-posix").mkdir(parents=True)
    (tmp_path / "etc" / "init.d-posix" / "rcS").write_text("# stand-in\n")
    script = tmp_path / "bin" / "px4"
    script.write_text(f"#!{sys.executable}\n" + textwrap.dedent(STAND_IN))
    script.chmod(script.stat().st_mode | stat.S_IXUSR)
    return tmp_path


def test_lockstep_loop_flies_the_motor_outputs_it_is_sent(stand_in_build):
    """The stand-in arms after 1 s of sensor readings and holds every motor at 1.1 MPC_THR_HOVER: the vehicle
    climbs level at 0.1 g (less its drag), on PX4's clock, one motor output per sensor reading."""
    peer = FirmwarePx4(stand_in_build, port=0, noise=None, boot_timeout=20.0)
    with peer:
        deadline = time.monotonic() + 20.0
        while peer.snapshot().time < 4.0 and time.monotonic() < deadline:
            time.sleep(0.1)
        snapshot = peer.snapshot()
    assert not peer.errors(), peer.errors()
    assert snapshot.armed and not snapshot.crashed
    assert snapshot.actuator_messages >= snapshot.steps - 5  # one answer per sensor reading: lockstep
    assert snapshot.time >= 4.0
    climb = snapshot.time - 1.0
    free = 0.5 * 0.1 * 9.81 * climb ** 2  # no drag
    assert 0.85 * free < snapshot.position[2] < free, (snapshot.position, free)
    assert np.linalg.norm(snapshot.position[:2]) < 0.01 and abs(snapshot.quaternion[0]) > 0.9999, snapshot
    assert os.path.exists(peer.console_path)


def test_a_fault_real_px4_cannot_feel_is_refused_before_anything_boots(stand_in_build):
    from flightops.sim.faults import BatterySag, FaultPlan

    with pytest.raises(InputError, match="sags"):
        FirmwarePx4(stand_in_build, port=0, faults=FaultPlan(sags=(BatterySag(2.0, start=1.0),)))


def test_sim_px4_firmware_refuses_the_imitations_own_options(stand_in_build):
    import subprocess

    for option in (["--refuse-arming"], ["--tick-hz", "100"], ["--record-setpoints", "x.json"]):
        process = subprocess.run([sys.executable, "-m", "flightops", "sim", "px4", "--firmware", str(stand_in_build),
                                  "--duration", "1", *option], capture_output=True, text=True, timeout=60)
        assert process.returncode == 2, process.stderr
        assert option[0] in process.stderr and "imitation only" in process.stderr
    bad = subprocess.run([sys.executable, "-m", "flightops", "sim", "px4", "--firmware", str(stand_in_build),
                          "--param", "lower=1", "--duration", "1"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--param" in bad.stderr, bad.stderr


def test_a_fleet_keeps_every_px4_in_lockstep_on_one_clock_and_they_collide_in_its_one_world(stand_in_build):
    """Two stand-ins (each climbing at 0.1 g after 1 s) side by side 0.6 m apart, closer than two x500 radii (0.82
    m): on the ground they stand, both answer every step of the one clock, and once up the world crashes both."""
    from flightops.sim.px4_firmware.fleet import FirmwarePx4Fleet
    from flightops.sim.vehicles import CrashReason

    fleet = FirmwarePx4Fleet(stand_in_build, [(0.0, 0.0), (0.6, 0.0)], port=_free_ground_port(), noise=None,
                             boot_timeout=20.0)
    with fleet:
        deadline = time.monotonic() + 20.0
        while not fleet.world.collisions and time.monotonic() < deadline:
            time.sleep(0.05)
    # read once the clock has stopped: read while it steps, the second vehicle was one step on (354 against 355)
    snapshots = [v.snapshot() for v in fleet.vehicles]
    collisions = list(fleet.world.collisions)
    assert not fleet.errors and not fleet.errors_of_vehicles()
    assert len(set(fleet.instances)) == 2
    assert len(collisions) == 1 and collisions[0].vehicles == (0, 1) and collisions[0].t > 1.0
    for v, s in zip(fleet.vehicles, snapshots):
        assert s.steps == snapshots[0].steps  # one clock
        assert s.sensor_steps > 250 and s.actuator_messages >= s.sensor_steps - 1  # every step answered: lockstep
        assert v.physics.state.crash_reason == CrashReason.COLLISION


def test_a_fleet_is_refused_before_anything_starts_without_enough_free_instances(stand_in_build):
    from flightops.sim.px4_firmware.fleet import FirmwarePx4Fleet
    from flightops.sim.px4_firmware.process import free_instances, instance_ports

    port = _free_ground_port()
    holders = []
    try:
        for instance in free_instances((port, port + 1))[1:]:  # all but one instance taken
            holder = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            holder.bind(("127.0.0.1", instance_ports(instance)["simulator_tcp"]))
            holders.append(holder)
        with pytest.raises(InputError, match="--count.*2 free PX4 SITL instances"):
            FirmwarePx4Fleet(stand_in_build, [(0.0, 0.0), (3.0, 0.0)], port=port)
    finally:
        for holder in holders:
            holder.close()


def test_the_fleet_keeps_each_px4_clear_of_the_ground_ports(stand_in_build):
    """PX4 instance i's onboard port 14540 + i is its relay's: no instance may take a fleet's ground port."""
    from flightops.sim.px4_firmware.fleet import FirmwarePx4Fleet
    from flightops.sim.px4_firmware.process import instance_ports

    fleet = FirmwarePx4Fleet(stand_in_build, [(0.0, 0.0), (3.0, 0.0)], port=14541)
    onboard = [instance_ports(i)["onboard_remote"] for i in fleet.instances]
    assert not set(onboard) & {14541, 14542} and len(set(fleet.instances)) == 2 and min(fleet.instances) >= 1
    assert fleet.link_spec("px4", "0.0.0.0") == "px4:udpin://0.0.0.0:14541,14542"
    assert np.allclose([v.physics.state.position[:2] for v in fleet.vehicles], [(0.0, 0.0), (3.0, 0.0)])


def _free_ground_port() -> int:
    """A UDP port with the next one free too, well away from PX4's instance ports."""
    for base in range(34540, 40000, 10):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as a, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as b:
            try:
                a.bind(("127.0.0.1", base))
                b.bind(("127.0.0.1", base + 1))
                return base
            except OSError:
                continue
    raise RuntimeError("no free UDP ports")


def test_a_stopped_px4s_ulogs_are_deleted_unless_kept(tmp_path):
    """Px4Process deletes its working folder's log/ (PX4's ULogs, tens of MB a flight) when it stops, unless
    keep_log; the console stays. A stand-in bin/px4 writes a ULog and waits to be stopped."""
    from flightops.sim.px4_firmware.process import Px4Process

    build = tmp_path / "build"
    (build / "bin").mkdir(parents=True)
    (build / "etc" / "init.d-posix").mkdir(parents=True)
    (build / "etc" / "init.d-posix" / "rcS").write_text("")
    px4 = build / "bin" / "px4"
    px4.write_text("#!/bin/sh\nmkdir -p log/2026-12-25 && echo ulog > log/2026-12-25/flight.ulg\n"
                   "echo 'Ready for takeoff'\nexec sleep 60\n")
    px4.chmod(0o755)
    kept = {}
    for keep in (False, True):
        process = Px4Process(build, 1, {}, {}, keep_log=keep)
        process.wait_ready(10.0)
        assert (process.log_folder / "2026-12-25" / "flight.ulg").exists()
        process.stop()
        kept[keep] = process.log_folder.exists()
        assert process.ready() and "Ready for takeoff" in process.console_tail()  # the console stays
    assert kept == {False: False, True: True}
