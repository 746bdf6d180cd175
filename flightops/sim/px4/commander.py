"""The simulated PX4's commander: arming, modes, the land detector and the failsafes.

It follows PX4's commander and navigator where the ground station can tell the difference:

- Arming: refused (TEMPORARILY_REJECTED) when the pre-arm checks fail, in Land/Return, or in
  OFFBOARD without a setpoint stream; the home position is set on arming. A vehicle armed on
  the ground that does not take off disarms after COM_DISARM_PRFLT s; after a landing it
  disarms after COM_DISARM_LAND s. Disarming is refused while not landed unless forced
  (param2 = 21196).
- Modes: OFFBOARD needs the setpoint stream (see :mod:`flightops.sim.px4.offboard`);
  AUTO.MISSION needs an uploaded mission; the manual modes need RC, which this vehicle does
  not have (it behaves as PX4 with COM_RC_IN_MODE = 4, so there is no RC-loss failsafe either).
- Land detector: landed after LNDMC_TRIG_TIME s on the ground with low thrust and no motion,
  as PX4's multicopter land detector (ground contact, thrust below 30 % of hover, speeds small).
- Failsafes: offboard loss (COM_OF_LOSS_T, then COM_OBL_RC_ACT), data link loss (COM_DL_LOSS_T,
  then NAV_DLL_ACT) and battery (COM_LOW_BAT_ACT). As in PX4, the vehicle first holds for
  COM_FAIL_ACT_T s before a Return or Land, the most severe of several actions wins, and a
  failsafe stays latched until the ground station picks a mode. Without RC the "Position", "Altitude" and
  "Stabilized" offboard-loss actions cannot hand control to a pilot; PX4 then falls back to a
  descent, which is what a real PX4 SIH did with COM_OBL_RC_ACT = 0 and no sticks, and what
  this vehicle does (reported as AUTO.LAND).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from flightops.sim.px4.frames import euler_zyx
from flightops.sim.px4 import modes
from flightops.sim.px4.flight_tasks import (
    MOTORS_OFF,
    AttitudeCommand,
    HoldTask,
    IdleTask,
    LandTask,
    LineMove,
    LineTask,
    PositionCommand,
    SequenceTask,
)

log = logging.getLogger(__name__)

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
# MAV_LANDED_STATE
LANDED_UNDEFINED, ON_GROUND, IN_AIR, TAKEOFF, LANDING = 0, 1, 2, 3, 4
FORCE_DISARM_MAGIC = 21196
GROUND_CONTACT_HEIGHT = 0.05  # m above the floor (z = 0)


@dataclass
class Failsafe:
    """A failsafe that has fired: holding until ``act_at``, then ``action``."""

    reason: str
    action: str  # "hold", "land", "rtl", "terminate", "disarm"
    act_at: float
    acted: bool = False


#: PX4's failsafe actions from mild to severe (the strongest of several wins)
SEVERITY = {"hold": 1, "rtl": 2, "land": 3, "disarm": 4, "terminate": 5}


def _offboard_loss_action(value: int) -> str:
    return {0: "land", 1: "land", 2: "land", 3: "rtl", 4: "land", 5: "hold", 6: "terminate", 7: "disarm"}.get(
        int(value), "land")


def _datalink_loss_action(value: int) -> str | None:
    return {0: None, 1: "hold", 2: "rtl", 3: "land", 5: "terminate", 6: "disarm"}.get(int(value), "land")


class Commander:
    """The vehicle's state machine. The peer calls it under its lock, from both of its threads."""

    def __init__(self, peer, preflight_ok: bool = True):
        self.peer = peer
        self.params = peer.params
        self.preflight_ok = preflight_ok
        self.armed = False
        self.armed_at: float | None = None
        self.took_off = False
        self.mode = modes.AUTO_LOITER
        self.landed = True
        self.landed_state = ON_GROUND
        self._landed_candidate_since: float | None = None
        self._landed_at: float | None = None
        self.home: np.ndarray | None = None
        self.home_yaw = 0.0
        self.task = None
        self.failsafe: Failsafe | None = None
        self.terminated = False
        self.last_thrust = 0.0  # N, what the vehicle was last told to produce
        self._battery_warned = 0

    # ------------------------------------------------------------------ helpers

    def _estimate(self):
        return self.peer.estimate()

    def _yaw(self) -> float:
        return euler_zyx(self._estimate().quaternion)[2]

    def _event(self, text: str, severity: int = 6) -> None:
        log.info("simulated PX4: %s", text)
        self.peer.statustext(text, severity)
        self.peer.events.append((self.peer.now(), text))

    # ------------------------------------------------------------------ arming

    def request_arm(self, arm: bool, forced: bool, now: float) -> int:
        """COMPONENT_ARM_DISARM: the MAV_RESULT PX4 would answer."""
        if arm:
            if self.armed:
                return ACCEPTED
            if self.terminated:
                self._event("Arming denied: flight termination active", 3)
                return TEMPORARILY_REJECTED
            if not forced:
                if not self.preflight_ok:
                    self._event("Arming denied: preflight checks failed (simulated)", 3)
                    return TEMPORARILY_REJECTED
                if not self.landed:
                    self._event("Arming denied: vehicle not landed", 3)
                    return TEMPORARILY_REJECTED
                if self.mode in modes.NO_ARMING_MODES:
                    self._event(f"Arming denied: not possible in {self.mode.name}", 3)
                    return TEMPORARILY_REJECTED
                if self.mode == modes.OFFBOARD and not self.peer.offboard.signal_present(now):
                    self._event("Arming denied: no offboard signal", 3)
                    return TEMPORARILY_REJECTED
                if self.mode == modes.AUTO_MISSION and not self.peer.mission.has_mission():
                    self._event("Arming denied: no valid mission", 3)
                    return TEMPORARILY_REJECTED
            self._arm(now)
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if not forced and not self.landed:
            self._event("Disarming denied: not landed", 3)
            return TEMPORARILY_REJECTED
        self.disarm(now, "commanded" if not forced else "forced")
        return ACCEPTED

    def _arm(self, now: float) -> None:
        self.armed = True
        self.armed_at = now
        self.took_off = False
        self._landed_candidate_since = None
        est = self._estimate()
        self.home = np.array([est.position[0], est.position[1], 0.0])
        self.home_yaw = self._yaw()
        self.peer.on_armed(now)
        self._start_task_for_mode(now)
        self._event("Armed by external command")

    def disarm(self, now: float, why: str) -> None:
        if not self.armed:
            return
        self._event(f"Disarmed ({why})")  # first: whoever sees the vehicle disarmed finds the reason recorded
        self.armed = False
        self.task = None
        self.failsafe = None
        self.peer.model.command_motors_off()
        # PX4 stays in the mode it was in (Land after a landing); a ground station picks another to re-arm

    # ------------------------------------------------------------------ modes

    def request_mode(self, mode: modes.Px4Mode, now: float) -> int:
        """DO_SET_MODE (or a command that implies a mode): the MAV_RESULT PX4 would answer."""
        if mode.name in self.peer.faults.refuse_modes:
            self._event(f"{mode.name} refused (simulated)", 3)
            return TEMPORARILY_REJECTED
        if mode in modes.MANUAL_MODES:
            self._event(f"{mode.name} needs manual control (no RC)", 3)
            return TEMPORARILY_REJECTED
        if mode == modes.OFFBOARD and not self.peer.offboard.ready_for_offboard(now):
            age, streamed = self.peer.offboard.age(now), self.peer.offboard.streamed_for(now)
            self._event(f"Offboard refused: setpoints {age:.2f} s old, streaming {streamed:.2f} s", 3)
            return TEMPORARILY_REJECTED
        if mode == modes.AUTO_MISSION and not self.peer.mission.has_mission():
            self._event("Mission rejected: no valid mission", 3)
            return TEMPORARILY_REJECTED
        if mode in (modes.AUTO_RTL,) and self.home is None:
            self._event("Return mode rejected: no home position", 3)
            return TEMPORARILY_REJECTED
        self.failsafe = None  # a mode the ground station picks ends a latched failsafe, as in PX4
        self.set_mode(mode, now)
        return ACCEPTED

    def set_mode(self, mode: modes.Px4Mode, now: float, reason: str = "") -> None:
        changed = mode != self.mode
        self.mode = mode
        if changed:
            self._event(f"mode {mode.name}" + (f" ({reason})" if reason else ""))
        self._start_task_for_mode(now)

    def _start_task_for_mode(self, now: float) -> None:
        if not self.armed:
            self.task = None
            return
        est = self._estimate()
        yaw = self._yaw()
        p = self.params
        if self.mode == modes.OFFBOARD:
            self.task = self.peer.offboard_task
            self.peer.offboard_task.reset(est, yaw)
        elif self.mode == modes.AUTO_LAND:
            self.task = IdleTask(yaw) if self.landed else LandTask(now, est.position, p["MPC_LAND_SPEED"], yaw)
        elif self.mode == modes.AUTO_TAKEOFF:
            goal = np.array([est.position[0], est.position[1], self._takeoff_height()])
            self.task = LineTask(LineMove(np.array(est.position, float), goal, p["MPC_TKO_SPEED"],
                                          p["MPC_ACC_HOR"], now), yaw)
        elif self.mode == modes.AUTO_RTL:
            home = self.home if self.home is not None else est.position
            altitude = max(float(est.position[2]), p["RTL_RETURN_ALT"])
            legs = [
                (np.array([est.position[0], est.position[1], altitude]), p["MPC_Z_V_AUTO_UP"], p["MPC_ACC_HOR"]),
                (np.array([home[0], home[1], altitude]), p["MPC_XY_CRUISE"], p["MPC_ACC_HOR"]),
            ]
            self.task = SequenceTask(legs, est.position, now, yaw, land_speed=p["MPC_LAND_SPEED"])
        elif self.mode == modes.AUTO_MISSION:
            self.task = self.peer.mission.start_task(now, est, yaw, self.landed)
        else:  # AUTO.LOITER and anything else: hold here
            self.task = HoldTask(est.position, yaw)

    def _takeoff_height(self) -> float:
        requested = self.peer.takeoff_altitude
        base = self.home[2] if self.home is not None else 0.0
        return base + (requested if requested is not None else self.params["MIS_TAKEOFF_ALT"])

    # ------------------------------------------------------------------ every tick

    def update(self, now: float, dt: float):
        """Run the land detector, the auto-disarms and the failsafes; return the model command."""
        self._land_detector(now)
        self._auto_disarm(now)
        if self.armed:
            self._check_failsafes(now)
        if not self.armed or self.task is None:
            self.last_thrust = 0.0
            return MOTORS_OFF
        command = self.task.command(now, self._estimate(), self.landed)
        if self.mode == modes.AUTO_TAKEOFF and isinstance(self.task, LineTask) and self.task.done(now):
            self.set_mode(modes.AUTO_LOITER, now, "take-off complete")
        elif self.mode == modes.AUTO_MISSION and self.peer.mission.finished():
            if not self.landed:
                self.set_mode(modes.AUTO_LOITER, now, "mission complete")
        if isinstance(command, AttitudeCommand):
            self.last_thrust = command.thrust
        elif isinstance(command, PositionCommand):
            self.last_thrust = self.peer.hover_newtons
        return command

    def _land_detector(self, now: float) -> None:
        state = self.peer.true_state()
        on_ground = bool(state.landed) or state.position[2] <= GROUND_CONTACT_HEIGHT
        still = abs(state.velocity[2]) < 0.25 and float(np.linalg.norm(state.velocity[:2])) < 1.5
        actual = self.peer.collective_thrust()
        low_thrust = (not self.armed) or actual < 0.3 * self.peer.hover_newtons
        if self.landed:
            if not on_ground:
                self.landed = False
                self._landed_candidate_since = None
                if self.armed:
                    self.took_off = True
        else:
            if on_ground and still and low_thrust:
                if self._landed_candidate_since is None:
                    self._landed_candidate_since = now
                elif now - self._landed_candidate_since >= self.params["LNDMC_TRIG_TIME"]:
                    self.landed = True
                    self._landed_at = now
                    self._event("Landing detected")
            else:
                self._landed_candidate_since = None
        if self.landed:
            self.landed_state = ON_GROUND
        elif self.mode == modes.AUTO_TAKEOFF:
            self.landed_state = TAKEOFF
        elif self.mode == modes.AUTO_LAND or isinstance(self.task, LandTask) or getattr(self.task, "landing", False):
            self.landed_state = LANDING
        else:
            self.landed_state = IN_AIR

    def _auto_disarm(self, now: float) -> None:
        if not self.armed or not self.landed:
            return
        if self.took_off:
            limit = self.params["COM_DISARM_LAND"]
            since = self._landed_at if self._landed_at is not None else now
            if limit >= 0 and now - since >= limit:
                self.disarm(now, "landed")
        else:
            limit = self.params["COM_DISARM_PRFLT"]
            if limit > 0 and self.armed_at is not None and now - self.armed_at >= limit:
                self.disarm(now, "auto preflight disarming")

    def _failsafe_conditions(self, now: float) -> list[tuple[str, str]]:
        """(reason, action) for every failsafe condition that holds now."""
        p = self.params
        found = []
        if self.mode == modes.OFFBOARD and self.peer.offboard.age(now) > p["COM_OF_LOSS_T"]:
            found.append(("offboard signal lost", _offboard_loss_action(p["COM_OBL_RC_ACT"])))
        if self.peer.gcs_silence(now) > p["COM_DL_LOSS_T"]:
            action = _datalink_loss_action(p["NAV_DLL_ACT"])
            if action:
                found.append(("data link lost", action))
        battery = self.peer.battery_remaining()
        if battery < p["BAT_LOW_THR"] and self._battery_warned == 0:
            self._battery_warned = 1
            self._event("Low battery level", 4)
        if p["COM_LOW_BAT_ACT"] in (2, 3):
            if battery < p["BAT_EMERGEN_THR"]:
                found.append(("battery emergency", "land"))
            elif battery < p["BAT_CRIT_THR"]:
                found.append(("battery critical", "land" if p["COM_LOW_BAT_ACT"] == 2 else "rtl"))
        return found

    def _check_failsafes(self, now: float) -> None:
        """Fire the most severe failsafe that holds; a more severe one later replaces it (as in
        PX4's failsafe framework, where the strongest action wins)."""
        if self.landed:
            return
        conditions = self._failsafe_conditions(now)
        if conditions:
            reason, action = max(conditions, key=lambda c: SEVERITY[c[1]])
            current = self.failsafe
            if current is None or SEVERITY[action] > SEVERITY[current.action]:
                delay = self.params["COM_FAIL_ACT_T"] if action in ("rtl", "land") and current is None else 0.0
                self.failsafe = Failsafe(reason, action, now + delay)
                self._event(f"Failsafe activated: {reason}", 2)
                if delay > 0:
                    self.set_mode(modes.AUTO_LOITER, now, "failsafe hold")
        if self.failsafe is not None and not self.failsafe.acted and now >= self.failsafe.act_at:
            self.failsafe.acted = True
            self._act(self.failsafe.action, now, self.failsafe.reason)

    def _act(self, action: str, now: float, reason: str) -> None:
        if action == "hold":
            self.set_mode(modes.AUTO_LOITER, now, reason)
        elif action == "rtl":
            self.set_mode(modes.AUTO_RTL, now, reason)
        elif action == "land":
            self.set_mode(modes.AUTO_LAND, now, reason)
        elif action == "terminate":
            self.terminated = True
            self.peer.model.command_motors_off()
            self.disarm(now, f"flight termination: {reason}")
        elif action == "disarm":
            self.disarm(now, reason)
