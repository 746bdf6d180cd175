"""The parameter table and the MAVLink parameter protocol (PARAM_REQUEST_LIST/READ, PARAM_SET).

Names, types and defaults are PX4's (commander, navigator, multicopter position control, land
detector, battery). PX4 sends INT32 parameters bytewise: the four bytes of the integer travel
in the float field of PARAM_VALUE/PARAM_SET unchanged (it announces
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), and so does this table.
"""

from __future__ import annotations

import math
import struct
import threading
from dataclasses import dataclass

from flightops.errors import InputError

PARAM_INT32 = 6  # MAV_PARAM_TYPE_INT32
PARAM_REAL32 = 9  # MAV_PARAM_TYPE_REAL32


@dataclass(frozen=True)
class ParamSpec:
    name: str
    kind: int  # PARAM_INT32 or PARAM_REAL32
    default: float
    meaning: str


#: PX4's parameters the simulated vehicle honours (value is the PX4 default unless noted).
PX4_PARAMETERS = (
    ParamSpec("MPC_THR_HOVER", PARAM_REAL32, 0.5, "hover thrust, normalised (set from the profile)"),
    ParamSpec("THR_MDL_FAC", PARAM_REAL32, 0.0, "thrust model factor: PX4 takes a motor's relative thrust as "
                                                "f x^2 + (1 - f) x of its signal x"),
    ParamSpec("MC_REF_W_N", PARAM_REAL32, 50.0, "attitude reference-model bandwidth, rad/s (the attitude setpoint "
                                                "is tracked through it)"),
    ParamSpec("MPC_LAND_SPEED", PARAM_REAL32, 0.7, "descent speed in Land mode, m/s"),
    ParamSpec("MPC_TKO_SPEED", PARAM_REAL32, 1.5, "climb speed in Takeoff, m/s"),
    ParamSpec("MPC_XY_CRUISE", PARAM_REAL32, 5.0, "horizontal speed in missions, m/s"),
    ParamSpec("MPC_Z_V_AUTO_UP", PARAM_REAL32, 3.0, "climb speed in missions, m/s"),
    ParamSpec("MPC_Z_V_AUTO_DN", PARAM_REAL32, 1.5, "descent speed in missions, m/s"),
    ParamSpec("MPC_ACC_HOR", PARAM_REAL32, 3.0, "horizontal acceleration in missions, m/s^2"),
    ParamSpec("MIS_TAKEOFF_ALT", PARAM_REAL32, 2.5, "take-off altitude above home, m"),
    ParamSpec("NAV_ACC_RAD", PARAM_REAL32, 2.0, "default waypoint acceptance radius, m"),
    ParamSpec("NAV_MC_ALT_RAD", PARAM_REAL32, 0.8, "waypoint altitude acceptance, m"),
    ParamSpec("RTL_RETURN_ALT", PARAM_REAL32, 60.0, "return altitude above home, m"),
    ParamSpec("COM_OF_LOSS_T", PARAM_REAL32, 1.0, "offboard loss timeout, s"),
    ParamSpec("COM_OBL_RC_ACT", PARAM_INT32, 0, "offboard loss action: 0 Position, 1 Altitude, 2 Stabilized, "
                                                 "3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm"),
    ParamSpec("COM_FAIL_ACT_T", PARAM_REAL32, 5.0, "hold this long (s) before a failsafe action"),
    ParamSpec("COM_DISARM_PRFLT", PARAM_REAL32, 10.0, "disarm after this long (s) armed without taking off"),
    ParamSpec("COM_DISARM_LAND", PARAM_REAL32, 2.0, "disarm this long (s) after landing; -1 never"),
    ParamSpec("COM_RCL_EXCEPT", PARAM_INT32, 0, "RC loss exceptions bitmask (stored; the simulated PX4 has no RC)"),
    ParamSpec("COM_RC_IN_MODE", PARAM_INT32, 4, "RC input mode (4: RC not required; the simulated PX4 has no RC)"),
    ParamSpec("COM_DL_LOSS_T", PARAM_INT32, 10, "data link loss timeout, s"),
    ParamSpec("NAV_DLL_ACT", PARAM_INT32, 0, "data link loss action: 0 off, 1 Hold, 2 Return, 3 Land, "
                                              "5 Terminate, 6 Disarm"),
    ParamSpec("NAV_RCL_ACT", PARAM_INT32, 2, "RC loss action (stored; no RC)"),
    ParamSpec("COM_LOW_BAT_ACT", PARAM_INT32, 0, "battery action: 0 warn, 2 Land at critical, "
                                                  "3 Return at critical and Land at emergency"),
    ParamSpec("BAT_LOW_THR", PARAM_REAL32, 0.15, "low battery, fraction remaining"),
    ParamSpec("BAT_CRIT_THR", PARAM_REAL32, 0.07, "critical battery, fraction remaining"),
    ParamSpec("BAT_EMERGEN_THR", PARAM_REAL32, 0.05, "emergency battery, fraction remaining"),
    ParamSpec("BAT1_N_CELLS", PARAM_INT32, 4, "cells in series"),
    ParamSpec("BAT1_V_CHARGED", PARAM_REAL32, 4.05, "cell voltage when full, V"),
    ParamSpec("BAT1_V_EMPTY", PARAM_REAL32, 3.6, "cell voltage when empty, V"),
    ParamSpec("LNDMC_TRIG_TIME", PARAM_REAL32, 1.0, "land detector trigger time, s"),
    ParamSpec("MAV_SYS_ID", PARAM_INT32, 1, "MAVLink system id"),
    ParamSpec("SYS_AUTOSTART", PARAM_INT32, 4001, "airframe (4001: x500 quadrotor)"),
)


