"""Vehicle profiles as YAML files: describe your own quadrotor, validated field by field.

A profile file holds every field of :class:`~flightops.vehicle.profiles.VehicleProfile` in SI
units, but angles, which are in degrees (``*_deg``) as in the mission spec. The three shipped
profiles are files too (``flightops/data/vehicles/NAME.yaml``, written from the derivations in
:mod:`flightops.vehicle.profiles` by ``tools/write_vehicle_profiles.py``; a test pins the two
equal), so a user starts from the closest one::

    flightops vehicle show crazyflie21 > my_cf.yaml      # edit, then
    flightops control my_cf.yaml
    # mission spec:  vehicle: {profile: my_cf.yaml, ...}   or   flightops fly ... --vehicle my_cf.yaml

Validation: each number's type and range, each vector's length, the inertia symmetric and
positive definite, the rotors able to lift the vehicle, the thrust map consistent with its kind;
an unknown field is refused. Every error is one :class:`~flightops.errors.InputError` that names
the file and the field (``rotors.arm_length``) and says what was expected.
"""

from __future__ import annotations

import math
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from flightops.errors import InputError
from flightops.spec_reader import REQUIRED, SpecReader
from flightops.vehicle.profiles import (
    GRAVITY,
    BatteryModel,
    InnerLoopGains,
    RotorSet,
    SensorNoise,
    ThrustMap,
    VehicleProfile,
)

#: The format tag of a profile file (the first line a reader checks).
FORMAT = "flightops-vehicle/1"
INNER_KINDS = ("crazyflie", "px4")
THRUST_MAP_KINDS = ("crazyflie_pwm", "px4_normalised", "newton")
_ANGLES = ("tip_angle", "tumble_angle")  # stored in radians, written in degrees
_TOP = ("format", "name", "description", "mass", "inertia", "drag_translational", "drag_rotational", "rotors",
        "inner", "thrust_map", "battery", "sensor", "crash_speed", "tip_angle_deg", "tumble_angle_deg", "tumble_time",
        "body_radius", "sources")


