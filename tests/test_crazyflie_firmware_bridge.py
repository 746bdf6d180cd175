"""The real Crazyflie firmware on our physics (``flightops.sim.crazyflie_firmware``).

The first group checks the bridge's own parts against the firmware's source (no firmware needed):
the sensor and pose datagrams, the motor order, the request resend. The ``cf_firmware`` group boots
the real SITL binary (``FLIGHTOPS_CF_FIRMWARE``) behind the bridge and drives it with stock cflib
over UDP: it connects, its estimate agrees with the truth at rest, it takes off and hovers on our
physics, and its legacy commander turns the way its source says (the yaw rate is inverted).
"""

from __future__ import annotations

import math
import struct
import time

import numpy as np
import pytest

from flightops.errors import InputError
from flightops.sim.crazyflie_firmware import wire
from flightops.sim.crazyflie_firmware.client_queue import ClientQueue
from flightops.sim.crazyflie_firmware.process import find_firmware
from flightops.sim.crazyflie_firmware.resend import RequestResend
from flightops.vehicle.profiles import ROTOR_AZIMUTHS, ROTOR_DIRECTIONS, get_profile


def test_imu_datagram_is_the_firmwares_layout_and_units():
    datagram = wire.imu_datagram(np.array([0.0, 0.0, 9.81]), np.radians([10.0, -20.0, 30.0]))
    header, kind, ax, ay, az, gx, gy, gz = struct.unpack("<BB6h", datagram)
    assert (header >> 4, header & 3, kind) == (9, 0, wire.SENSOR_GYRO_ACC)
    assert az * 2 * 16 / 65536 == pytest.approx(1.0, abs=1e-3)  # one g in the firmware's units
    assert (ax, ay) == (0, 0)
    assert np.allclose(np.array([gx, gy, gz]) * 2 * 2000 / 65536, [10.0, -20.0, 30.0], atol=0.07)


def test_imu_datagram_saturates_like_the_sensor_instead_of_wrapping():
    datagram = wire.imu_datagram(np.array([0.0, 0.0, 400.0]), np.zeros(3))
    assert struct.unpack("<BB6h", datagram)[4] == 32767


def test_ext_pose_datagram_is_a_generic_localization_ext_pose():
    datagram = wire.ext_pose_datagram(np.array([1.0, -2.0, 0.5]), np.array([0.5, 0.5, -0.5, 0.5]))
    header, kind, *values = struct.unpack("<BB7f", datagram)
    assert (header >> 4, header & 3, kind) == (6, 1, 8)
    assert values == pytest.approx([1.0, -2.0, 0.5, 0.5, -0.5, 0.5, 0.5])  # x y z, then qx qy qz qw


def test_motor_packet_is_recognised_and_other_port9_packets_are_not_motors():
    motors = struct.pack("<B4H", 0x90, 1, 2, 3, 4)
    assert wire.motor_command(motors) == (1, 2, 3, 4)
    assert wire.motor_command(bytes([0x90, 1])) is None  # the gyro-bias flag
    assert wire.motor_command(struct.pack("<B4H", 0x50, 1, 2, 3, 4)) is None  # a log packet


def test_motor_order_puts_each_firmware_motor_on_the_rotor_at_its_place_and_spin():
    # crazyflie-firmware's force-torque mixer: M1 front right, M2 back right, M3 back left, M4 front
    # left; M1 and M3 take the negative yaw torque (their reaction torque is clockwise)
    firmware = {0: ((1, -1), -1), 1: ((-1, -1), 1), 2: ((-1, 1), -1), 3: ((1, 1), 1)}
    for rotor, motor in enumerate(wire.MOTOR_OF_ROTOR):
        (sx, sy), spin = firmware[motor]
        assert np.sign(math.cos(ROTOR_AZIMUTHS[rotor])) == sx and np.sign(math.sin(ROTOR_AZIMUTHS[rotor])) == sy
        assert ROTOR_DIRECTIONS[rotor] == spin


