"""One flight from a setpoint file: validate, open the link, log, run the executor, close the log.

:func:`fly_file` is the public function behind ``flightops fly`` (and ``flightops demo``'s flight).
Everything that can be refused is refused before anything is connected: the setpoint file, the
geofence, the vehicle's envelope, the link spec, the control mode for that link. Then the log is
opened, and whatever happens in the air (a failsafe, Ctrl-C, an exception in the executor) the
log is closed so that it stays readable.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

from flightops.errors import InputError
from flightops.fly.envelope import flight_envelope
from flightops.fly.executor import CONTROL_MODES, ExecutorConfig, FlightExecutor, FlightReport
from flightops.fly.link import VehicleLink
from flightops.fly.preflight import FlightLimits, check_plan, steady_bound_for
from flightops.fly.recording import FlightLogRecorder, log_path_for, read_plan_json
from flightops.setpoints import SetpointTable, read_setpoints

#: Default outer-loop rates per link scheme (Hz): cflib's legacy commander is usually streamed at
#: 100 Hz; PX4 offboard attitude setpoints at 100-250 Hz.
DEFAULT_RATES = {"sim": 100.0, "crazyflie": 100.0, "px4": 100.0, "mavlink": 100.0}


@dataclass
class FlightRequest:
    """What ``flightops fly`` was asked to do (see ``flightops fly --help``)."""

    setpoints: str
    link: str = "sim"
    control: str = "nlhinf"
    rate_hz: float | None = None
    log_dir: str | None = "logs"
    vehicle: str | None = None
    controller: str = "nlhinf"  # the ground outer loop for control=nlhinf: nlhinf, or pid for comparison
    seed: int = 0
    uncertainty: str = "none"  # for --link sim: none or table1
    limits: FlightLimits = field(default_factory=FlightLimits)
    connect_timeout: float = 10.0
    duration: float | None = None  # fly only the first seconds of the file (tests, rehearsals)
    anchor: str | None = None  # plan or start (flightops.fly.links.anchor); None: the link's default
    #: m, plan frame: where the vehicle rests (a fleet vehicle's home); None: below the first setpoint
    anchor_ground: tuple[float, float] | None = None
    #: m: with --anchor start and a file with home_geo, the most the vehicle's GPS origin may put it off
    #: anchor_ground (a fleet: the right vehicle on this link); None: not checked
    anchor_geo_tolerance: float | None = None
    px4_params: dict = field(default_factory=dict)  # --px4-param: written to a PX4 vehicle before the checks
    accept_px4_failsafes: bool = False  # fly although a lost ground station would not end in PX4 landing it
    live: str | None = None  # --live: stream the flight to a rerun viewer (flightops.review.live)
    epoch_ns: int | None = None  # the log's wall-clock time of the executor's t = 0 (a fleet's one clock); None: now


@dataclass
class FlightSession:
    """A validated flight, ready to run."""

    request: FlightRequest
    table: SetpointTable
    profile: object
    link: VehicleLink
    executor: FlightExecutor
    recorder: object | None  # a FlightLogRecorder, or a LiveRecorder around one (--live)
    log_path: Path | None


def prepare_flight(request: FlightRequest, link_factory: Callable[..., VehicleLink] | None = None) -> FlightSession:
    """Validate everything and build the link, controller, log and executor; connect nothing yet.

    Raises
    ------
    InputError
        A bad setpoint file, link spec, profile or option (nothing connected, nothing written).
    """
    from flightops.fly.links import parse_link_spec
    from flightops.vehicle.profiles import get_profile

    scheme, rest = parse_link_spec(request.link)
    if request.control not in CONTROL_MODES:
        raise InputError("--control", "", "one of " + ", ".join(CONTROL_MODES), request.control)
    if request.duration is not None and not (math.isfinite(request.duration) and request.duration > 0):
        raise InputError("--duration", "", "a positive number of seconds", request.duration)
    table = read_setpoints(request.setpoints)
    if request.duration is not None:
        table = table.truncated(request.duration)
    profile = get_profile(request.vehicle, "--vehicle") if request.vehicle else get_profile(
        table.meta.vehicle, f"{request.setpoints}: metadata vehicle (or give --vehicle)")
    envelope = flight_envelope(profile)
    limits = replace(steady_bound_for(request.limits, scheme),
                     max_speed=min(request.limits.max_speed, envelope.max_speed),
                     max_acceleration=min(request.limits.max_acceleration, envelope.max_acceleration))
    check_plan(table, request.setpoints, limits)
    rate = request.rate_hz or DEFAULT_RATES.get(scheme, 100.0)
    if not (10.0 <= rate <= 1000.0) or not math.isfinite(rate):
        raise InputError("--rate", "", "an outer-loop rate between 10 and 1000 Hz", rate)

    pieces = None
    if request.control == "uploaded":
        from flightops.fly.pieces import load_pieces_for, truncate_pieces

        pieces = load_pieces_for(request.setpoints)
        if request.duration is not None:  # exact: the last piece is only cut short
            pieces = truncate_pieces(pieces, table.duration)

    from flightops.fly.links.anchor import ANCHORED_BY_DEFAULT, AnchoredLink, check_anchor, default_anchor

    anchor = check_anchor(request.anchor or default_anchor(scheme))
    if anchor == "geo" and table.meta.home_geo is None:  # before any link exists: nothing to undo
        raise InputError(request.setpoints, "home_geo", "a home_geo line (plan from a mission spec with home_geo) for "
                         "--anchor geo", "none")
    if anchor == "geo" and scheme not in ANCHORED_BY_DEFAULT:
        raise InputError("--anchor", "", "plan or start on this link (geo needs a vehicle that reports its "
                         "estimator origin: px4:URL or mavlink:URL)", anchor)
    link = (link_factory or _default_link)(scheme, rest, request, profile, table)
    if request.px4_params:
        if not hasattr(link, "parameter_overrides"):
            raise InputError("--px4-param", "", "a PX4 link (px4:URL or mavlink:URL)", request.link)
        link.parameter_overrides = dict(request.px4_params)
    if request.accept_px4_failsafes:
        if not hasattr(link, "accept_failsafes"):
            raise InputError("--accept-px4-failsafes", "", "a PX4 link (px4:URL or mavlink:URL)", request.link)
        link.accept_failsafes = True
    if anchor in ("start", "geo"):
        ground = table.position[0] if request.anchor_ground is None else (*request.anchor_ground, 0.0)
        check = (None if anchor != "start" or request.anchor_geo_tolerance is None or table.meta.home_geo is None
                 else (table.meta.home_geo, request.anchor_geo_tolerance))
        link = AnchoredLink(link, ground, home_geo=table.meta.home_geo if anchor == "geo" else None, check_geo=check)
    controller = None
    if request.control == "nlhinf":
        controller = _outer_loop(request.controller, profile, rate, table)

    plan_json = read_plan_json(Path(request.setpoints).with_name(
        Path(request.setpoints).name.replace(".setpoints.csv", ".plan.json")))
    live = None
    if request.live is not None:  # before the log opens: a viewer that cannot start leaves nothing behind
        from flightops.review.live import LiveView

        live = LiveView(request.live, name=table.meta.mission, plan=json.loads(plan_json) if plan_json else None)
    try:
        recorder, log_path = _open_log(request, table, scheme, profile, rate, controller, plan_json)
    except BaseException:
        if live is not None:  # a log that cannot be opened leaves no viewer process behind
            live.close()
        raise
    if live is not None:
        from flightops.review.live import LiveRecorder

        recorder = LiveRecorder(recorder, live)
    config = ExecutorConfig(rate_hz=rate, control=request.control, limits=limits,
                            connect_timeout=request.connect_timeout)
    try:
        executor = FlightExecutor(link, table, config, controller=controller, recorder=recorder,
                                  trajectory_pieces=pieces, epoch_ns=request.epoch_ns)
    except Exception:
        if recorder is not None:
            recorder.close()
        raise
    return FlightSession(request, table, profile, link, executor, recorder, log_path)


def _open_log(request: FlightRequest, table, scheme: str, profile, rate: float, controller, plan_json):
    """The flight's MCAP log (recorder, path), or (None, None) without ``--log``."""
    if request.log_dir is None:
        return None, None
    log_path = log_path_for(request.log_dir, table.meta.mission, scheme)
    recorder = FlightLogRecorder.open(
        log_path,
        mission={"name": table.meta.mission, "setpoints": str(request.setpoints),
                 "plan_hash": table.meta.extra.get("plan_hash", "")},
        vehicle=_vehicle_record(request, table, profile),
        controller=_controller_record(request, rate, controller),
        plan_json=plan_json, setpoints_csv=Path(request.setpoints).read_text())
    return recorder, log_path


