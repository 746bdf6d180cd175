"""The Crazyflie link: :class:`~flightops.fly.link.VehicleLink` over stock cflib (radio, USB or UDP).

Everything Crazyflie-specific stays in this link's modules: the connection with a timeout and a
quiet close (:mod:`.cflib_connection`), the state stream of log blocks (:mod:`.cflib_state`), the
trajectory memory and its sequencer (:mod:`.cflib_trajectory`), the measurements (:mod:`.cflib_stats`)
and the thrust (:mod:`.crazyflie_thrust`). This module is the link itself: connect, commands, health.

- **Reconnect on the same connection first.** After an outage, :meth:`CflibLink.connect` waits for
  the state stream to resume on the connection cflib still holds before it starts a new one (a fresh
  connection would take longer than the vehicle's 2 s commander watchdog leaves).
- **The estimator before take-off.** :meth:`CflibLink.prepare` resets the Kalman estimator and waits
  until its position variance has settled, as Bitcraze's examples do: a steady but wrong estimate
  (an estimator that converged before the positioning system was there) passes a check of
  steadiness alone.
- **Commands the radio may lose.** The zero-thrust setpoint that opens the firmware's thrust lock is
  sent a few times; a high-level landing is asked for again by the executor until it shows.

The firmware's thrust lock: streamed RPYT thrust stays at zero until one zero-thrust RPYT setpoint
has been seen since boot, even after a high-level take-off; :meth:`CflibLink.arm` sends that
setpoint on the ground, so switching to streamed attitude in the air never meets a locked thrust.

Attitude setpoints go through the legacy commander: roll, pitch and yaw rate in degrees, cflib's
``send_setpoint`` negating the pitch as the firmware's legacy frame needs (so the pitch given here is
the right-handed pitch about body y: positive tips the nose down and accelerates along +x). The yaw
rate is negated here: the firmware inverts the legacy commander's yaw rate
(``crtp_commander_rpyt.c``: "legacy rate input is inverted"; cflib passes it unchanged), so the
packet's yaw rate is clockwise-positive seen from above, and our counter-clockwise-positive rate
must be sent negated. The thrust in newtons goes through the link's own thrust map
(:mod:`flightops.fly.links.crazyflie_thrust`) to the 16-bit command, clamped to what the firmware
accepts (0-60000).
"""

from __future__ import annotations

import errno
import logging
import math
import os
import struct
import threading
import time
from collections import deque
from typing import Callable, Sequence

import numpy as np

from flightops.fly.envelope import GRAVITY
from flightops.fly.link import (CAP_ATTITUDE, CAP_FULL_STATE, CAP_TRAJECTORY, AttitudeSetpoint, FullStateSetpoint,
                                LinkError, LinkState, LinkStats, TrajectoryPiece)
from flightops.fly.links import cflib_connection
from flightops.fly.links.cflib_connection import validate_uri  # noqa: F401  (the link's URI check, re-exported)
from flightops.fly.links.cflib_handover import LandingHandover
from flightops.fly.links.cflib_state import (BIT_ARMED, BIT_AUTO_ARMED, BIT_FLYING, BIT_LOCKED, STATE_PERIOD_MS,
                                             StateStream, decode_supervisor_bits)
from flightops.fly.links.cflib_stats import LinkStatistics
from flightops.fly.links.cflib_trajectory import TrajectoryMemory
from flightops.fly.links.crazyflie_thrust import MAX_COMMAND, LegacyThrust, crazyflie_profile
from flightops.fly.links.heading import heading_rate, tilt_at_heading
from flightops.fly.references import yaw_of

logger = logging.getLogger(__name__)

#: times the zero-thrust setpoint that opens the thrust lock is sent (a radio may lose one), and a landing
THRUST_LOCK_REPEATS = 3
#: the Kalman estimator has settled when its position variances stayed within this (m^2) ...
ESTIMATOR_SETTLED_SPREAD = 0.001
#: ... over this many samples at 10 Hz (Bitcraze's wait_for_position_estimator)
ESTIMATOR_SETTLED_SAMPLES = 10
_VARIANCES = ("kalman.varPX", "kalman.varPY", "kalman.varPZ")
_PARAM_UINT8 = 0x08  # the firmware's parameter type codes of uint8_t, uint16_t and float
_PARAM_UINT16 = 0x09
_PARAM_FLOAT = 0x06
#: s the state stream has after the connection, at least: the log blocks' creation and start are four
#: round trips, and a connect whose TOC download took its whole timeout must not fail for want of them
FIRST_STATE_PATIENCE = 3.0
#: ``stabilizer.controller`` values (the firmware's ControllerType)
CONTROLLER_PID = 1
CONTROLLER_MELLINGER = 2


