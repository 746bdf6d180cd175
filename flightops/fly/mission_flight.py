"""``flightops fly NAME.plan --link px4:URL``: PX4 owns the flight, flightops supervises.

For operators who want the autopilot to fly: the waypoints of a QGroundControl ``.plan`` (the
``flightops plan --export qgc`` file) are uploaded with the MAVLink mission protocol and flown in
AUTO.MISSION. The supervisor runs the same preflight checks on the state stream, logs the flight
to MCAP, follows the mission progress and watches the battery, the link and Ctrl-C: the first
Ctrl-C (or a low battery) commands PX4's own landing, a second one stops the motors. The flight
is complete when every mission item was reached and the vehicle has landed and disarmed.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightops.errors import InputError
from flightops.fly.clock import MonotonicClock
from flightops.fly.executor import FailsafeEvent, FlightReport
from flightops.fly.link import CAP_MISSION, LinkError, LinkState
from flightops.fly.phases import Failsafe, Outcome, Phase
from flightops.fly.preflight import FlightLimits, PreflightRefused, steady_bound_for
from flightops.fly.rate import RateMonitor


@dataclass
class MissionRequest:
    plan: str
    link: str
    log_dir: str | None = "logs"
    vehicle: str = "px4_x500"
    limits: FlightLimits = field(default_factory=FlightLimits)
    connect_timeout: float = 10.0
    time_limit: float = 1800.0  # s in AUTO.MISSION before the supervisor lands the vehicle


def _progress(link) -> tuple[int, int | None]:
    """(items reached so far, total if the link knows it), from the adapter's statistics."""
    extra = link.stats().extra
    if extra.get("mission_progress"):
        current, total = extra["mission_progress"]
        return int(current), int(total)
    reached = extra.get("mission_reached") or []
    return (max(reached) + 1 if reached else 0), None


