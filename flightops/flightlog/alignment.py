"""Putting the vehicle's own log of a flight (a PX4 ULog) beside our ground log of the same flight.

The two logs run on different clocks (PX4's boot clock, our mission time) and, unless the plan was
anchored at the vehicle's estimator origin, in frames that differ by a translation (``--anchor
start``). Both record the vehicle's velocity, which a translation leaves alone, so the clock
offset is found from the velocities: the shift s that makes v_vehicle(t + s) match v_ground(t) is
first located by cross-correlation on a 50 Hz grid over the whole flight, then refined to well
under one grid step by minimising the mean squared velocity difference (a bounded scalar search).
The translation is then the median of p_ground(t) - p_vehicle(t + s).

When both logs carry the vehicle's own clock (our ground log records PX4's time_boot_ms with
each state, a ULog is on that clock), the shift is read off it instead: the median over the
states of (vehicle stamp - log time) in each log, differenced. That is exact up to how the
ground's receive delay varies; it is used when the velocities agree at it (the same correlation
test), so a log of another boot falls back to the velocity search.

This needs a flight that moves: a hover has no velocity signature to align on, and
:func:`align` refuses (with the correlation it found) rather than guess.

Why not TIMESYNC: a ULog records no TIMESYNC exchange with our host, and the vehicle stamps give
the same clock relation directly. The velocity match needs nothing but the two logs and is exact
to a few ms (the tests recover a known shift to within 5 ms on PX4's default 10 Hz position log).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.signal import correlate, correlation_lags

from flightops.errors import InputError
from flightops.flightlog.reader import FlightLog
from flightops.flightlog.series import interpolate_columns

GRID_S = 0.02
#: The normalised velocity correlation below which two logs are not taken for the same flight.
MIN_CORRELATION = 0.8
MIN_OVERLAP_S = 5.0


@dataclass(frozen=True)
class Alignment:
    """vehicle time = ground time + shift_s; ground position = vehicle position + offset_m.

    correlation: the normalised velocity correlation at the shift (1 = identical);
    velocity_rms: RMS of the velocity difference after alignment (m/s); overlap_s: the time both
    logs cover."""

    shift_s: float
    offset_m: tuple[float, float, float]
    correlation: float
    velocity_rms: float
    overlap_s: float
    method: str = "velocity"  #: "vehicle clock" (the logs' vehicle stamps) or "velocity" (the search)

    def as_dict(self) -> dict:
        return {"shift_s": self.shift_s, "offset_m": list(self.offset_m), "correlation": self.correlation,
                "velocity_rms_m_s": self.velocity_rms, "overlap_s": self.overlap_s, "method": self.method}


def _grid(t: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    grid = np.arange(t[0], t[-1], GRID_S)
    return grid, interpolate_columns(grid, t, values)


def align(vehicle: FlightLog, ground: FlightLog) -> Alignment:
    """The clock shift and frame translation that put ``vehicle`` onto ``ground``.

    Raises
    ------
    InputError
        Either log has too little state, they overlap too little, or their velocities do not match
        (not the same flight, or a flight that never moved).
    """
    # states with a velocity only: one NaN sample would spoil the correlation and the search
    vehicle = replace(vehicle, state=vehicle.state.select(np.isfinite(vehicle.state.velocity).all(axis=1)))
    ground = replace(ground, state=ground.state.select(np.isfinite(ground.state.velocity).all(axis=1)))
    tv, vv = vehicle.state.t, vehicle.state.velocity
    tg, vg = ground.state.t, ground.state.velocity
    for log, t in ((vehicle, tv), (ground, tg)):
        if len(t) < 10 or t[-1] - t[0] < MIN_OVERLAP_S:
            raise InputError(log.path, "state", f"at least {MIN_OVERLAP_S:.0f} s of vehicle state to align on",
                             f"{len(t)} samples")
    by_clock = _shift_by_vehicle_clock(vehicle, ground)
    if by_clock is not None:
        fit = _fit(vehicle, ground, by_clock)
        if fit[0] >= MIN_OVERLAP_S and fit[1] >= MIN_CORRELATION:
            return _result(vehicle, ground, by_clock, fit, "vehicle clock")
    shift = _shift_by_velocity(tv, vv, tg, vg)
    fit = _fit(vehicle, ground, shift)
    overlap, correlation = fit[0], fit[1]
    if overlap < MIN_OVERLAP_S or correlation < MIN_CORRELATION:
        raise InputError(vehicle.path, "state", f"the same flight as {ground.path} (velocities correlated >= "
                         f"{MIN_CORRELATION} over >= {MIN_OVERLAP_S:.0f} s)",
                         f"correlation {correlation:.2f} over {overlap:.1f} s")
    return _result(vehicle, ground, shift, fit, "velocity")


def _shift_by_vehicle_clock(vehicle: FlightLog, ground: FlightLog) -> float | None:
    """vehicle t - ground t from the vehicle stamps both logs carry, None when either lacks them."""
    offsets = []
    for log in (vehicle, ground):
        stamped = np.isfinite(log.state.vehicle_stamp)
        if stamped.sum() < 10:
            return None
        offsets.append(float(np.median(log.state.vehicle_stamp[stamped] - log.state.t[stamped])))
    return offsets[1] - offsets[0]


def _shift_by_velocity(tv, vv, tg, vg) -> float:
    """The shift that matches the velocities: a cross-correlation on the grid, then a bounded
    least-squares search within two grid steps of its peak."""
    grid_v, gv = _grid(tv, vv)
    grid_g, gg = _grid(tg, vg)
    a, b = gv - gv.mean(axis=0), gg - gg.mean(axis=0)
    xcorr = sum(correlate(a[:, k], b[:, k], mode="full", method="fft") for k in range(3))
    lags = correlation_lags(len(a), len(b), mode="full")
    coarse = float(grid_v[0] - grid_g[0] + lags[int(np.argmax(xcorr))] * GRID_S)

    def mismatch(shift: float) -> float:
        inside = (tg + shift >= tv[0]) & (tg + shift <= tv[-1])
        if inside.sum() < 10:
            return np.inf
        return float(np.mean(np.sum((interpolate_columns(tg[inside] + shift, tv, vv) - vg[inside]) ** 2, axis=1)))

    return float(minimize_scalar(mismatch, bounds=(coarse - 2 * GRID_S, coarse + 2 * GRID_S), method="bounded",
                                 options={"xatol": 1e-4}).x)


def _fit(vehicle: FlightLog, ground: FlightLog, shift: float) -> tuple[float, float, float, np.ndarray]:
    """(overlap s, velocity correlation, velocity RMS m/s, the ground samples inside) at ``shift``."""
    tv, vv, tg, vg = vehicle.state.t, vehicle.state.velocity, ground.state.t, ground.state.velocity
    inside = (tg + shift >= tv[0]) & (tg + shift <= tv[-1])
    if inside.sum() < 2:
        return 0.0, 0.0, float("inf"), inside
    v_at, g_at = interpolate_columns(tg[inside] + shift, tv, vv), vg[inside]
    da, db = v_at - v_at.mean(axis=0), g_at - g_at.mean(axis=0)
    denominator = float(np.sqrt(np.sum(da ** 2) * np.sum(db ** 2)))
    correlation = float(np.sum(da * db) / denominator) if denominator > 0 else 0.0
    rms = float(np.sqrt(np.mean(np.sum((v_at - g_at) ** 2, axis=1))))
    return float(tg[inside][-1] - tg[inside][0]), correlation, rms, inside


def _result(vehicle: FlightLog, ground: FlightLog, shift: float, fit, method: str) -> Alignment:
    overlap, correlation, rms, inside = fit
    at = ground.state.t[inside] + shift
    offset = np.median(ground.state.position[inside] - interpolate_columns(at, vehicle.state.t, vehicle.state.position), axis=0)
    return Alignment(shift_s=shift, offset_m=tuple(float(x) for x in offset), correlation=correlation,
                     velocity_rms=rms, overlap_s=overlap, method=method)


def _moved(series, shift: float, offset: np.ndarray | None = None):
    if not len(series):
        return series
    changes = {"t": series.t - shift}
    if offset is not None and hasattr(series, "position"):
        changes["position"] = series.position + offset
    return replace(series, **changes)


def aligned(vehicle: FlightLog, ground: FlightLog, alignment: Alignment | None = None) -> FlightLog:
    """``vehicle`` on ``ground``'s mission time and in its plan frame, carrying ``ground``'s plan and
    setpoints: its tracking error is then what the vehicle saw against what the ground sent. (PX4
    logs position setpoints only where its own position controller flew, e.g. take-off and landing
    around a mission our loop flew in attitude offboard, so its own would judge part of the flight.)
    """
    alignment = alignment or align(vehicle, ground)
    shift, offset = alignment.shift_s, np.array(alignment.offset_m)
    return replace(vehicle, state=_moved(vehicle.state, shift, offset), setpoint=ground.setpoint,
                   command=_moved(vehicle.command, shift), mode=_moved(vehicle.mode, shift),
                   events=_moved(vehicle.events, shift), plan=ground.plan, setpoints_csv=ground.setpoints_csv,
                   mission={**vehicle.mission, "aligned_to": ground.path, "alignment": alignment.as_dict(),
                            "name": ground.mission.get("name", vehicle.mission.get("name", "")),
                            "spec": ground.mission.get("spec", {})})
