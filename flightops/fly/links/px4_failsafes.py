"""PX4's own failsafes, read before a flight: a lost ground station must end in a landing.

When our setpoint stream stops (the ground station crashed, the link died, the laptop slept), PX4's
offboard-loss failsafe takes over after ``COM_OF_LOSS_T`` seconds and does ``COM_OBL_RC_ACT``. PX4's
default there is 0, Position: the vehicle hovers where it is until its battery failsafe, with nobody
commanding it. Return (3) climbs to ``RTL_RETURN_ALT`` (60 m by default) through the workspace's
ceiling and flies straight home over whatever the roadmap went round. So a flight is refused unless
the action is Land (4), and the timeout at most :data:`MAX_OFFBOARD_LOSS_S`; the user sets them with
``--px4-param NAME=VALUE`` (written and read back before the checks), or on the vehicle.

The other failsafe parameters are read and reported (the flight log's events), not judged: the data
link loss action (``NAV_DLL_ACT``) only matters once the offboard loss has acted, RC (``COM_RC_IN_MODE``)
is the pilot's business, and the geofence action (``GF_ACTION``) guards PX4's own fence, not ours.
"""

from __future__ import annotations

from flightops.errors import InputError
from flightops.fly.preflight import PreflightRefused

#: name -> (integer?, what it is)
FAILSAFE_PARAMS = {
    "COM_OF_LOSS_T": (False, "offboard loss timeout, s"),
    "COM_OBL_RC_ACT": (True, "offboard loss action"),
    "NAV_DLL_ACT": (True, "data link loss action"),
    "COM_RC_IN_MODE": (True, "RC input mode"),
    "GF_ACTION": (True, "geofence action"),
}
OFFBOARD_LOSS_ACTIONS = {0: "Position", 1: "Altitude", 2: "Stabilized", 3: "Return", 4: "Land", 5: "Hold",
                         6: "Terminate", 7: "Disarm"}
LAND = 4
MAX_OFFBOARD_LOSS_S = 2.0


def parse_overrides(items) -> dict[str, float]:
    """``--px4-param NAME=VALUE`` options as {NAME: value}; InputError naming the bad one."""
    out: dict[str, float] = {}
    for item in items or ():
        name, sep, value = str(item).partition("=")
        name = name.strip().upper()
        try:
            number = float(value)
        except ValueError:
            number = None
        if not sep or not name or len(name) > 16 or number is None:
            raise InputError("--px4-param", "", "NAME=VALUE, a PX4 parameter name (up to 16 characters) and a "
                             "number, e.g. COM_OBL_RC_ACT=4", item)
        out[name] = number
    return out


def known_integer(name: str) -> bool | None:
    """Whether ``name`` is one of the failsafe integers (True), floats (False), or not known here (None: ask
    the vehicle its type; PX4 refuses a PARAM_SET of the wrong type, "param types mismatch", so a whole
    number such as MPC_XY_VEL_P_ACC=3 must still go as a float)."""
    known = FAILSAFE_PARAMS.get(name)
    return None if known is None else known[0]


def describe(values: dict[str, float | None]) -> str:
    """One line of the failsafe parameters as read (``?`` for one the vehicle did not answer)."""
    parts = []
    for name in FAILSAFE_PARAMS:
        value = values.get(name)
        if value is None:
            parts.append(f"{name} ?")
        elif name == "COM_OBL_RC_ACT":
            parts.append(f"{name} {int(value)} ({OFFBOARD_LOSS_ACTIONS.get(int(value), 'unknown')})")
        else:
            parts.append(f"{name} {value:g}")
    return "PX4 failsafes: " + ", ".join(parts)


def refusal(values: dict[str, float | None]) -> str | None:
    """Why these parameters would not end a lost ground station in a landing (None: they would)."""
    action, timeout = values.get("COM_OBL_RC_ACT"), values.get("COM_OF_LOSS_T")
    problems = []
    if action is None:
        problems.append("COM_OBL_RC_ACT could not be read")
    elif int(action) != LAND:
        problems.append(f"COM_OBL_RC_ACT is {int(action)} ({OFFBOARD_LOSS_ACTIONS.get(int(action), 'unknown')}): "
                        "a lost ground station would leave the vehicle "
                        + ("climbing to its return altitude" if int(action) == 3 else "without a landing"))
    if timeout is not None and timeout > MAX_OFFBOARD_LOSS_S:
        problems.append(f"COM_OF_LOSS_T is {timeout:g} s (at most {MAX_OFFBOARD_LOSS_S:g} s)")
    if not problems:
        return None
    return ("preflight: " + "; ".join(problems) + ". Set them on the vehicle, or pass --px4-param COM_OBL_RC_ACT=4"
            + (f" --px4-param COM_OF_LOSS_T={MAX_OFFBOARD_LOSS_S / 2:g}" if timeout is not None
               and timeout > MAX_OFFBOARD_LOSS_S else ""))


def judge(values: dict[str, float | None], accept: bool) -> str:
    """The failsafe report line of ``values``; PreflightRefused where they would not end a lost ground
    station in a landing, unless ``accept`` (``--accept-px4-failsafes``: the report then says so)."""
    report = describe(values)
    why = refusal(values)
    if why and not accept:
        raise PreflightRefused(why)
    if why:
        report += f" (accepted with --accept-px4-failsafes: {why.removeprefix('preflight: ')})"
    return report