def test_motor_model_gives_the_hover_thrust_near_the_measured_hover_command():
    profile = get_profile("crazyflie21")
    model = wire.MotorModel.for_profile(profile)
    thrusts = model.rotor_thrusts((38300, 38300, 38300, 38300))
    assert thrusts.sum() == pytest.approx(profile.mass * 9.81, rel=0.05)
    one = model.rotor_thrusts((65535, 0, 0, 0))  # M1 alone: our rotor 1
    assert one[1] == pytest.approx(profile.thrust_map.pwm_a + profile.thrust_map.pwm_b) and one[[0, 2, 3]].sum() == 0


def test_motor_model_refuses_a_profile_without_a_pwm_curve():
    with pytest.raises(ValueError, match="PWM"):
        wire.MotorModel.for_profile(get_profile("px4_x500"))


def test_resend_repeats_an_unanswered_request_and_forgets_an_answered_one():
    resend = RequestResend(timeout=0.05, attempts=3)
    toc_request = bytes([0x5C, 2, 7, 0])  # log TOC item 7
    setpoint = bytes([0x3C]) + b"\0" * 14
    resend.sent(toc_request, 0.0)
    resend.sent(setpoint, 0.0)
    assert resend.due(0.01) == []
    assert resend.due(0.06) == [toc_request]  # a setpoint is never resent
    assert resend.due(0.12) == [toc_request]
    assert resend.due(0.18) == [] and resend.abandoned == 1  # three attempts in all
    resend.sent(toc_request, 1.0)
    resend.answered(bytes([0x50, 2, 6, 0, 1]))  # a late answer to the request for item 6 ...
    assert resend.due(1.06) == [toc_request]  # ... does not answer this one
    resend.answered(bytes([0x50, 2, 7, 0, 1]))  # the answer for item 7
    assert resend.due(2.0) == [] and resend.resent == 3


def test_client_queue_keeps_only_the_newest_setpoint_of_each_stream_and_every_request_in_order():
    queue = ClientQueue()
    rpyt = [bytes([0x30]) + bytes([k]) * 14 for k in range(3)]  # legacy commander, port 3
    position = [bytes([0x70, 7, k]) for k in range(2)]  # generic commander, type 7 (position)
    velocity = bytes([0x70, 1, 9])  # generic commander, type 1: another stream
    toc = [bytes([0x5C, 2, k, 0]) for k in range(2)]
    stop = bytes([0x71, 0])  # the generic commander's "setpoints stop here": a command, never dropped
    for datagram in (rpyt[0], toc[0], position[0], rpyt[1], velocity, stop, position[1], toc[1], rpyt[2]):
        queue.append(datagram, now=1.0)
    assert len(queue) == 6
    sent = [queue.pop(now=1.25) for _ in range(7)]
    assert sent == [toc[0], velocity, stop, position[1], toc[1], rpyt[2], None]
    assert queue.superseded == 3 and queue.max_wait == pytest.approx(0.25)
    queue.append(rpyt[0], now=2.0)  # a stream sent empty starts again
    assert queue.pop(now=2.0) == rpyt[0] and queue.superseded == 3


def test_find_firmware_names_the_option_and_what_it_wants(tmp_path):
    with pytest.raises(InputError, match="--firmware.*cf2"):
        find_firmware(tmp_path / "nothing")
    binary = tmp_path / "sitl_make" / "build" / "cf2"
    binary.parent.mkdir(parents=True)
    binary.write_text("#!/bin/sh\n")
    binary.chmod(0o755)
    assert find_firmware(tmp_path) == binary.resolve()


# ------------------------------------------------------------------ the real firmware


@pytest.fixture
def firmware_vehicle(cf_firmware_path):
    from flightops.sim.crazyflie_firmware.bridge import FirmwareCrazyflie

    vehicle = FirmwareCrazyflie(cf_firmware_path, port=0, seed=3, start=(0.3, -0.2), heading=math.radians(20.0))
    vehicle.start()
    yield vehicle
    vehicle.stop()


@pytest.fixture(scope="module")
def toc_cache(tmp_path_factory):
    """One TOC cache for the module: the first connection downloads the TOCs, the others read them."""
    return tmp_path_factory.mktemp("toc")


@pytest.fixture
def connected(firmware_vehicle, toc_cache):
    import cflib.crtp
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    if not cflib.crtp.CLASSES:  # init_drivers() adds the drivers again at every call
        cflib.crtp.init_drivers()
    with SyncCrazyflie(firmware_vehicle.uri, cf=Crazyflie(rw_cache=str(toc_cache))) as scf:
        yield firmware_vehicle, scf.cf