def _plain(value: Any) -> Any:
    """numpy values as the plain lists and floats YAML writes (floats exactly: repr round-trips)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, tuple):
        return list(value)
    return value


def profile_to_dict(profile: VehicleProfile) -> dict:
    """The profile as the mapping its file holds."""
    out: dict[str, Any] = {"format": FORMAT}
    for f in fields(VehicleProfile):
        value = getattr(profile, f.name)
        if f.name in _ANGLES:
            out[f.name + "_deg"] = round(math.degrees(value), 9)
        elif f.name == "sources":
            out[f.name] = dict(value)
        elif hasattr(value, "__dataclass_fields__"):
            out[f.name] = {g.name: _plain(getattr(value, g.name)) for g in fields(value)}
        else:
            out[f.name] = _plain(value)
    return out


class _Dumper(yaml.SafeDumper):
    """Writes a list of numbers on one line (``[1.0, 2.0, 3.0]``): a vector reads as one."""


def _represent_list(dumper: yaml.SafeDumper, data: list):
    flow = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


_Dumper.add_representer(list, _represent_list)


def profile_text(profile: VehicleProfile, header: str = "") -> str:
    """The YAML text of ``profile``, with ``header`` as comment lines on top."""
    comment = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    return comment + yaml.dump(profile_to_dict(profile), Dumper=_Dumper, sort_keys=False, width=110,
                               allow_unicode=True)


def write_profile(profile: VehicleProfile, path: str | Path, header: str = "") -> Path:
    """Write ``profile`` to ``path`` atomically (a reader never sees half a file); the path."""
    from flightops.atomic import write_atomic

    return write_atomic(path, profile_text(profile, header))


def _vector(reader: SpecReader, key: str, low: float = 0.0, length: int = 3, default: Any = REQUIRED,
            low_open: bool = False) -> np.ndarray:
    values = reader.vector(key, length, default)
    if np.any(values < low) or (low_open and np.any(values <= low)):
        raise InputError(reader.source, reader._name(key), f"a list of {length} numbers "
                         f"{'>' if low_open else '>='} {low:g}", reader.mapping.get(key))
    return values


def _inertia(reader: SpecReader) -> np.ndarray:
    value = reader._get("inertia", REQUIRED)
    expectation = "a symmetric positive-definite 3x3 matrix in kg·m^2 (three rows of three numbers)"
    try:
        matrix = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(reader.source, "inertia", expectation, value) from None
    if matrix.shape != (3, 3) or not np.all(np.isfinite(matrix)) or not np.allclose(matrix, matrix.T, rtol=1e-9,
                                                                                       atol=0.0):
        raise InputError(reader.source, "inertia", expectation, value)
    if np.linalg.eigvalsh(matrix).min() <= 0:
        raise InputError(reader.source, "inertia", expectation, value)
    reader.document["inertia"] = matrix.tolist()
    matrix.flags.writeable = False
    return matrix


def _rotors(top: SpecReader) -> RotorSet:
    r = top.child("rotors", tuple(f.name for f in fields(RotorSet)))
    speed_min = r.number("speed_min", REQUIRED, low=0.0, what="a rotor speed >= 0 in rad/s")
    return RotorSet(
        arm_length=r.number("arm_length", REQUIRED, low=0.0, low_open=True, what="a length > 0 in m"),
        thrust_coefficient=r.number("thrust_coefficient", REQUIRED, low=0.0, low_open=True,
                                    what="a coefficient > 0 in N/(rad/s)^2"),
        torque_ratio=r.number("torque_ratio", REQUIRED, low=0.0, low_open=True, what="a ratio > 0 in m (k_m / k_f)"),
        speed_min=speed_min,
        speed_max=r.number("speed_max", REQUIRED, low=speed_min, low_open=True,
                           what=f"a rotor speed in rad/s above speed_min ({speed_min:g})"),
        time_constant_up=r.number("time_constant_up", REQUIRED, low=0.0, high=1.0, low_open=True,
                                  what="a time constant > 0 and <= 1 s"),
        time_constant_down=r.number("time_constant_down", REQUIRED, low=0.0, high=1.0, low_open=True,
                                    what="a time constant > 0 and <= 1 s"),
        rotor_inertia=r.number("rotor_inertia", 0.0, low=0.0, what="an inertia >= 0 in kg·m^2"))


def _inner(top: SpecReader) -> InnerLoopGains:
    r = top.child("inner", tuple(f.name for f in fields(InnerLoopGains)))
    kind = r.text("kind", REQUIRED, choices=INNER_KINDS)
    vectors = {name: _vector(r, name) for name in ("attitude_p", "attitude_i", "attitude_i_limit", "rate_p",
                                                   "rate_i", "rate_d", "rate_i_limit")}
    return InnerLoopGains(kind=kind, rate_max=_vector(r, "rate_max", low_open=True), **vectors)


def _thrust_map(top: SpecReader) -> ThrustMap:
    r = top.child("thrust_map", tuple(f.name for f in fields(ThrustMap)))
    kind = r.text("kind", REQUIRED, choices=THRUST_MAP_KINDS)
    need = {"crazyflie_pwm": ("pwm_a", "pwm_b"), "px4_normalised": ("hover_command", "hover_newtons")}.get(kind, ())
    values = {}
    for name in ("pwm_a", "pwm_b", "hover_newtons"):
        values[name] = r.number(name, REQUIRED if name in need else 0.0, low=0.0, low_open=name in need,
                                what=f"a number > 0 (a {kind} thrust map needs it)" if name in need else None)
    values["hover_command"] = r.number("hover_command", REQUIRED if kind == "px4_normalised" else 0.0, low=0.0,
                                       high=1.0, low_open=kind == "px4_normalised",
                                       what="the normalised hover thrust, > 0 and <= 1" if kind == "px4_normalised"
                                       else None)
    values["motor_factor"] = r.number("motor_factor", 0.0, low=0.0, high=1.0,
                                      what="PX4's THR_MDL_FAC, between 0 and 1")
    values["command_max"] = r.number("command_max", 1.0, low=0.0, low_open=True)
    return ThrustMap(kind=kind, **values)


def _battery(top: SpecReader) -> BatteryModel:
    r = top.child("battery", tuple(f.name for f in fields(BatteryModel)))
    ocv = r.mapping.get("cell_ocv", list(BatteryModel.__dataclass_fields__["cell_ocv"].default))
    expectation = "11 cell voltages (V) at charge 0, 0.1, ..., 1, increasing, between 2.5 and 4.5"
    if (not isinstance(ocv, list) or len(ocv) != 11
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in ocv)
            or any(b <= a for a, b in zip(ocv, ocv[1:])) or min(ocv) < 2.5 or max(ocv) > 4.5):
        raise InputError(top.source, "battery.cell_ocv", expectation, ocv)
    r.document["cell_ocv"] = [float(v) for v in ocv]
    return BatteryModel(cells=r.integer("cells", REQUIRED, low=1, high=14),
                        capacity_ah=r.number("capacity_ah", REQUIRED, low=0.0, low_open=True,
                                             what="a capacity > 0 in Ah"),
                        internal_resistance=r.number("internal_resistance", REQUIRED, low=0.0,
                                                     what="a resistance >= 0 in ohm"),
                        idle_current=r.number("idle_current", REQUIRED, low=0.0, what="a current >= 0 in A"),
                        current_per_newton=r.number("current_per_newton", REQUIRED, low=0.0,
                                                    what="a current per newton of thrust >= 0 in A/N"),
                        cell_ocv=tuple(float(v) for v in ocv))


def _sensor(top: SpecReader) -> SensorNoise:
    r = top.child("sensor", tuple(f.name for f in fields(SensorNoise)))
    latency = r.number("latency", 0.0, low=0.0, high=0.5,
                       what="the delay of the state the ground loop receives (position source, estimator and "
                            "telemetry together), between 0 and 0.5 s")
    return SensorNoise(position_sigma=r.number("position_sigma", REQUIRED, low=0.0, high=1.0,
                                               what="a standard deviation between 0 and 1 m"),
                       velocity_sigma=r.number("velocity_sigma", REQUIRED, low=0.0, high=2.0,
                                               what="a standard deviation between 0 and 2 m/s"),
                       latency=latency,
                       source_latency=r.number("source_latency", 0.0, low=0.0, high=latency,
                                               what=f"the part of the latency ({latency:g} s) before the vehicle's "
                                                    "estimator, between 0 and it"))


def parse_profile(document: Any, source: str) -> VehicleProfile:
    """The profile of a loaded YAML document; an :class:`InputError` naming ``source`` and the field."""
    top = SpecReader(source, document, "", _TOP)
    top.text("format", REQUIRED, choices=(FORMAT,), what=f"{FORMAT!r} (a flightops vehicle profile)")
    name = top.text("name", REQUIRED, pattern=r"[A-Za-z0-9_.-]{1,64}",
                    what="a name of letters, digits, '_', '.' or '-' (at most 64)")
    mass = top.number("mass", REQUIRED, low=0.0, high=100.0, low_open=True, what="a mass > 0 and <= 100 kg")
    rotors = _rotors(top)
    sources = top.mapping.get("sources") or {}
    if not isinstance(sources, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in sources.items()):
        raise InputError(source, "sources", "a mapping of text to text (which figure comes from where)", sources)
    profile = VehicleProfile(
        name=name,
        description=top.text("description", "", what="a line of text"),
        mass=mass,
        inertia=_inertia(top),
        drag_translational=_vector(top, "drag_translational"),
        drag_rotational=_vector(top, "drag_rotational"),
        rotors=rotors,
        inner=_inner(top),
        thrust_map=_thrust_map(top),
        battery=_battery(top),
        sensor=_sensor(top),
        crash_speed=top.number("crash_speed", REQUIRED, low=0.0, low_open=True, what="a speed > 0 in m/s"),
        tip_angle=math.radians(top.number("tip_angle_deg", REQUIRED, low=0.0, high=90.0, low_open=True,
                                          what="an angle > 0 and <= 90 deg")),
        tumble_angle=math.radians(top.number("tumble_angle_deg", REQUIRED, low=0.0, high=180.0, low_open=True,
                                             what="an angle > 0 and <= 180 deg")),
        tumble_time=top.number("tumble_time", REQUIRED, low=0.0, low_open=True, what="a time > 0 in s"),
        body_radius=top.number("body_radius", REQUIRED, low=0.0, low_open=True, what="a radius > 0 in m"),
        sources=dict(sources))
    if profile.thrust_max <= 1.05 * profile.weight:
        raise InputError(source, "rotors.speed_max", f"rotors that lift the vehicle: 4 k_f speed_max^2 = "
                         f"{profile.thrust_max:.3g} N must exceed its weight m g = {mass * GRAVITY:.3g} N by 5 %",
                         rotors.speed_max)
    if 4.0 * rotors.thrust_min >= profile.weight:
        raise InputError(source, "rotors.speed_min", f"an idle speed whose thrust (4 k_f speed_min^2 = "
                         f"{4.0 * rotors.thrust_min:.3g} N) is below the weight ({profile.weight:.3g} N)",
                         rotors.speed_min)
    return profile


def load_profile(path: str | Path) -> VehicleProfile:
    """The vehicle profile in the YAML file ``path``."""
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(source, "", "a vehicle profile file (YAML)", "no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(source, "", "a readable UTF-8 vehicle profile file (YAML)", str(exc)) from None
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else ""
        raise InputError(source, where, "valid YAML", getattr(exc, "problem", None) or str(exc)) from None
    return parse_profile(document, source)


def shipped_profile_path(name: str) -> Path:
    """The file of the shipped profile ``name`` (inside the installed package)."""
    from importlib import resources

    return Path(str(resources.files("flightops.data").joinpath("vehicles", f"{name}.yaml")))
