"""Fly a plan in a vehicle's own local frame: :class:`AnchoredLink` translates between the two.

A plan lives in the mission's frame (the workspace box, the obstacles, the first setpoint above the
start). A motion-capture system, and our simulators, give the vehicle's position in that same frame.
A PX4 vehicle does not: its local frame (LOCAL_POSITION_NED) starts wherever its estimator
initialised, usually where it was switched on, and its height origin drifts with the barometer (PX4's
SIH shows 0.2-0.7 m at rest). So a plan is anchored: with ``--anchor start`` the spot the vehicle
rests on when the flight is prepared is the plan's first setpoint projected to the ground (z = 0),
and every position crossing the link is translated by that offset (a pure translation: the plan's
axes are east, north, up, as PX4's local frame is once rotated from NED). The geofence, the
obstacles and the targets then sit where the plan put them relative to the start. ``--anchor plan``
leaves the frames as they are (a positioning system in the mission's frame): the preflight then
refuses a vehicle that does not sit below the first setpoint.

In a fleet the plan's resting spot is each vehicle's home in the fleet manifest (``start`` is then that
home, which the plan's first setpoint is above), and a vehicle whose estimator reports where its frame
starts on Earth is also checked against it (``check_geo``): the spot it rests on, by its own GPS origin,
must be within a tolerance of its home as planned at ``home_geo``. Anchoring at the start alone would
fly vehicle k's plan from wherever the vehicle on vehicle k's link rests, so a fleet whose links were
given in the wrong order would fly each plan from a neighbour's home; the check refuses that before
anything arms.

The offset is measured once, as the mean of the states over ``window`` s after the inner link's
``prepare`` (the vehicle on the ground, its estimator settled), and never changes during the flight:
a drift of the vehicle's estimate is a drift of the vehicle, which our loop and its failsafes see.

``--anchor geo`` places the plan where it was planned on Earth instead: the setpoint file's
``home_geo`` is the plan frame's origin, the vehicle reports where its own local frame starts
(GPS_GLOBAL_ORIGIN), and :func:`~flightops.fly.links.geo_anchor.geo_anchor_offset` gives the
translation between the two. The preflight then refuses a vehicle that is not below the plan's start,
as with ``--anchor plan``.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Sequence

import numpy as np

from flightops.errors import InputError
from flightops.fly.link import FullStateSetpoint, LinkError, LinkState, TrajectoryPiece, VehicleLink

ANCHORS = ("plan", "start", "geo")
#: the links whose local frame is the vehicle's own (the rest are in the mission's frame)
ANCHORED_BY_DEFAULT = frozenset({"px4", "mavlink"})
#: where each anchor puts the plan, in words (the preflight's event and the flight's summary)
ANCHOR_PLACES = {"start": "at the vehicle's start", "geo": "at its home_geo through the vehicle's GPS_GLOBAL_ORIGIN"}


def default_anchor(scheme: str) -> str:
    """``start`` for a PX4 vehicle (its own local frame), ``plan`` for the rest."""
    return "start" if scheme in ANCHORED_BY_DEFAULT else "plan"


def check_anchor(anchor: str) -> str:
    if anchor not in ANCHORS:
        raise InputError("--anchor", "", "one of " + ", ".join(ANCHORS), anchor)
    return anchor


class AnchoredLink:
    """``inner`` seen in the plan's frame: positions out of it minus :attr:`anchor_offset`, into it plus.

    Parameters
    ----------
    inner
        The link in the vehicle's frame.
    start
        The plan's first setpoint (m, the mission's frame); its ground projection is where the
        vehicle is taken to rest.
    window
        Seconds of states averaged to measure where it rests.
    home_geo
        For ``--anchor geo``: the plan frame's origin on Earth (latitude, longitude deg, altitude m
        AMSL); the offset then comes from the vehicle's estimator origin, not from where it rests.
    check_geo
        ``(home_geo, tolerance m)``, with ``--anchor start``: if the vehicle reports its estimator origin,
        refuse (LinkError in :meth:`prepare`) when the offset that origin gives differs horizontally from
        the measured one by more than the tolerance (the vehicle does not rest where the plan's start is on
        Earth). Without an origin (no GNSS) nothing is checked.
    """

    def __init__(self, inner: VehicleLink, start, window: float = 0.5, home_geo=None, check_geo=None):
        self.inner = inner
        self.name = inner.name
        self.capabilities = inner.capabilities
        self._ground = np.array([float(start[0]), float(start[1]), 0.0])
        self._window = float(window)
        self._home_geo = None if home_geo is None else tuple(float(v) for v in home_geo)
        self._check_geo = None if check_geo is None else (tuple(float(v) for v in check_geo[0]), float(check_geo[1]))
        self.anchor_offset: np.ndarray | None = None  # vehicle frame - plan frame (m), once measured
        self.geo_disagreement: float | None = None  # m between the measured offset and the GPS origin's (check_geo)
        self.anchor = "start" if home_geo is None else "geo"
        self.anchor_description = f"the plan anchored {ANCHOR_PLACES[self.anchor]}"

    def __getattr__(self, name):  # what the executor does not know a link by (stats extras, missions)
        return getattr(self.inner, name)

    # --- the frame --------------------------------------------------------------------------------
    def _measure_offset(self, timeout: float) -> None:
        samples, seen = [], None
        end = time.monotonic() + max(self._window, 0.05)
        give_up = time.monotonic() + max(timeout, self._window)
        while time.monotonic() < end or (not samples and time.monotonic() < give_up):
            state = self.inner.latest_state()
            if state is not None and state.received != seen:
                seen = state.received
                samples.append(np.asarray(state.position, dtype=float))
            time.sleep(0.01)
        if not samples:
            raise LinkError(f"{self.name}: no state to anchor the plan at the vehicle's start")
        self.anchor_offset = np.mean(samples, axis=0) - self._ground

    def _check_against_origin(self, timeout: float) -> None:
        from flightops.fly.links.geo_anchor import geo_anchor_offset

        home_geo, tolerance = self._check_geo
        reader = getattr(self.inner, "estimator_origin", None)
        origin = reader(timeout) if reader is not None else None
        if origin is None:
            return
        expected = geo_anchor_offset(home_geo, origin, self._ground)
        self.geo_disagreement = float(np.hypot(*(self.anchor_offset - expected)[:2]))
        if self.geo_disagreement > tolerance:
            at = self._ground + (self.anchor_offset - expected)  # where it rests in the plan's frame, by its origin
            raise LinkError(f"{self.name}: this vehicle rests at ({at[0]:.2f}, {at[1]:.2f}) m by its GPS origin, "
                            f"{self.geo_disagreement:.2f} m from its home ({self._ground[0]:.2f}, "
                            f"{self._ground[1]:.2f}) in the plan (more than {tolerance:.2f} m): is it the vehicle "
                            "this plan is for (a fleet's links in the manifest's order)?")

    def _offset_from_origin(self, timeout: float) -> None:
        from flightops.fly.links.geo_anchor import geo_anchor_offset

        reader = getattr(self.inner, "estimator_origin", None)
        origin = reader(timeout) if reader is not None else None
        if origin is None:
            raise LinkError(f"{self.name}: the vehicle reports no estimator origin (GPS_GLOBAL_ORIGIN: no GNSS fix "
                            "yet?), so the plan cannot be placed at its home_geo; indoors, fly with --anchor start")
        self.anchor_offset = geo_anchor_offset(self._home_geo, origin, self._ground)

    def _to_plan(self, state: LinkState | None) -> LinkState | None:
        if state is None or self.anchor_offset is None:
            return state
        return dataclasses.replace(state, position=np.asarray(state.position, dtype=float) - self.anchor_offset)

    def _to_vehicle(self, position) -> np.ndarray:
        return np.asarray(position, dtype=float) + (self.anchor_offset if self.anchor_offset is not None else 0.0)

    # --- VehicleLink ------------------------------------------------------------------------------
    def connect(self, timeout: float) -> None:
        self.inner.connect(timeout)

    def prepare(self, timeout: float, own_tracking: bool = False) -> None:
        started = time.monotonic()
        self.inner.prepare(timeout, own_tracking=own_tracking)
        left = max(1.0, timeout - (time.monotonic() - started))
        if self.anchor == "geo":
            self._offset_from_origin(left)
        else:
            self._measure_offset(left)
            if self._check_geo is not None:
                self._check_against_origin(max(1.0, timeout - (time.monotonic() - started)))

    def latest_state(self) -> LinkState | None:
        return self._to_plan(self.inner.latest_state())

    def last_heard(self) -> float | None:
        return self.inner.last_heard()

    def arm(self, timeout: float) -> None:
        self.inner.arm(timeout)

    def disarm(self, timeout: float) -> None:
        self.inner.disarm(timeout)

    def send_attitude(self, setpoint) -> None:
        self.inner.send_attitude(setpoint)

    def send_full_state(self, setpoint: FullStateSetpoint) -> None:
        self.inner.send_full_state(dataclasses.replace(setpoint, position=self._to_vehicle(setpoint.position)))

    def takeoff(self, height: float, duration: float) -> None:
        self.inner.takeoff(height, duration)

    def land(self, duration: float) -> None:
        self.inner.land(duration)

    def upload_trajectory(self, pieces: Sequence[TrajectoryPiece], timeout: float) -> None:
        shift = self.anchor_offset if self.anchor_offset is not None else np.zeros(3)
        moved = []
        for piece in pieces:
            coefficients = np.array(piece.coefficients, dtype=float, copy=True)
            coefficients[:3, 0] += shift  # the constant term of x, y, z
            moved.append(dataclasses.replace(piece, coefficients=coefficients))
        self.inner.upload_trajectory(moved, timeout)

    def start_trajectory(self) -> None:
        self.inner.start_trajectory()

    def emergency_stop(self) -> None:
        self.inner.emergency_stop()

    def stats(self):
        stats = self.inner.stats()
        if self.anchor_offset is not None:
            stats.extra = {**stats.extra, "anchor_offset_m": [round(float(v), 3) for v in self.anchor_offset],
                           "anchor": self.anchor}
            if self.geo_disagreement is not None:
                stats.extra["anchor_geo_disagreement_m"] = round(self.geo_disagreement, 3)
        return stats

    def health(self) -> str | None:
        return self.inner.health()

    def close(self) -> None:
        self.inner.close()
