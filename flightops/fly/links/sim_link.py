"""``--link sim``: the in-process simulated vehicle behind the :class:`VehicleLink` interface.

The vehicle is :class:`flightops.sim.quadrotor.SimulatedQuadrotor` (the same physics core and
onboard inner loop the protocol peers fly). The link brings its own lock-step clock: the
executor's ``sleep_until`` advances the simulation instead of sleeping, so a simulated flight is
deterministic for a seed and runs as fast as the machine allows, through the same executor code
as a real flight.

What a real link's vehicle would do on its own, this link's "firmware" does: it publishes the
measured state at ``state_rate_hz`` (motion-capture-like noise and latency from the profile's
sensor model), and flies an onboard landing (a descending full-state setpoint, then motors off)
when asked to land. Faults come from the :class:`~flightops.sim.faults.FaultPlan` every simulated
vehicle takes, in simulated seconds from the start of the link; of it this link models what an
in-process vehicle can have: stalls (the estimate stops updating, the link stays alive), cuts
(nothing arrives and nothing is delivered), battery sags and pushes.
"""

from __future__ import annotations

import numpy as np

from flightops.errors import InputError
from flightops.fly.link import (CAP_ATTITUDE, CAP_FULL_STATE, AttitudeSetpoint, FullStateSetpoint, LinkError,
                                LinkState, LinkStats)
from flightops.setpoints import Setpoint
from flightops.sim.faults import FaultPlan


#: What the in-process link models of a fault plan.
SIM_LINK_FAULTS = ("cuts", "stalls", "sags", "pushes")


class SimClock:
    """Lock-step clock: sleeping advances the link's simulated vehicle."""

    def __init__(self, link: "InProcessSimLink"):
        self._link = link

    def now(self) -> float:
        return self._link.vehicle.t

    def sleep_until(self, deadline: float) -> None:
        self._link.advance_to(deadline)