class CflibLink:
    """A Crazyflie through cflib. Create with :func:`open_cflib_link`; call :meth:`connect` first.

    Parameters
    ----------
    uri
        The cflib URI (``radio://0/80/2M/E7E7E7E7E7``, ``usb://0``, ``udp://127.0.0.1:19850``).
    profile
        The vehicle profile (for its thrust map; the stock Crazyflie 2.1 map when it has none).
    cache_dir
        Where cflib may cache the TOCs (keyed by their CRC); None downloads them every time.
    """

    capabilities = frozenset({CAP_ATTITUDE, CAP_FULL_STATE, CAP_TRAJECTORY})

    def __init__(self, uri: str, profile: object = None, cache_dir: str | None = None):
        self.uri = validate_uri(uri)
        self.name = f"crazyflie:{uri}"
        profile = crazyflie_profile(profile)
        self._thrust = LegacyThrust.for_profile(profile)
        self._mass = float(profile.mass)
        self._cache_dir = cache_dir
        self._cf = None
        self._link_alive = False
        self._health: deque[str] = deque(maxlen=100)
        self._collector: cflib_connection.ErrorCollector | None = None
        self._connected_at = 0.0
        self._statistics = LinkStatistics(STATE_PERIOD_MS)
        self._stream = StateStream(self._statistics, self._guarded, self._report)
        self._trajectory = TrajectoryMemory(self.name, self._guarded, self._report, self.vehicle_clock)
        self._landing = LandingHandover()
        self._thrust_clamps = 0
        self._ground_z: float | None = None
        self._last_heard: float | None = None  # monotonic time of the last ping echo

    # --- health ------------------------------------------------------------------------------------
    def _report(self, message: str) -> None:
        logger.info("%s: %s", self.name, message)
        self._health.append(message)

    def _guarded(self, what: str, callback: Callable) -> Callable:
        """Wrap a callback so an exception is reported instead of vanishing into cflib's log."""

        def run(*args):
            try:
                callback(*args)
            except Exception as exc:
                self._report(f"{what} failed: {type(exc).__name__}: {exc}")

        return run

    def health(self) -> str | None:
        messages = []
        while self._health:
            messages.append(self._health.popleft())
        return "; ".join(messages) if messages else None

    # --- connect / close ---------------------------------------------------------------------------
    def _fresh(self, now: float) -> bool:
        return self._cf is not None and self._link_alive and self._stream.fresh(now)

    def connect(self, timeout: float) -> None:
        if not timeout > 0:
            raise ValueError(f"connect timeout must be > 0 s, got {timeout}")
        deadline = time.monotonic() + timeout
        if self._fresh(time.monotonic()):
            return
        if self._cf is not None and self._link_alive:
            if self._resumed(deadline):
                return
            self._teardown()
            raise LinkError(f"{self.name}: the state stream did not resume within the {timeout:g} s timeout on the "
                            "existing connection; it was closed, and the next connect starts afresh")
        self._teardown()
        self._collector = cflib_connection.ErrorCollector(self._report).attach()
        try:
            cf = cflib_connection.open_connection(self.uri, self.name, timeout, self._cache_dir, self._guarded,
                                                  {"lost": self._on_lost, "echo": self._on_echo,
                                                   "sent": self._on_sent})
        except LinkError:
            self._detach_collector()
            raise
        self._cf = cf
        self._link_alive = True
        self._connected_at = time.monotonic()
        try:
            self._stream.start(cf)
        except Exception as exc:
            self._teardown()
            raise LinkError(f"{self.name}: could not start the state log blocks: {exc}") from exc
        # a connect that took its whole timeout (a slow TOC download still receiving is given more:
        # cflib_connection) leaves the log blocks their own few round trips
        window = max(deadline - time.monotonic(), FIRST_STATE_PATIENCE)
        if not self._stream.first_state.wait(window):
            self._teardown()
            raise LinkError(f"{self.name}: connected, but no state arrived within {window:.1f} s of it "
                            f"(connect timeout {timeout:g} s)")

    def _on_lost(self, _uri, message) -> None:
        self._link_alive = False
        self._report(f"link lost: {str(message).splitlines()[0] if message else 'no reason given'}")

    def _resumed(self, deadline: float) -> bool:
        """Wait until ``deadline`` for the state stream to resume on the connection cflib still holds.

        cflib gives a link up only when its driver says so (the radio after its retries, UDP never),
        so after an outage the same connection carries the log blocks again as soon as the vehicle
        is heard, with no TOC download.
        """
        while time.monotonic() < deadline:
            if self._fresh(time.monotonic()):
                return True
            time.sleep(0.01)
        return self._fresh(time.monotonic())

    def _detach_collector(self) -> None:
        if self._collector is not None:
            self._collector.detach()
            self._collector = None

    def _teardown(self, wait: float = 0.0) -> None:
        self._trajectory.cancel()
        self._landing.cancel()
        cf, self._cf = self._cf, None
        self._link_alive = False
        if cf is not None:
            self._stream.stop()
            cflib_connection.shutdown_later(cf, wait=wait)
        self._stream.reset()
        self._detach_collector()

    def close(self) -> None:
        """Release the link without commanding the vehicle (idempotent; waits up to 3 s for cflib's threads)."""
        self._teardown(wait=3.0)

    # --- the estimator -----------------------------------------------------------------------------
    def prepare(self, timeout: float, own_tracking: bool = False) -> None:
        """Choose the onboard controller, reset the Kalman estimator and wait until its position variance
        settles (on the ground only).

        The controller (``stabilizer.controller``): with ``own_tracking`` (the vehicle's controller tracks
        full-state setpoints or its uploaded trajectory) Mellinger's, which flies their velocity and
        acceleration; otherwise the PID, whose attitude loop is the inner loop our outer loop was
        designed around (the ``crazyflie21`` profile). The firmware's PID position controller takes
        only the setpoint's position (``position_controller_pid.c``): on the lab mission it trailed
        the reference by 0.5 s, 0.20 m RMS, against 0.026 m with Mellinger's (real firmware, SITL).

        The estimator reset is skipped (with a note in :meth:`health`) on a vehicle that logs no Kalman
        variances (another estimator). LinkError if the variance has not settled within ``timeout``
        s: the positioning system does not reach the estimator.
        """
        cf = self._crazyflie()
        bits = self._stream.supervisor_bits
        if bits is not None and bits >> BIT_FLYING & 1:
            raise LinkError(f"{self.name}: refusing to prepare a flying vehicle")
        from cflib.crazyflie.log import LogConfig

        controller = CONTROLLER_MELLINGER if own_tracking else CONTROLLER_PID
        if own_tracking:
            # Mellinger's controller flies a mass it is told (0.027 kg by default, a Crazyflie 2.0's); with the
            # profile's 0.029 kg its height integrator sat at its limit in hover, and one descent sank the
            # vehicle 0.5 m below the reference (real firmware, SITL)
            self._write_parameter(cf, "ctrlMel.mass", _PARAM_FLOAT, self._mass, missing_ok=True)
        else:
            self._prepare_position_fallback(cf)
        self._write_parameter(cf, "stabilizer.controller", _PARAM_UINT8, controller)
        initial = self._positioning_pose(cf, timeout=min(5.0, timeout))

        toc = cf.log.toc
        if any(toc.get_element_by_complete_name(name) is None for name in _VARIANCES):
            self._report("the vehicle logs no Kalman variances: its estimator was not reset")
            return
        samples: deque[tuple[float, float, float]] = deque(maxlen=ESTIMATOR_SETTLED_SAMPLES)
        config = LogConfig("flightops_variance", 100)
        for name in _VARIANCES:
            config.add_variable(name, "float")
        config.data_received_cb.add_callback(self._guarded(
            "variance log block", lambda _ts, data, _c: samples.append(tuple(data[name] for name in _VARIANCES))))
        if initial is not None:
            # The filter restarts at its initial pose, and its attitude update is linearised about it: one
            # started 120 deg from the vehicle's heading diverged (the estimated tilt reached 74 deg on the
            # ground in 1 s; the firmware boots at yaw 0). Restart it where the positioning system has the
            # vehicle, as Bitcraze's examples do.
            (x, y, z), yaw = initial
            for name, value in (("kalman.initialX", x), ("kalman.initialY", y), ("kalman.initialZ", z),
                                ("kalman.initialYaw", yaw)):
                self._write_parameter(cf, name, _PARAM_FLOAT, value)
        for value in (1, 0):
            self._write_parameter(cf, "kalman.resetEstimation", _PARAM_UINT8, value)
            time.sleep(0.1)
        samples.clear()
        cf.log.add_config(config)
        config.start()
        deadline = time.monotonic() + timeout
        try:
            while time.monotonic() < deadline:
                window = list(samples)
                if len(window) == ESTIMATOR_SETTLED_SAMPLES and all(
                        max(column) - min(column) < ESTIMATOR_SETTLED_SPREAD for column in zip(*window)):
                    return
                time.sleep(0.05)
        finally:
            try:
                config.delete()
            except Exception:
                pass
        shown = ", ".join(f"{v:.4f}" for v in samples[-1]) if samples else "none received"
        raise LinkError(f"{self.name}: the Kalman estimator did not settle within {timeout:g} s after its reset "
                        f"(position variances {shown} m^2): is the positioning system seen?")

    def _prepare_position_fallback(self, cf) -> None:
        """Make the PID's position controller fit to take over from our attitude stream mid-flight.

        Our loop hands the vehicle to it when the state goes stale (full-state setpoints) and when a
        degraded link lands it (the high-level commander). But the firmware runs that controller on every
        tick, also while our attitude setpoints fly the vehicle (``controller_pid.c``): its velocity loop
        then sees a velocity setpoint of 0, and its integrators sum minus the distance flown since take-off
        (``position_controller_pid.c``; they reset only at zero thrust). Measured on the real firmware
        (SITL, our physics), 0.7 m up: at a hand-over the motors dropped from 38.7k to 27.6k (15000 per
        metre, vzKi) and the vehicle fell 0.13 m in 0.4 s before it held, which our loop, taking it back,
        turned into an overshoot (a climb at 1.1 m/s once). So its velocity integrators are switched off for the
        session (RAM parameters, back at the next boot: the position loop's own integrator stays), and its
        base thrust is the profile's hover thrust (36000 by default, 38421 for the crazyflie21 profile).
        """
        hover = int(round(self._thrust.command(self._mass * GRAVITY)))
        self._write_parameter(cf, "posCtlPid.thrustBase", _PARAM_UINT16, hover, missing_ok=True)
        for axis in "xyz":
            self._write_parameter(cf, f"velCtlPid.v{axis}Ki", _PARAM_FLOAT, 0.0, missing_ok=True)

    def _write_parameter(self, cf, complete_name: str, type_code: int, value, timeout: float = 0.5,
                         attempts: int = 8, missing_ok: bool = False) -> None:
        """Set a parameter by name (the parameter values need not have been read) and wait for the vehicle's
        answer, so that writes take effect in order (the initial pose before the estimator's reset).

        The firmware answers a set-by-name on the parameter port's misc channel with the command, the
        name and an error code (``param_logic.c``, ``paramSetByName``). LinkError when it refuses, or
        does not answer ``attempts`` times within ``timeout`` s; a parameter the vehicle does not have is
        noted in :meth:`health` and skipped with ``missing_ok``. Many short attempts (8 x 0.5 s) rather
        than a few long ones: the SITL firmware's socket drops requests now and then (one write went
        unanswered 3 x 1 s in a module run of 2026-12-24), and a repeated write is harmless.
        """
        from cflib.crtp.crtpstack import CRTPPort

        head = bytes([0]) + complete_name.replace(".", "\0").encode("ascii") + b"\0"
        answers: list[int] = []
        answered = threading.Event()

        def on_param(packet) -> None:
            data = bytes(packet.data)
            if packet.channel == 3 and data[:len(head)] == head and len(data) > len(head):
                answers.append(data[len(head)])
                answered.set()

        callback = self._guarded("parameter answer", on_param)
        cf.add_port_callback(CRTPPort.PARAM, callback)
        try:
            for _ in range(attempts):
                cf.param.set_value_raw(complete_name, type_code, value)
                if answered.wait(timeout):
                    break
            else:
                raise LinkError(f"{self.name}: the vehicle did not answer setting {complete_name} = {value} "
                                f"({attempts} tries, {timeout:g} s each)")
        finally:
            cf.remove_port_callback(CRTPPort.PARAM, callback)
        if answers[0] == errno.ENOENT and missing_ok:
            self._report(f"the vehicle has no parameter {complete_name}; not set")
        elif answers[0]:
            raise LinkError(f"{self.name}: the vehicle refused {complete_name} = {value} (error {answers[0]})")

    def _positioning_pose(self, cf, timeout: float) -> tuple[tuple[float, float, float], float] | None:
        """Where the positioning system has the vehicle: the localization service's last external pose
        (``locSrv``: position m, yaw rad), read in a short log block; the estimate's where the vehicle logs
        none or has heard no pose (a Lighthouse or Loco deck feeds the estimator directly); None without
        either."""
        from cflib.crazyflie.log import LogConfig

        toc = cf.log.toc
        names = [f"locSrv.{name}" for name in ("x", "y", "z", "qx", "qy", "qz", "qw")]
        rows: deque[dict] = deque(maxlen=1)
        config = None
        if all(toc.get_element_by_complete_name(name) is not None for name in names):
            config = LogConfig("flightops_pose", 20)  # position as FP16 (2 mm at 4 m): 22 bytes, under 26
            for name in names:
                config.add_variable(name, "FP16" if name[-1] in "xyz" and "q" not in name else "float")
            config.data_received_cb.add_callback(self._guarded("pose log block", lambda _t, data, _c: rows.append(data)))
            cf.log.add_config(config)
            config.start()
            deadline = time.monotonic() + timeout
            try:
                while time.monotonic() < deadline:
                    if rows:
                        data = rows[-1]
                        q = np.array([data["locSrv.qw"], data["locSrv.qx"], data["locSrv.qy"], data["locSrv.qz"]])
                        if abs(np.linalg.norm(q) - 1.0) < 0.05:
                            return (data["locSrv.x"], data["locSrv.y"], data["locSrv.z"]), yaw_of(q / np.linalg.norm(q))
                    time.sleep(0.02)
            finally:
                try:
                    config.delete()
                except Exception:
                    pass
        state = self._stream.latest
        if state is None:
            return None
        return tuple(float(v) for v in state.position), yaw_of(state.quaternion)

    # --- the state stream --------------------------------------------------------------------------
    def latest_state(self) -> LinkState | None:
        return self._stream.latest

    def vehicle_clock(self) -> float:
        """The vehicle's clock now (s): the newest state's log timestamp plus the host time since it
        arrived (the host's monotonic clock before the first state)."""
        state = self._stream.latest
        now = time.monotonic()
        clock = None if state is None else state.vehicle_clock(now)
        return now if clock is None else clock

    def last_heard(self) -> float | None:
        """Monotonic time of the last ping echo or state from the vehicle (the link's pulse)."""
        latest = self._stream.latest
        heard = self._last_heard
        if latest is None:
            return heard
        return latest.received if heard is None else max(heard, latest.received)

    def _on_echo(self, packet) -> None:
        if len(packet.data) != 9:
            return
        header, sent = struct.unpack("<Bd", packet.data)
        if header != 0:
            return
        now = time.monotonic()
        self._last_heard = now
        self._statistics.echo(now, time.time() - sent)

    def _on_sent(self, packet) -> None:
        if packet.port == 15 and packet.channel == 0:
            self._statistics.ping_sent()

    # --- commands ----------------------------------------------------------------------------------
    def _crazyflie(self):
        cf = self._cf
        if cf is None:
            raise LinkError(f"{self.name}: not connected")
        return cf

    def thrust_command(self, newtons: float) -> int:
        """The 16-bit thrust for ``newtons`` of collective thrust, clamped to 0-60000."""
        command = self._thrust.command(newtons)
        if command > MAX_COMMAND:
            self._thrust_clamps += 1
            command = MAX_COMMAND
        return int(round(command))

    def send_attitude(self, setpoint: AttitudeSetpoint) -> None:
        self._trajectory.cancel()
        self._landing.cancel()
        values = (setpoint.roll, setpoint.pitch, setpoint.yaw_rate, setpoint.thrust)
        if not all(math.isfinite(v) for v in values):
            raise LinkError(f"{self.name}: refusing a non-finite attitude setpoint {values}")
        roll, pitch, yaw_rate = setpoint.roll, setpoint.pitch, setpoint.yaw_rate
        state = self._stream.latest
        if state is not None and math.isfinite(setpoint.yaw):
            # the firmware applies roll and pitch at its own heading, and takes yaw as a rate (heading.py)
            heading = yaw_of(state.quaternion)
            roll, pitch = tilt_at_heading(roll, pitch, setpoint.yaw, heading)
            yaw_rate += heading_rate(setpoint.yaw, heading)
        cf = self._crazyflie()
        # the firmware negates the legacy yaw rate ("legacy rate input is inverted"): clockwise-positive
        cf.commander.send_setpoint(math.degrees(roll), math.degrees(pitch), -math.degrees(yaw_rate),
                                   self.thrust_command(setpoint.thrust))
        self._statistics.command_sent(time.monotonic())

    def send_full_state(self, setpoint: FullStateSetpoint) -> None:
        self._trajectory.cancel()
        self._landing.cancel()
        vectors = [np.asarray(v, dtype=float).reshape(3) for v in
                   (setpoint.position, setpoint.velocity, setpoint.acceleration)]
        for label, vector in zip(("position", "velocity", "acceleration"), vectors):
            if not np.all(np.isfinite(vector)) or np.any(np.abs(vector) * 1000.0 > 32767):
                raise LinkError(f"{self.name}: full-state {label} {vector.tolist()} is not finite or exceeds the "
                                "packet's +-32.767 (m, m/s, m/s^2 in int16 thousandths)")
        if not math.isfinite(setpoint.yaw):
            raise LinkError(f"{self.name}: refusing a non-finite yaw")
        half = setpoint.yaw / 2.0
        cf = self._crazyflie()
        cf.commander.send_full_state_setpoint(vectors[0], vectors[1], vectors[2],
                                              [0.0, 0.0, math.sin(half), math.cos(half)], 0.0, 0.0, 0.0)
        self._statistics.command_sent(time.monotonic())

    @staticmethod
    def _hand_over_to_high_level(cf) -> None:
        # A streamed setpoint outranks the high-level commander until told the stream has stopped (on the
        # ground, or with a plan the planner flies already: a landing is handed over by LandingHandover).
        cf.commander.send_notify_setpoint_stop(0)

    def takeoff(self, height: float, duration: float) -> None:
        self._trajectory.cancel()
        self._landing.cancel()
        if not (math.isfinite(height) and height > 0 and duration > 0):
            raise LinkError(f"{self.name}: take-off needs a height > 0 m and a duration > 0 s")
        cf = self._crazyflie()
        state = self._stream.latest
        self._ground_z = float(state.position[2]) if state is not None else 0.0
        self._hand_over_to_high_level(cf)
        cf.high_level_commander.takeoff(self._ground_z + height, duration, yaw=None)

    def land(self, duration: float) -> None:
        """The vehicle's own landing (high-level commander), handed over with care
        (:class:`~flightops.fly.links.cflib_handover.LandingHandover`); safe to ask again."""
        self._trajectory.cancel()
        if not duration > 0:
            raise LinkError(f"{self.name}: landing needs a duration > 0 s")
        self._landing.land(self._crazyflie(), self._ground_z if self._ground_z is not None else 0.0, duration)

    def trajectory_capacity(self) -> int:
        """How many poly4d pieces the vehicle's trajectory memory holds (31 on a Crazyflie 2.1)."""
        return self._trajectory.capacity(self._crazyflie())

    def upload_trajectory(self, pieces: Sequence[TrajectoryPiece], timeout: float) -> None:
        """Write the trajectory into the trajectory memory; split it when it does not fit
        (:class:`~flightops.fly.links.cflib_trajectory.TrajectoryMemory`)."""
        self._trajectory.upload(self._crazyflie(), pieces, timeout)

    def start_trajectory(self) -> None:
        """Start the uploaded trajectory (world coordinates); a split one goes on in a sequencer thread."""
        self._landing.cancel()
        cf = self._crazyflie()
        self._hand_over_to_high_level(cf)
        self._trajectory.start(cf)

    def arm(self, timeout: float) -> None:
        cf = self._crazyflie()
        deadline = time.monotonic() + timeout
        for _ in range(THRUST_LOCK_REPEATS):  # the firmware's thrust lock opens on a zero-thrust setpoint
            cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)
            time.sleep(0.01)
        if not self._stream.has_supervisor_info:
            cf.supervisor.send_arming_request(True)
            self._report("the vehicle does not log supervisor.info; arming sent but not confirmed")
            return
        while True:
            bits = self._stream.supervisor_bits
            if bits is not None and bits >> BIT_LOCKED & 1:
                raise LinkError(f"{self.name}: the Crazyflie is locked (after an emergency stop, a tumble or a "
                                "watchdog timeout in flight): restart it")
            if bits is not None and bits >> BIT_ARMED & 1:
                return
            if time.monotonic() >= deadline:
                shown = ", ".join(decode_supervisor_bits(bits)) if bits is not None else "no state"
                raise LinkError(f"{self.name}: not armed within {timeout:g} s (supervisor: {shown})")
            cf.supervisor.send_arming_request(True)
            time.sleep(min(0.2, max(0.0, deadline - time.monotonic())))

    def disarm(self, timeout: float) -> None:
        """Stop the motors and disarm, without locking the Crazyflie.

        The supervisor counts the vehicle as flying until its motors have been off for 2 s (the
        firmware's is-flying hysteresis), and in that state both a disarm request and a commander
        watchdog timeout (no setpoint for 2 s) are an exception in flight: free fall, then locked
        until a reboot. So zero-thrust setpoints are streamed (motors off, watchdog fed) until the
        supervisor stops reporting "flying", and only then is the disarm asked for. A brushed
        Crazyflie re-arms itself at once (auto-arming): stopped motors are all we can ask of it.
        """
        self._landing.cancel()
        cf = self._crazyflie()
        deadline = time.monotonic() + timeout
        cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)
        if not self._stream.has_supervisor_info:
            cf.supervisor.send_arming_request(False)
            return
        while True:
            bits = self._stream.supervisor_bits
            if bits is not None and not bits >> BIT_FLYING & 1:
                break
            if time.monotonic() >= deadline:
                raise LinkError(f"{self.name}: the supervisor still reports flying {timeout:g} s after the motors "
                                "stopped; not disarmed (a disarm while flying locks the Crazyflie)")
            time.sleep(0.05)
            cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)
        cf.commander.send_stop_setpoint()
        cf.supervisor.send_arming_request(False)
        while time.monotonic() < deadline:
            bits = self._stream.supervisor_bits
            if bits is not None and (not bits >> BIT_ARMED & 1 or bits >> BIT_AUTO_ARMED & 1):
                return
            time.sleep(0.05)

    def emergency_stop(self) -> None:
        self._trajectory.cancel()
        self._landing.cancel()
        cf = self._cf
        if cf is None:
            return
        for _ in range(2):  # no acknowledgement exists; send twice against a lost packet
            cf.supervisor.send_emergency_stop()
            cf.commander.send_stop_setpoint()

    # --- statistics --------------------------------------------------------------------------------
    def stats(self) -> LinkStats:
        figures = self._statistics.snapshot(time.monotonic(), self._connected_at)
        bits = self._stream.supervisor_bits
        extra = {
            "rtt_p50_s": figures.rtt_p50_s, "rtt_max_s": figures.rtt_max_s,
            "pings_sent": figures.pings_sent, "echoes": figures.echoes,
            "thrust_clamps": self._thrust_clamps,
            "trajectory_chunks": self._trajectory.chunks, "trajectory_chunks_started": self._trajectory.chunks_started,
            "supervisor": decode_supervisor_bits(bits) if bits is not None else [],
            "link_alive": self._link_alive,
        }
        return LinkStats(state_rate_hz=figures.state_rate_hz, command_rate_hz=figures.command_rate_hz,
                         latency_s=figures.latency_s, loss=figures.loss, extra=extra)


def default_toc_cache() -> str | None:
    """The folder cflib caches TOCs in: ``$XDG_CACHE_HOME/flightops/cflib-toc`` (``~/.cache`` by default).

    cflib keys each cached TOC by the CRC the vehicle reports, so a firmware with other variables is
    downloaded afresh. With the cache, a connect (and a reconnect over the radio after an outage)
    skips the TOC download: hundreds of packets, seconds on a busy channel, longer than the
    firmware's 2 s commander watchdog. None (no cache) if the folder cannot be made.
    """
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    folder = os.path.join(base, "flightops", "cflib-toc")
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as exc:
        logger.warning("no TOC cache (%s): every connect downloads the TOCs", exc)
        return None
    return folder


def open_cflib_link(uri: str, profile: object = None) -> CflibLink:
    """A (not yet connected) :class:`CflibLink` for a cflib URI, caching TOCs (:func:`default_toc_cache`);
    InputError for a malformed one."""
    return CflibLink(uri, profile, cache_dir=default_toc_cache())
