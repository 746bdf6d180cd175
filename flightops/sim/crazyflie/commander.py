"""The legacy roll/pitch/yaw-rate/thrust commander (CRTP port 3, channel 0).

Packet ``<fffH``: roll (deg), pitch (deg), yaw rate (deg/s), thrust (16-bit). What the firmware does
with it (``crtp_commander_rpyt.c``, default flight mode: roll and pitch as angles, yaw as a rate):

- Pitch: the firmware keeps attitudes in the "legacy" frame where pitch is inverted, and compares
  the packet's pitch with that inverted estimate; cflib's ``send_setpoint`` negates the pitch it is
  given before packing it. The two negations cancel: cflib's pitch argument is the right-handed
  pitch about body y (FLU), so a positive pitch tips the nose down and accelerates along +x. Here the
  packet's pitch is negated once to get that right-handed pitch.
- Yaw rate: the firmware negates the packet's yaw rate ("legacy rate input is inverted",
  ``setpoint->attitudeRate.yaw = -values->yaw``; so on protocol 7 and on current master alike:
  protocol 9 changed only the generic commander's types 8-10), so a positive packet yaw rate turns
  clockwise seen from above. Here it is negated once to get the right-handed rate about world z.
- Thrust lock: the motors stay off until a setpoint with zero thrust has been seen, and again
  whenever the commander's priority is "disabled" (at boot). Thrust below 1000 is motors off;
  thrust above 60000 is capped.
"""

from __future__ import annotations

import math
import struct
from typing import Callable

from flightops.sim.crazyflie.crtp import CrtpPacket
from flightops.sim.crazyflie.setpoint import PRIORITY_CRTP, PRIORITY_DISABLE, Setpoint, SetpointArbiter, SetpointKind
from flightops.sim.crazyflie.thrust_map import PWM_MAX_ACCEPTED, PWM_MIN_ACCEPTED

_RPYT = struct.Struct("<fffH")


class LegacyCommander:
    """Decodes RPYT setpoints into :class:`Setpoint` and hands them to the arbiter."""

    def __init__(self, arbiter: SetpointArbiter, observer: Callable[[Setpoint], None] | None = None):
        self._arbiter = arbiter
        self._observer = observer
        self.thrust_locked = True
        self.decoded = 0

    def decode(self, payload: bytes) -> Setpoint:
        """The setpoint a packet asks for (updates the thrust lock as the firmware does)."""
        if len(payload) < _RPYT.size:
            raise ValueError(f"RPYT setpoint of {len(payload)} bytes, expected {_RPYT.size}")
        roll_deg, pitch_deg, yaw_rate_dps, thrust = _RPYT.unpack_from(payload)
        if self._arbiter.priority == PRIORITY_DISABLE:
            self.thrust_locked = True
        if thrust == 0:
            self.thrust_locked = False
        if self.thrust_locked or thrust < PWM_MIN_ACCEPTED:
            command = 0
        else:
            command = min(thrust, PWM_MAX_ACCEPTED)
        return Setpoint(SetpointKind.ATTITUDE, source="rpyt",
                        roll=math.radians(roll_deg),
                        pitch=-math.radians(pitch_deg),  # undo the legacy inversion: right-handed pitch
                        yaw_rate=-math.radians(yaw_rate_dps),  # the firmware's inversion: right-handed
                        thrust_command=int(command))

    def handle(self, packet: CrtpPacket, now: float) -> list[CrtpPacket]:
        if packet.channel != 0:
            return []
        setpoint = self.decode(packet.data)
        self.decoded += 1
        if self._observer is not None:
            self._observer(setpoint)
        self._arbiter.submit(setpoint, PRIORITY_CRTP, now)
        return []
