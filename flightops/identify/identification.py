"""The whole identification: flight logs + a base profile -> fitted figures with intervals -> a new profile.

:func:`identify` reads the airborne stretches of each log (:mod:`.flight_data`), checks that they
can say something (the plan flown must accelerate and move: the fits' information, and the
translational fit's instruments, come from it), fits
the attitude response first (:mod:`.attitude_fit`: the command delay it finds also delays the
thrust) and then the translational model (:mod:`.translation_fit`), with one set of bootstrap
draws for both (:mod:`.bootstrap`, seeded). :func:`identified_profile` writes the figures into a
copy of the base profile:

================================  =====================================================================
profile field                     identified as
================================  =====================================================================
``mass``                          ``m / s``: the mass with the thrust map trusted (:mod:`.translation_fit`)
``drag_translational``            ``K_xi / s`` per world axis, N/(m/s) (negative fits, noise around a
                                  small drag, are written as 0; an axis the plan hardly moves along
                                  keeps the profile's)
``inertia``                       the roll/pitch block (Ixx, Iyy, Ixy) times the fitted scale c
                                  (Izz kept): an effective inertia (:mod:`.attitude_fit`)
``sensor.latency``                the whole pure delay of the loop beyond its sample-and-hold: the
                                  command's delay to the attitude (d) plus the logged velocity's
                                  delay behind the logged attitude (L). The profile has one place
                                  for delay, the position source's latency, and the outer-loop
                                  design (``hold_delay``) and the simulator both take the sum there.
================================  =====================================================================

Everything else (the inner-loop gains, the rotors, the thrust map, the sensor noise) is the base
profile's: a log of a flight cannot tell a gain from the inertia it acts on, or a rotor curve from
the map's scale.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from threadpoolctl import threadpool_limits

from flightops.errors import InputError
from flightops.identify.attitude_fit import AttitudeFit, fit_attitude, scaled_inertia
from flightops.identify.bootstrap import DRAWS, draw_weights, interval, time_blocks
from flightops.identify.flight_data import Segment, flight_segments
from flightops.identify.translation_fit import TranslationFit, fit_translation
from flightops.vehicle.profiles import VehicleProfile

#: m/s^2: the least RMS planned acceleration (all axes) the fits need. The translational fit's
#: instruments are the setpoints (:mod:`.translation_fit`): a flight whose plan does not move carries
#: no information they can use, however much the gusts shake it.
MIN_REFERENCE_ACCELERATION_RMS = 0.3
#: m/s: the least RMS planned speed the drag fit needs
MIN_REFERENCE_SPEED_RMS = 0.3
#: m/s: the least RMS planned speed along one axis for its drag to be fitted (a flight at one height
#: says nothing of the vertical drag: the profile's is kept)
MIN_AXIS_SPEED_RMS = 0.1
#: the largest sensor latency a profile file takes, s (flightops.vehicle.profile_files)
LATENCY_MAX = 0.5


@dataclass(frozen=True)
class Estimate:
    """One identified figure: value, its 95 % interval (low, high), unit, and the base profile's
    value (None where the profile has none)."""

    name: str
    value: float
    low: float
    high: float
    unit: str
    nominal: float | None = None
    note: str = ""

    def as_dict(self) -> dict:
        return {"nominal": self.nominal, "identified": self.value, "ci95": [self.low, self.high], "unit": self.unit,
                **({"note": self.note} if self.note else {})}


@dataclass(frozen=True)
class Identification:
    """What :func:`identify` found. estimates: the figures in table order (:class:`Estimate`);
    force: (logs, 3) N the constant world force fitted per log; the fits and segments for plots."""

    base: VehicleProfile
    logs: tuple[str, ...]
    estimates: tuple[Estimate, ...]
    force: np.ndarray
    attitude: AttitudeFit
    translation: TranslationFit
    segments: tuple[Segment, ...] = field(repr=False)
    flight_s: float = 0.0
    seed: int = 0

    def __getitem__(self, name: str) -> Estimate:
        for estimate in self.estimates:
            if estimate.name == name:
                return estimate
        raise KeyError(name)

    def as_dict(self) -> dict:
        return {"logs": list(self.logs), "base_profile": self.base.name, "flight_s": self.flight_s, "seed": self.seed,
                "parameters": {e.name: e.as_dict() for e in self.estimates},
                "constant_force_N": self.force.tolist(),
                "fit": {"acceleration_rms_m_s2": self.translation.rms,
                        "attitude_rms_deg": float(np.degrees(self.attitude.rms)),
                        "segments": len(self.segments)}}


def _excitation(segments: list[Segment]) -> tuple[float, float]:
    """(RMS planned acceleration m/s^2, RMS planned speed m/s) over the segments."""
    n = sum(len(s) for s in segments)
    acceleration = sum(float(np.sum(s.reference_acceleration ** 2)) for s in segments)
    speed = sum(float(np.sum(s.reference_velocity ** 2)) for s in segments)
    return float(np.sqrt(acceleration / n)), float(np.sqrt(speed / n))


def identify(logs, profile: VehicleProfile, seed: int = 0, draws: int = DRAWS) -> Identification:
    """Fit ``profile``'s mass, drag, effective inertia and latency to flight logs.

    Parameters
    ----------
    logs : :class:`~flightops.flightlog.reader.FlightLog` list, flights of one vehicle (fitted
        together; each gets its own constant force and attitude offset).
    profile : the base profile, whose gains, rotors and thrust map the logs were flown with.
    seed : seeds the bootstrap.
    draws : bootstrap draws.

    Raises
    ------
    InputError
        A log without state or outer-loop commands or with too little flight
        (:func:`~flightops.identify.flight_data.flight_segments`), or flights that do not move
        enough to tell the figures apart (naming the logs and what is missing).
    """
    # Every matrix here is small (at most 21 x 21): a multi-threaded BLAS only adds contention (3x slower on
    # two busy cores) and may round differently with another thread count, so one thread, as the
    # Monte Carlo runner does.
    with threadpool_limits(limits=1):
        return _identify(list(logs), profile, seed, draws)


def _identify(logs: list, profile: VehicleProfile, seed: int, draws: int) -> Identification:
    segments: list[Segment] = []
    for index, log in enumerate(logs):
        segments += flight_segments(log, index)
    names = ", ".join(log.path for log in logs)
    acceleration, speed = _excitation(segments)
    if acceleration < MIN_REFERENCE_ACCELERATION_RMS:
        raise InputError(names, "setpoint", "flights that manoeuvre: planned accelerations of at least "
                         f"{MIN_REFERENCE_ACCELERATION_RMS} m/s^2 RMS while airborne (moves, not a hover: the mass, "
                         "drag and attitude fits need them)", f"{acceleration:.2f} m/s^2")
    if speed < MIN_REFERENCE_SPEED_RMS:
        raise InputError(names, "setpoint", f"flights that move: planned speeds of at least {MIN_REFERENCE_SPEED_RMS} "
                         "m/s RMS while airborne (the drag fit needs them)", f"{speed:.2f} m/s")
    n = sum(len(s) for s in segments)
    axis_speed = np.sqrt(sum(np.sum(s.reference_velocity ** 2, axis=0) for s in segments) / n)
    free_drag = tuple(bool(v >= MIN_AXIS_SPEED_RMS) for v in axis_speed)
    blocks = time_blocks(segments)
    weights = draw_weights(blocks.count, draws, np.random.default_rng(seed))
    try:
        attitude = fit_attitude(segments, profile, len(logs), blocks.ids, weights)
        translation = fit_translation(segments, profile, len(logs), attitude.delay, blocks.ids, weights, free_drag)
    except np.linalg.LinAlgError:
        raise InputError(names, "setpoint", "flights whose plan excites every figure fitted (moves and turns on "
                         "each axis)", "a singular fit") from None
    if not (np.isfinite(translation.mass) and translation.mass > 0):
        raise InputError(names, "state", "flights whose thrust explains their acceleration (a positive fitted mass)",
                         f"{translation.mass:.3g} kg")
    total = attitude.delay + translation.latency
    total_draws = attitude.delay_draws + translation.latency_draws
    j = np.asarray(profile.inertia, dtype=float)
    estimates = [
        Estimate("mass", translation.mass, *interval(translation.mass_draws), "kg", profile.mass,
                 "thrust map trusted: m / s"),
        *(Estimate(f"drag_{axis}", float(translation.drag[i]), *interval(translation.drag_draws[:, i]), "N/(m/s)",
                   float(profile.drag_translational[i])) if free_drag[i] else
          Estimate(f"drag_{axis}", float("nan"), float("nan"), float("nan"), "N/(m/s)",
                   float(profile.drag_translational[i]), f"not fitted: the plan hardly moves along {axis} "
                   f"({axis_speed[i]:.2f} m/s RMS); the profile's is kept") for i, axis in enumerate("xyz")),
        Estimate("inertia_xx", float(j[0, 0] * attitude.inertia_scale),
                 *(j[0, 0] * np.array(interval(attitude.inertia_scale_draws))), "kg m^2", float(j[0, 0]),
                 f"effective: the roll/pitch block x {attitude.inertia_scale:.3f}"),
        Estimate("command_delay", attitude.delay, *interval(attitude.delay_draws), "s", None,
                 "command log time -> attitude response"),
        Estimate("position_latency", translation.latency, *interval(translation.latency_draws), "s", None,
                 "logged velocity behind logged attitude"),
        Estimate("latency", total, *interval(total_draws), "s", float(profile.sensor.latency),
                 "sensor.latency = command_delay + position_latency"),
    ]
    return Identification(base=profile, logs=tuple(log.path for log in logs), estimates=tuple(estimates),
                          force=translation.force, attitude=attitude, translation=translation,
                          segments=tuple(segments), flight_s=float(sum(s.duration for s in segments)), seed=seed)


def _frozen(values) -> np.ndarray:
    array = np.array(values, dtype=float)
    array.flags.writeable = False
    return array


def identified_profile(identification: Identification, name: str | None = None,
                       description: str | None = None, source: str = "") -> VehicleProfile:
    """The base profile with the identified fields replaced (the module docstring's table).

    name, description : the new profile's (default: the base's name + ``_identified``);
    source : where the figures come from, kept in the profile's ``sources``.
    """
    base = identification.base
    latency = float(np.clip(identification["latency"].value, 0.0, LATENCY_MAX))
    fitted = identification.translation.drag
    drag = np.where(np.isfinite(fitted), np.maximum(np.nan_to_num(fitted), 0.0), base.drag_translational)
    logs = ", ".join(identification.logs)
    return replace(
        base,
        name=name or f"{base.name}_identified",
        description=description or f"{base.description}; identified from {len(identification.logs)} flight(s)",
        mass=float(identification.translation.mass),
        drag_translational=_frozen(drag),
        inertia=_frozen(scaled_inertia(base, identification.attitude.inertia_scale)),
        sensor=replace(base.sensor, latency=latency, source_latency=min(base.sensor.source_latency, latency)),
        sources={**base.sources, "mass, drag_translational, inertia (roll/pitch), sensor.latency":
                 source or f"flightops identify from {logs} (base profile {base.name})"},
    )