class MissionSupervisor:
    """Upload, start and supervise an AUTO.MISSION flight over a PX4 link."""

    def __init__(self, link, items, limits: FlightLimits, recorder=None, time_limit: float = 1800.0,
                 clock=None, rate_hz: float = 20.0, connect_timeout: float = 10.0):
        if CAP_MISSION not in getattr(link, "capabilities", ()) and not hasattr(link, "upload_mission"):
            raise InputError("--link", "", "a PX4 link (px4:URL or mavlink:URL) to fly a .plan mission", link.name)
        self.link = link
        self.items = list(items)
        self.limits = steady_bound_for(limits, "px4")
        self.recorder = recorder
        self.time_limit = time_limit
        self.clock = clock or MonotonicClock()
        self.rate_hz = rate_hz
        self.connect_timeout = connect_timeout
        self._link_gave_up = False
        self._interrupts = 0
        self._lock = threading.Lock()
        self._t0 = self.clock.now()
        self._epoch_ns = time.time_ns()
        self.phase = Phase.CONNECT
        self._phases: list[tuple[float, str]] = [(0.0, Phase.CONNECT.name)]
        self._failsafes: list[FailsafeEvent] = []
        self._monitor = RateMonitor(rate_hz)
        self._final: LinkState | None = None
        self._seen: float | None = None

    def request_stop(self) -> None:
        with self._lock:
            self._interrupts += 1

    def _t(self) -> float:
        return self.clock.now() - self._t0

    def _ns(self, t: float) -> int:
        return self._epoch_ns + int(t * 1e9)

    def _record(self, name: str, *args) -> None:
        if self.recorder is not None:
            t = self._t()
            getattr(self.recorder, name)(t, self._ns(t), *args)

    def _enter(self, phase: Phase, why: str) -> None:
        self.phase = phase
        self._phases.append((self._t(), phase.name))
        self._record("mode", phase.name)
        self._record("event", "info", "phase", f"{phase.name}: {phase.value} ({why})")

    def _failsafe(self, failsafe: Failsafe, detail: str = "") -> None:
        self._failsafes.append(FailsafeEvent(self._t(), failsafe, detail))
        self._record("event", "warning", "failsafe", f"{failsafe.name}: {failsafe.value}" + (f" ({detail})" if detail else ""))

    def run(self) -> FlightReport:
        link = self.link
        try:
            link.connect(self.connect_timeout)
            self._enter(Phase.PREFLIGHT, "link up")
            self._preflight()
            link.upload_mission(self.items, 20.0)
            self._record("event", "info", "upload", f"uploaded {len(self.items)} mission items")
            self._enter(Phase.ARM, "mission uploaded")
            link.start_mission(15.0)
        except (LinkError, PreflightRefused) as exc:
            self._record("event", "error", "refused", str(exc))
            link.close()
            raise
        self._enter(Phase.MISSION, "AUTO.MISSION")
        mission_start = self.clock.now()
        completed = self._supervise()
        in_mission = self.clock.now() - mission_start
        link.close()
        if self.phase == Phase.ABORT:
            outcome = Outcome.EMERGENCY_STOP
        elif completed and not self._failsafes:
            outcome = Outcome.COMPLETED
        elif self._link_gave_up:
            outcome = Outcome.LINK_LOST
        else:
            outcome = Outcome.LANDED_EARLY
        reached, total = _progress(link)
        return FlightReport(outcome=outcome, phases=self._phases, failsafes=self._failsafes,
                            timing=self._monitor.timing(), mission_time_flown=in_mission,
                            mission_duration=math.nan, tracking_rms=math.nan, tracking_max=math.nan,
                            final_state=self._final,
                            link_stats={"state_rate_hz": link.stats().state_rate_hz, "mission_items": len(self.items),
                                        "mission_items_reached": reached})

    def _preflight(self) -> None:
        deadline = self.clock.now() + 1.0
        states = []
        while self.clock.now() < deadline:
            state = self.link.latest_state()
            if state is not None and state.received != self._seen:
                self._seen = state.received
                states.append(state)
                self._record_state(state)
            self.clock.sleep_until(self.clock.now() + 0.02)
        if not states or states[-1].age(self.clock.now()) > 0.5:
            raise PreflightRefused("preflight: no fresh state estimate from the vehicle")
        spread = np.array([s.position for s in states]).std(axis=0).max() if len(states) > 1 else 0.0
        if spread > self.limits.steady_position_std:
            raise PreflightRefused(f"preflight: the position estimate is not steady (std {spread * 100:.1f} cm, "
                                   f"bound {self.limits.steady_position_std * 100:.1f} cm)")
        volts = states[-1].battery_voltage
        if math.isfinite(self.limits.battery_min_v) and not (math.isfinite(volts) and volts >= self.limits.battery_min_v):
            raise PreflightRefused(f"preflight: battery at {volts:.2f} V, below {self.limits.battery_min_v:.2f} V")
        if states[-1].armed:
            raise PreflightRefused("preflight: the vehicle is already armed")

    def _record_state(self, state: LinkState) -> None:
        self._final = state
        if self.recorder is not None:
            t = state.received - self._t0
            self.recorder.state(t, self._ns(t), state.position, state.velocity, state.quaternion, state.body_rates,
                                state.battery_voltage, vehicle_stamp=state.vehicle_time)

    def _supervise(self) -> bool:
        period = 1.0 / self.rate_hz
        start = self.clock.now()
        deadline = start
        was_airborne = False
        landing_asked = False
        last_progress = -1
        while True:
            now = self.clock.now()
            self._monitor.record(now, deadline, 0.0)
            with self._lock:
                interrupts = self._interrupts
            state = self.link.latest_state()
            if state is not None and state.received != self._seen:
                self._seen = state.received
                self._record_state(state)
            heard = self.link.last_heard()
            if heard is None or now - heard > self.limits.link_lost_after:
                if not any(e.failsafe == Failsafe.LINK_LOST for e in self._failsafes):
                    self._failsafe(Failsafe.LINK_LOST, "PX4's own data-link-loss action takes over")
                if now - (heard or start) > self.limits.link_reconnect_timeout:
                    self._record("event", "error", "link", "the link did not come back")
                    self._link_gave_up = True
                    return False
            reached, total = _progress(self.link)
            if reached != last_progress:
                last_progress = reached
                if reached:  # a count of items done (MAVSDK's progress.current), not an item's index
                    self._record("event", "info", "mission",
                                 f"{reached} of {total or len(self.items)} mission items done")
            if interrupts >= 2 and self.phase != Phase.ABORT:
                self._failsafe(Failsafe.SECOND_INTERRUPT)
                self.link.emergency_stop()
                self._enter(Phase.ABORT, "second interrupt")
                return False
            if state is not None:
                airborne = state.armed and state.landed is False
                was_airborne = was_airborne or airborne
                if interrupts == 1 and not landing_asked:
                    self._failsafe(Failsafe.INTERRUPT)
                    landing_asked = self._land("interrupted")
                low = self.limits.battery_land_v
                if math.isfinite(low) and math.isfinite(state.battery_voltage) and state.battery_voltage < low \
                        and not landing_asked and was_airborne:
                    self._failsafe(Failsafe.BATTERY_LOW, f"{state.battery_voltage:.2f} V")
                    landing_asked = self._land("battery low")
                if now - start > self.time_limit and not landing_asked:
                    self._record("event", "warning", "mission", "mission time limit: landing")
                    self._failsafe(Failsafe.TIME_LIMIT, f"{self.time_limit:.0f} s")
                    landing_asked = self._land("time limit")
                if was_airborne and not state.armed and state.landed is not False:
                    self._enter(Phase.DONE, "landed and disarmed")
                    total_items = total or len(self.items)
                    return reached >= total_items or (total is None and reached >= self._last_nav_index() + 1)
            deadline += period
            self.clock.sleep_until(deadline)

    def _last_nav_index(self) -> int:
        # The last item that is a position PX4 reports reaching (RTL and LAND items may not be).
        return max(0, len(self.items) - 2)

    def _land(self, why: str) -> bool:
        try:
            self.link.land(10.0)
        except LinkError as exc:
            self._record("event", "error", "landing", str(exc))
            return False
        self._enter(Phase.LAND, why)
        return True


