"""One flight log turned into what the review shows: tracking error, attitude, and the metrics
of :mod:`flightops.review.metrics`, with the plan's geometry when the log carries the plan."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flightops.errors import InputError
from flightops.flightlog.plan_geometry import PlanGeometry, plan_geometry
from flightops.flightlog.reader import FlightLog
from flightops.review import metrics as m


@dataclass(frozen=True)
class FlightAnalysis:
    """A flight and its derived arrays. error m (N, 3) at the state times (NaN outside the
    setpoints' time span), error_norm m (N,); roll_pitch rad ((N,), (N,)); metrics: a JSON-ready dict."""

    name: str
    log: FlightLog
    geometry: PlanGeometry | None
    plan_hash: str
    error: np.ndarray | None
    error_norm: np.ndarray | None
    error_scale: float
    roll_pitch: tuple[np.ndarray, np.ndarray]
    metrics: dict
    #: (t s, delay s) of the states that carry the vehicle's stamp: how late each arrived above the
    #: fastest delivery near it (:func:`flightops.review.metrics.delivery_delay`); None without stamps.
    state_delay: tuple[np.ndarray, np.ndarray] | None = None


def _arrival(log: FlightLog, geometry: PlanGeometry | None) -> tuple[float, float, float]:
    """d_arv (m), dwell (s), R_s (m): from the attached plan, else the mission spec echo."""
    spec = log.mission.get("spec") if isinstance(log.mission.get("spec"), dict) else {}
    d = geometry.arrival_distance if geometry is not None and geometry.arrival_distance > 0 else None
    dwell = geometry.dwell_time if geometry is not None and geometry.dwell_time > 0 else None
    rs = geometry.sensor_radius if geometry is not None and geometry.sensor_radius > 0 else None
    d = d if d is not None else float(spec.get("arrival_distance", 0.0) or 0.0)
    dwell = dwell if dwell is not None else float(spec.get("dwell_time", 0.0) or 0.0)
    rs = rs if rs is not None else float(spec.get("sensor_radius", 0.0) or 0.0)
    return d, dwell, rs


#: The mode that is the mission phase: our executor's MISSION, else PX4's own (a ULog): its mission mode, or
#: OFFBOARD, in which our executor flies (from take-off to landing, so that window is wider).
MISSION_MODES = ("MISSION", "AUTO_MISSION", "OFFBOARD")


def mission_window(log: FlightLog) -> tuple[float, float] | None:
    """The MISSION phase (s, log time): from the first MISSION mode to the next other mode (or the log's end).

    A flight's whole-log error includes take-off and landing, where a vehicle that lands itself (PX4's
    AUTO.LAND, the Crazyflie's watchdog) leaves the executor's landing reference behind; the MISSION
    window is what the flight was planned for. None for logs without flight modes (``flightops sim``).
    See :data:`MISSION_MODES`.
    """
    modes = [str(x) for x in log.mode.mode]
    phase = next((name for name in MISSION_MODES if name in modes), None)
    if phase is None:
        return None
    k = modes.index(phase)
    start = float(log.mode.t[k])
    later = [float(t) for t, mode in zip(log.mode.t[k + 1:], modes[k + 1:]) if mode != phase]
    end = later[0] if later else float(log.state.t[-1]) if len(log.state) else start
    return start, end


def _error_figures(t: np.ndarray, error: np.ndarray, norm: np.ndarray, rows: np.ndarray) -> dict:
    """ISE per axis, RMS and max of the tracking error over the samples ``rows`` (bool, (N,))."""
    ise = m.ise(t[rows], error[rows])
    return {"ise_m2s": {a: float(ise[k]) for k, a in enumerate("xyz")},
            "rms_error_m": float(np.sqrt(np.mean(norm[rows] ** 2))), "max_error_m": float(norm[rows].max())}


def analyse(log: FlightLog, name: str | None = None) -> FlightAnalysis:
    """Derived arrays and metrics of one flight.

    Raises
    ------
    InputError
        The log's plan attachment is not a valid plan.
    """
    geometry = None
    if log.plan is not None:
        try:
            geometry = plan_geometry(log.plan)
        except ValueError as exc:
            raise InputError(log.path, "attachment plan.json", "a valid Plan JSON document", str(exc)) from None
    state, setpoint, command = log.state, log.setpoint, log.command
    t = state.t
    result: dict = {"name": name or log.name, "log": log.path, "mission": log.mission.get("name", ""),
                    "vehicle": log.vehicle.get("profile", ""), "controller": log.controller.get("name", ""),
                    "complete_log": log.recovery.complete,
                    "duration_s": float(t[-1] - t[0]) if len(t) else 0.0,
                    "distance_m": m.path_length(state.position, state.t), "samples": len(state)}
    error = error_norm = None
    error_scale = 0.0
    if len(state) and len(setpoint) > 1:
        error = m.tracking_error(t, state.position, setpoint.t, setpoint.position)
        outside = (t < setpoint.t[0]) | (t > setpoint.t[-1])
        error[outside] = np.nan
        error_norm = np.linalg.norm(error, axis=1)
        valid = ~outside
        if valid.sum() > 1:
            ev = error[valid]
            result.update(_error_figures(t, error, error_norm, valid))
            result["rms_error_axis_m"] = {a: float(np.sqrt(np.mean(ev[:, k] ** 2))) for k, a in enumerate("xyz")}
            error_scale = float(max(np.percentile(error_norm[valid], 99), 1e-3))
            window = mission_window(log)
            inside = valid & (t >= window[0]) & (t <= window[1]) if window is not None else None
            if inside is not None and inside.sum() > 1:
                result["mission_phase"] = {"start_s": window[0], "end_s": window[1],
                                           **_error_figures(t, error, error_norm, inside)}
    if len(command) > 1:
        u = np.column_stack([command.thrust, command.roll, command.pitch, command.yaw_rate])
        iadu = m.iadu(u)
        thrust_key = "thrust_normalised" if log.vehicle.get("thrust_unit") == "normalised" else "thrust_N"
        result["iadu"] = {thrust_key: float(iadu[0]), "roll_rad": float(iadu[1]), "pitch_rad": float(iadu[2]),
                          "yaw_rate_rad_s": float(iadu[3])}
        result["peak_commanded_roll_deg"] = float(np.degrees(np.abs(command.roll).max()))
        result["peak_commanded_pitch_deg"] = float(np.degrees(np.abs(command.pitch).max()))
    roll_pitch = m.roll_pitch(state.quaternion_wxyz) if len(state) else (np.zeros(0), np.zeros(0))
    if len(state):
        result["peak_tilt_deg"] = float(np.degrees(m.tilt(state.quaternion_wxyz).max()))
        volts = state.battery_v[np.isfinite(state.battery_v) & (state.battery_v > 0)]
        if len(volts):
            result["battery_v"] = {"start": float(volts[0]), "end": float(volts[-1]), "min": float(volts.min())}
    d_arv, dwell, rs = _arrival(log, geometry)
    if geometry is not None and len(geometry.targets) and d_arv > 0 and len(state):
        visits = m.target_visits(t, state.position, geometry.targets, d_arv, dwell)
        reached = [k for k, v in enumerate(visits) if v.reached]
        result["targets"] = {"total": len(visits), "reached": len(reached), "arrival_distance_m": d_arv,
                             "dwell_s": dwell, "reached_indices": reached,
                             "reached_at_s": [v.time for v in visits]}
        if rs > 0:
            coverage = m.coverage_efficiency(geometry.workspace_lower, geometry.workspace_upper,
                                             geometry.targets[reached], rs, geometry.obstacles)
            result["coverage"] = {"efficiency": coverage.efficiency, "free_volume_m3": coverage.free_volume,
                                  "covered_volume_m3": coverage.covered_volume,
                                  "repeated_volume_m3": coverage.repeated_volume,
                                  "voxel_size_m": coverage.voxel_size, "sensor_radius_m": rs}
    # A vehicle's own log (a ULog) is timed by the clock of its stamps: it has no delivery delay to show.
    vehicle_side = log.mission.get("source") == "PX4 ULog"
    stamped = (np.isfinite(state.vehicle_stamp) if len(state) and not vehicle_side
               else np.zeros(len(state), dtype=bool))
    state_delay = None
    if stamped.sum() >= 10:
        state_delay, drift = m.delivery_delay(state.log_time_ns[stamped] / 1e9, state.vehicle_stamp[stamped])
        result["state_delay"] = {"p50_ms": float(np.percentile(state_delay, 50) * 1e3),
                                 "p99_ms": float(np.percentile(state_delay, 99) * 1e3),
                                 "max_ms": float(state_delay.max() * 1e3), "vehicle_clock_drift_ppm": drift,
                                 "stamped_states": int(stamped.sum())}
        state_delay = (state.t[stamped], state_delay)
    events = log.events
    failsafe = events.kind == "failsafe"
    result["failsafes"] = {"count": m.failsafes_fired(events.kind),
                           "events": [{"t": float(tt), "text": str(x)} for tt, x in zip(events.t[failsafe],
                                                                                         events.text[failsafe])]}
    if "alignment" in log.mission:
        result["aligned_to"] = {"log": log.mission.get("aligned_to", ""), **log.mission["alignment"]}
    return FlightAnalysis(name=name or log.name, log=log, geometry=geometry,
                          plan_hash=str(log.mission.get("plan_hash", "")), error=error, error_norm=error_norm,
                          error_scale=error_scale, roll_pitch=roll_pitch, metrics=result, state_delay=state_delay)