def run_flight(session: FlightSession) -> FlightReport:
    """Fly a prepared session; the log is closed (and readable) however the flight ends."""
    try:
        report = session.executor.run()
    finally:
        if session.recorder is not None:
            session.recorder.close()
    report.log_path = str(session.log_path) if session.log_path else None
    return report


def fly_file(request: FlightRequest) -> FlightReport:
    """Prepare and fly (the library form of ``flightops fly``)."""
    return run_flight(prepare_flight(request))


def _default_link(scheme: str, rest: str, request: FlightRequest, profile, table: SetpointTable) -> VehicleLink:
    if scheme == "sim":
        from flightops.fly.links.sim_link import InProcessSimLink
        from flightops.sim.uncertainty import UncertaintyModel

        if rest:
            raise InputError("--link", "", "sim (the seed is --seed)", request.link)
        uncertainty = UncertaintyModel.named(request.uncertainty) if request.uncertainty != "none" else None
        ground = (float(table.position[0, 0]), float(table.position[0, 1]), 0.0)
        return InProcessSimLink(profile, seed=request.seed, start=ground, uncertainty=uncertainty)
    from flightops.fly.links import open_link

    return open_link(request.link, profile)


def _outer_loop(kind: str, profile, rate: float, table: SetpointTable):
    """The ground outer loop for flying ``table``: its tilt ceiling is the mission's (the file's
    ``max_tilt_deg``), and the NLH∞ design is the mission's (:func:`~flightops.control.mission_design.mission_design`,
    the one the simulator and the studies fly)."""
    from flightops.control.nlhinf import default_limits

    max_tilt_deg = table.meta.max_tilt_deg
    limits = default_limits(profile) if max_tilt_deg is None else default_limits(profile, math.radians(max_tilt_deg))
    if kind == "nlhinf":
        from flightops.control.mission_design import MissionDesignInputs, mission_design
        from flightops.control.nlhinf import nlhinf_outer_loop

        design = mission_design(profile, rate, MissionDesignInputs.of_table(table))
        return nlhinf_outer_loop(profile, rate, design=design, limits=limits)
    if kind == "pid":
        from flightops.control.pid import pid_outer_loop

        return pid_outer_loop(profile, rate, limits=limits)
    raise InputError("--controller", "", "nlhinf or pid", kind)