def encode_value(value: float, kind: int) -> float:
    """A parameter value as it travels in PARAM_VALUE.param_value (INT32 bytewise)."""
    if kind == PARAM_INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_value(wire: float, kind: int) -> float:
    """The value carried in a PARAM_SET/PARAM_VALUE float field (INT32 bytewise)."""
    if kind == PARAM_INT32:
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return float(wire)


class ParameterTable:
    """The vehicle's parameters, by name, with PX4's types. Thread-safe."""

    def __init__(self, overrides: dict[str, float] | None = None):
        self._specs = {spec.name: spec for spec in PX4_PARAMETERS}
        self._order = [spec.name for spec in PX4_PARAMETERS]
        self._values = {spec.name: float(spec.default) for spec in PX4_PARAMETERS}
        self._lock = threading.Lock()
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def __contains__(self, name: str) -> bool:
        return name in self._specs

    def __getitem__(self, name: str) -> float:
        with self._lock:
            return self._values[name]

    def names(self) -> list[str]:
        return list(self._order)

    def kind(self, name: str) -> int:
        return self._specs[name].kind

    def index(self, name: str) -> int:
        return self._order.index(name)

    def set(self, name: str, value: float) -> float:
        """Set ``name`` (an int for INT32); return the value stored."""
        if name not in self._specs:
            raise InputError("--param", name, f"one of the simulated PX4's parameters ({', '.join(self._order)})")
        if not math.isfinite(float(value)):
            raise InputError("--param", name, "a finite number", value)
        stored = float(int(round(value))) if self._specs[name].kind == PARAM_INT32 else float(value)
        with self._lock:
            self._values[name] = stored
        return stored


class ParameterProtocol:
    """PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET, answered with PARAM_VALUE."""

    handles = ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET")

    def __init__(self, table: ParameterTable):
        self.table = table

    def value_message(self, peer, name: str):
        kind = self.table.kind(name)
        return peer.mav.param_value_encode(name.encode("ascii"), encode_value(self.table[name], kind), kind,
                                           len(self.table.names()), self.table.index(name))

    def on_message(self, msg, peer) -> None:
        kind = msg.get_type()
        if not peer.addressed_to_me(msg):
            return
        if kind == "PARAM_REQUEST_LIST":
            for name in self.table.names():
                peer.send(self.value_message(peer, name))
            return
        if kind == "PARAM_REQUEST_READ":
            name = _param_name(msg.param_id)
            if msg.param_index >= 0:
                names = self.table.names()
                name = names[msg.param_index] if msg.param_index < len(names) else ""
            if name in self.table:
                peer.send(self.value_message(peer, name))
            else:
                peer.statustext(f"unknown parameter {name!r}", severity=4)
            return
        if kind == "PARAM_SET":
            name = _param_name(msg.param_id)
            if name not in self.table:
                peer.statustext(f"unknown parameter {name!r}", severity=4)
                return
            if msg.param_type != self.table.kind(name):  # PX4 answers PARAM_ERROR and keeps its value
                peer.statustext(f"param types mismatch param: {name}", severity=3)
                return
            value = decode_value(msg.param_value, self.table.kind(name))
            try:
                self.table.set(name, value)
            except InputError:
                pass  # PX4 keeps the old value and answers with it
            peer.send(self.value_message(peer, name))
            peer.on_param_changed(name)


def _param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return raw.split("\x00", 1)[0]