def _log(cf, names, period_ms=10):
    from cflib.crazyflie.log import LogConfig

    config = LogConfig("test", period_ms)
    for name in names:
        config.add_variable(name, "float")
    rows: list[dict] = []
    config.data_received_cb.add_callback(lambda _ts, data, _c: rows.append(dict(data)))
    cf.log.add_config(config)
    config.start()
    return rows


def _yaw(q) -> float:
    w, x, y, z = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


@pytest.mark.cf_firmware
@pytest.mark.timeout(120)
def test_firmware_boots_and_its_estimate_matches_the_truth_at_rest(connected):
    vehicle, cf = connected
    assert cf.platform.get_protocol_version() == 7  # the CrazySim fork's firmware
    rows = _log(cf, ["stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "stateEstimate.yaw"])
    time.sleep(2.0)
    assert len(rows) > 100
    last = rows[-1]
    truth = vehicle.snapshot()
    assert last["stateEstimate.x"] == pytest.approx(truth.position[0], abs=0.02)
    assert last["stateEstimate.y"] == pytest.approx(truth.position[1], abs=0.02)
    assert abs(last["stateEstimate.z"]) < 0.02
    assert math.radians(last["stateEstimate.yaw"]) == pytest.approx(math.radians(20.0), abs=math.radians(3.0))


@pytest.mark.cf_firmware
@pytest.mark.timeout(120)
def test_firmware_takes_off_and_hovers_on_our_physics(connected):
    vehicle, cf = connected
    cf.high_level_commander.takeoff(0.6, 2.0)
    time.sleep(5.0)
    truth = vehicle.snapshot()
    assert truth.position[2] == pytest.approx(0.6, abs=0.1)
    assert np.hypot(*(truth.position[:2] - [0.3, -0.2])) < 0.1
    assert not truth.crashed and truth.motor_packets > 1000
    cf.high_level_commander.land(0.0, 2.0)
    time.sleep(3.5)
    assert vehicle.snapshot().position[2] < 0.03


@pytest.mark.cf_firmware
@pytest.mark.timeout(120)
def test_firmware_inverts_the_legacy_commanders_yaw_rate(connected):
    """``crtp_commander_rpyt.c``: "legacy rate input is inverted": a positive yaw rate turns clockwise."""
    vehicle, cf = connected
    for _ in range(5):  # a zero thrust opens the thrust lock, on the ground (sent a few times: no resend)
        cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)
        time.sleep(0.01)
    cf.commander.send_notify_setpoint_stop(0)  # streamed setpoints outrank the high-level commander
    cf.high_level_commander.takeoff(0.6, 2.0)
    time.sleep(3.5)
    yaw_before = _yaw(vehicle.snapshot().quaternion)
    hover = int(np.mean(vehicle.snapshot().motor_commands))
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        cf.commander.send_setpoint(0.0, 0.0, 40.0, hover)  # +40 deg/s in cflib's argument
        time.sleep(0.02)
    turned = math.degrees(math.atan2(math.sin(_yaw(vehicle.snapshot().quaternion) - yaw_before),
                                     math.cos(_yaw(vehicle.snapshot().quaternion) - yaw_before)))
    cf.commander.send_notify_setpoint_stop(0)
    cf.high_level_commander.land(0.0, 2.0)
    time.sleep(3.0)
    assert turned < -15.0  # clockwise seen from above (about 30 deg: the yaw rate takes time to build up)


def test_imu_datagram_rounds_half_to_even_and_clamps_as_numpy_would():
    import struct

    from flightops.sim.crazyflie_firmware import wire

    rng = np.random.default_rng(12)
    for scale in (1.0, 50.0, 5000.0):  # the last beyond int16: clamped
        force, rates = rng.normal(0, scale, 3), rng.normal(0, scale / 10, 3)
        acc = force / wire.FIRMWARE_GRAVITY / wire.G_PER_LSB
        gyro = np.degrees(rates) / wire.DEG_PER_LSB
        expected = [int(v) for v in np.clip(np.round(np.concatenate([acc, gyro])), -32768, 32767)]
        datagram = wire.imu_datagram(force, rates)
        assert list(struct.unpack("<6h", datagram[-12:])) == expected