def fly_mission_file(request: MissionRequest, on_supervisor=None) -> FlightReport:
    """Upload and fly a QGroundControl ``.plan`` in AUTO.MISSION (the library form of ``flightops fly NAME.plan``)."""
    from flightops.fly.links import open_link, parse_link_spec
    from flightops.fly.links.px4_mission import read_qgc_plan
    from flightops.fly.recording import FlightLogRecorder, log_path_for
    from flightops.vehicle.profiles import get_profile

    scheme, _ = parse_link_spec(request.link)
    if scheme not in ("px4", "mavlink"):
        raise InputError("--link", "", "px4:URL or mavlink:URL (a .plan mission flies in PX4's AUTO.MISSION)",
                         request.link)
    items = read_qgc_plan(request.plan)
    profile = get_profile(request.vehicle)
    link = open_link(request.link, profile)
    recorder = None
    log_path = None
    if request.log_dir is not None:
        log_path = log_path_for(request.log_dir, Path(request.plan).stem, scheme)
        recorder = FlightLogRecorder.open(log_path, mission={"name": Path(request.plan).stem, "plan": request.plan},
                                          vehicle={"profile": profile.name, "link": request.link},
                                          controller={"name": "px4-auto-mission", "control": "mission"}, plan_json=None,
                                          setpoints_csv=None)
    supervisor = MissionSupervisor(link, items, request.limits, recorder=recorder, time_limit=request.time_limit,
                                   connect_timeout=request.connect_timeout)
    if on_supervisor is not None:
        on_supervisor(supervisor)
    try:
        report = supervisor.run()
    finally:
        if recorder is not None:
            recorder.close()
    report.log_path = str(log_path) if log_path else None
    return report
