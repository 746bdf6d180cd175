"""Short garbage-collector pauses for the simulators' real-time threads.

A real-time world thread (the SITL Crazyflie firmware's 1 kHz IMU stream, a fleet's physics) must not stop
for long. CPython's full collection (generation 2) walks every tracked object of the process, and in a
process that also holds a test session (pytest's ~150 000 objects) it paused every thread for 21-86 ms
(measured during a flight of three real Crazyflie firmwares): that long no firmware got an IMU reading, and
all three at once. :func:`freeze_for_real_time` moves every object alive now into the permanent generation
(``gc.freeze``), which collections skip, so a later full collection walks only what was made since.
Frozen objects are still freed by reference counting; only reference cycles among them are never collected
(the set-up's: small).
"""

from __future__ import annotations

import gc


def freeze_for_real_time() -> None:
    """Collect once, then freeze what is alive (call before a real-time clock starts, not on it)."""
    gc.collect()
    gc.freeze()