class InProcessSimLink:
    """The in-process simulator as a link (see the module docstring).

    Parameters
    ----------
    profile
        The vehicle profile (``flightops.vehicle.profiles.VehicleProfile``).
    seed
        Seeds the vehicle's parameters, disturbances and sensor noise.
    start
        Where the vehicle rests on the ground (x, y) m; z is ignored.
    uncertainty
        ``None`` (nominal vehicle, the profile's sensor noise) or a
        ``flightops.sim.uncertainty.UncertaintyModel`` (Table I).
    state_rate_hz
        How often the estimate is published, Hz.
    faults
        What goes wrong, and when (s of simulated time); InputError for a fault this link does not
        model (see :data:`SIM_LINK_FAULTS`).
    """

    name = "in-process simulator"
    capabilities = frozenset({CAP_ATTITUDE, CAP_FULL_STATE})

    def __init__(self, profile, seed: int = 0, start=(0.0, 0.0, 0.0), uncertainty=None, state_rate_hz: float = 100.0,
                 physics_rate_hz: float = 500.0, faults: FaultPlan | None = None, landing_speed: float = 0.3):
        from flightops.sim.quadrotor import build_quadrotor

        self.profile = profile
        self.vehicle = build_quadrotor(profile, seed, physics_rate_hz, uncertainty, start=start)
        self.clock = SimClock(self)
        self.physics_dt = 1.0 / physics_rate_hz
        self.faults = faults or FaultPlan()
        self.faults.require_only(SIM_LINK_FAULTS, "the in-process simulator")
        self.state_period = 1.0 / state_rate_hz
        self.landing_speed = landing_speed
        self._latest: LinkState | None = None
        self._last_heard: float | None = None
        self._next_state = 0.0
        self._armed = False
        self._connected = False
        self._landing_from: tuple[float, np.ndarray] | None = None
        self._states = 0
        self._commands = 0
        self._reported_crash = False
        self._sag_applied = 0.0
        self._push_applied = np.zeros(3)

    # ---------------------------------------------------------------- the vehicle's side

    def advance_to(self, deadline: float) -> None:
        """Advance the simulation to ``deadline`` (s) in whole physics steps, publishing states on the way.

        Time moves only in whole steps (the physics integrates nothing shorter), so the loop
        compares against half a step: a deadline a rounding error ahead never spins.
        """
        vehicle = self.vehicle
        half = 0.5 * self.physics_dt
        while vehicle.t + half <= deadline:
            if vehicle.t + half >= self._next_state:
                self._publish()
                self._next_state += self.state_period
            self._apply_faults(vehicle.t)
            self._fly_onboard_landing()
            vehicle.advance(self.physics_dt)
        if vehicle.t + half >= self._next_state:
            self._publish()
            self._next_state += self.state_period

    def _apply_faults(self, t: float) -> None:
        faults = self.faults
        if faults.sags:
            sag = faults.voltage_drop_at(t)
            if sag != self._sag_applied:
                self.vehicle.set_battery_sag(sag)
                self._sag_applied = sag
        if faults.pushes:
            force = faults.push_at(t)
            if not np.array_equal(force, self._push_applied):
                self.vehicle.set_disturbance(force)
                self._push_applied = force

    def _fly_onboard_landing(self) -> None:
        if self._landing_from is None:
            return
        t0, start = self._landing_from
        state = self.vehicle.state
        if state.landed and state.position[2] < 0.05 and self.vehicle.t - t0 > 0.5:
            self.vehicle.command_motors_off()
            self._landing_from = None
            self._armed = False
            return
        z = max(start[2] - self.landing_speed * (self.vehicle.t - t0), -0.1)
        vz = -self.landing_speed if z > -0.1 else 0.0
        self.vehicle.command_position(Setpoint(self.vehicle.t, np.array([start[0], start[1], z]),
                                               np.array([0.0, 0.0, vz]), np.zeros(3), 0.0, -1))

    def _publish(self) -> None:
        t = self.vehicle.t
        faults = self.faults
        if faults.is_cut(t):
            return
        self._last_heard = t
        if faults.is_stalled(t):
            return
        state = self.vehicle.state
        position, velocity = self.vehicle.measure()
        self._latest = LinkState(received=t, vehicle_time=t, position=position, velocity=velocity,
                                 quaternion=state.quaternion, body_rates=state.body_rates,
                                 battery_voltage=state.battery_voltage, armed=self._armed and state.armed,
                                 landed=state.landed, mode=self.vehicle.mode)
        self._states += 1

    def _delivered(self) -> bool:
        return self._connected and not self.faults.is_cut(self.vehicle.t)

    # ---------------------------------------------------------------- VehicleLink

    def connect(self, timeout: float) -> None:
        if self.faults.is_cut(self.vehicle.t):
            self.advance_to(self.vehicle.t + min(timeout, 0.5))
            raise LinkError("the simulated vehicle does not answer (link cut by fault injection)")
        self._connected = True
        self.advance_to(self.vehicle.t + self.state_period)

    def latest_state(self) -> LinkState | None:
        return self._latest

    def last_heard(self) -> float | None:
        return self._last_heard

    def prepare(self, timeout: float, own_tracking: bool = False) -> None:
        """Nothing to ready: the simulated estimator is the truth plus noise."""

    def arm(self, timeout: float) -> None:
        if not self._delivered():
            raise LinkError("cannot arm: the simulated vehicle does not answer")
        if self.vehicle.state.crashed:
            raise LinkError("cannot arm: the simulated vehicle has crashed")
        self._armed = True

    def disarm(self, timeout: float) -> None:
        if self._delivered():
            self.vehicle.command_motors_off()
            self._armed = False
            self._landing_from = None

    def send_attitude(self, setpoint: AttitudeSetpoint) -> None:
        if not (self._delivered() and self._armed) or self._landing_from is not None:
            return
        self._commands += 1
        if setpoint.thrust <= 0.0:
            self.vehicle.command_motors_off()
            return
        self.vehicle.command_attitude(setpoint.roll, setpoint.pitch, setpoint.thrust, yaw=setpoint.yaw)

    def send_full_state(self, setpoint: FullStateSetpoint) -> None:
        if not (self._delivered() and self._armed) or self._landing_from is not None:
            return
        self._commands += 1
        self.vehicle.command_position(Setpoint(self.vehicle.t, np.asarray(setpoint.position, dtype=float),
                                               np.asarray(setpoint.velocity, dtype=float),
                                               np.asarray(setpoint.acceleration, dtype=float), setpoint.yaw, -1))

    def takeoff(self, height: float, duration: float) -> None:
        raise LinkError("the in-process simulator has no onboard take-off (fly --control nlhinf or onboard)")

    def land(self, duration: float) -> None:
        if self._delivered() and self._armed and self._landing_from is None:
            self._landing_from = (self.vehicle.t, self.vehicle.state.position.copy())

    def upload_trajectory(self, pieces, timeout: float) -> None:
        raise LinkError("the in-process simulator has no trajectory memory (use --control nlhinf or onboard)")

    def start_trajectory(self) -> None:
        raise LinkError("the in-process simulator has no trajectory memory")

    def emergency_stop(self) -> None:
        self.vehicle.command_motors_off()
        self._armed = False
        self._landing_from = None

    def stats(self) -> LinkStats:
        elapsed = max(self.vehicle.t, 1e-9)
        return LinkStats(state_rate_hz=self._states / elapsed, command_rate_hz=self._commands / elapsed,
                         latency_s=0.0, loss=0.0)

    def health(self) -> str | None:
        state = self.vehicle.state
        if state.crashed and not self._reported_crash:
            self._reported_crash = True
            return f"the simulated vehicle crashed ({state.crash_reason.name.lower()})"
        return None

    def close(self) -> None:
        self._connected = False


def open_sim_link(rest: str, profile) -> InProcessSimLink:
    """``sim`` or ``sim:seed=N``: the in-process simulator for ``profile``."""
    seed = 0
    if rest:
        key, _, value = rest.partition("=")
        if key != "seed" or not value.isdigit():
            raise InputError("--link", "", "sim or sim:seed=N", f"sim:{rest}")
        seed = int(value)
    if isinstance(profile, str) or profile is None:
        from flightops.vehicle.profiles import get_profile

        profile = get_profile(profile or "paper")
    return InProcessSimLink(profile, seed=seed)