def _vehicle_record(request: FlightRequest, table, profile) -> dict:
    """The log's vehicle metadata: the profile's name, and the file it came from if it is not a shipped one
    (so that ``flightops identify`` and a reviewer find the very profile that flew)."""
    from flightops.vehicle.profiles import is_profile_file

    record = {"profile": profile.name, "link": request.link}
    source = request.vehicle or table.meta.vehicle
    if is_profile_file(source):
        record["profile_file"] = str(Path(source).resolve())
    return record


def _controller_record(request: FlightRequest, rate: float, controller) -> dict:
    outer = request.controller if request.control == "nlhinf" else request.control
    record = {"name": outer, "control": request.control, "outer_loop": outer, "rate_hz": rate}
    describe = getattr(controller, "describe", None)
    if callable(describe):
        record["gains"] = describe()
    return record


def summary_lines(report: FlightReport) -> list[str]:
    """The one-screen summary of a flight."""
    d = report.as_dict()
    lines = [f"flight: {report.outcome.value} (exit code {report.outcome.exit_code})",
             f"  mission {d['mission_time_flown_s']:.1f} of {d['mission_duration_s']:.1f} s flown; "
             f"tracking error rms {d['tracking_rms_m']:.3f} m, max {d['tracking_max_m']:.3f} m"]
    if report.timing:
        t = report.timing
        lines.append(f"  loop {t.achieved_rate_hz:.1f} Hz of {t.target_rate_hz:.0f} Hz; jitter p50 "
                     f"{t.jitter_p50_s * 1000:.2f} ms, p99 {t.jitter_p99_s * 1000:.2f} ms; {t.late_cycles} late cycles")
    link = d["link"]
    if link:
        latency = link.get("latency_s")
        lines.append(f"  link: state {link.get('state_rate_hz', 0):.0f} Hz, commands {link.get('command_rate_hz', 0):.0f} Hz"
                     + (f", latency {latency * 1000:.1f} ms" if latency is not None and math.isfinite(latency) else ""))
        offset = (link.get("extra") or {}).get("anchor_offset_m")
        if offset:
            from flightops.fly.links.anchor import ANCHOR_PLACES

            how = ANCHOR_PLACES.get((link.get("extra") or {}).get("anchor"), "")
            lines.append(f"  anchor: the plan {how}: vehicle frame = plan frame + "
                         f"({offset[0]:.2f}, {offset[1]:.2f}, {offset[2]:.2f}) m")
    if report.failsafes:
        lines.append("  failsafes:")
        lines += [f"    {e.t:7.2f} s  {e.failsafe.name}: {e.failsafe.value}" + (f" ({e.detail})" if e.detail else "")
                  for e in report.failsafes]
    else:
        lines.append("  failsafes: none")
    phases = " -> ".join(p for _, p in report.phases)
    lines.append(f"  phases: {phases}")
    if report.final_state is not None:
        p = report.final_state.position
        lines.append(f"  final position ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m")
    if report.log_path:
        lines.append(f"  log: {report.log_path}  (flightops review {report.log_path})")
    return lines
