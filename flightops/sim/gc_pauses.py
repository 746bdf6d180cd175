"""Short garbage-collector pauses for the simulators' real-time threads.

A real-time world thread (the SITL Crazyflie firmware's 1 kHz IMU stream, a fleet's physics) must not stop
for long. CPython's full collection (generation 2) walks every tracked object of the process, and in a
process that also holds a test session (pytest's ~150 000 objects) one took 122 ms, 0.4 s after a firmware
fleet's world clock had started (measured, 2026-12-25): that long no firmware got an IMU reading, all of them
at once. :func:`freeze_for_real_time` moves every object alive now into the permanent generation
(``gc.freeze``), which collections skip, so a later full collection walks only what was made since: with it,
no collection over 3 ms came after the clock started in two fleet flights. (It did not remove the world's
~100-170 ms of overruns while the firmwares boot, nor the lift-off divergences of three firmwares on two
cores: docs/fleet.md.) Frozen objects are still freed by reference counting; only reference cycles among them
are never collected (the set-up's: small).
"""

from __future__ import annotations

import gc


def freeze_for_real_time() -> None:
    """Collect once, then freeze what is alive (call before a real-time clock starts, not on it)."""
    gc.collect()
    gc.freeze()
