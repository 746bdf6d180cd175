"""The "true" obstacles a simulated flight can hit, and the collision check against them.

The mission knows each obstacle only through a few boundary points with standard deviation
``sigma`` (eq. 2). A simulated world draws the truth: every prior point moved by N(0, sigma) per
coordinate, then refitted by the planner's own eq. 8-9 fit,
:func:`flightops.planning.risk.fit_obstacle` -- one fit and one definition of a fitted obstacle
for the planner and the simulator. Without uncertainty (:func:`nominal_obstacles`) the truth is
exactly the ellipse the planner fitted to the priors.

When the perturbed points do not fit an ellipse around them (the fit refuses a hyperbola, a
parabola, an ellipse that misses its points' mean, or a rank-deficient set; possible when sigma
is large against the obstacle's size), the truth is the convex hull of the perturbed points
(``scipy.spatial.ConvexHull``): the smallest convex footprint that holds every boundary point
the world drew, so such an obstacle is not silently dropped or made infinite.

A vehicle collides when its centre is below the obstacle's top and within ``radius`` (its body
radius) of the footprint, or inside it. For a fitted obstacle the distance is the exact
point-to-ellipse distance (:func:`flightops.planning.risk.clearance`); for a hull, the distance
to the polygon. ``TrueObstacle.polygon`` is always a footprint polygon that *contains* the
obstacle (for an ellipse: a circumscribed polygon), so a bounding box taken from it, as
:class:`flightops.sim.closed_loop.CollisionChecker` does, never misses a contact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from matplotlib.path import Path as PolygonPath
from scipy.spatial import ConvexHull

from flightops.errors import InputError
from flightops.planning.risk import ObstacleModel, clearance, fit_obstacle
from flightops.vehicle.fast_step import _jit
from flightops.world import Obstacle

#: vertices of the polygon that circumscribes a fitted ellipse
POLYGON_VERTICES = 72


@dataclass(frozen=True)
class TrueObstacle:
    """An obstacle as the simulated world has it.

    name : str
    polygon : ndarray, shape (M, 2), m
        A footprint polygon containing the obstacle: circumscribed about the fitted ellipse, or
        the convex hull itself when there is no ellipse.
    top : float, m
    floor : float, m: the bottom (0 on the ground; an exactly known no-fly zone may start higher)
    model : ObstacleModel or None
        The fitted ellipse (eq. 8-9, :func:`flightops.planning.risk.fit_obstacle`) that is the
        obstacle, or None when the footprint is the convex hull ``polygon``.
    """

    name: str
    polygon: np.ndarray
    top: float
    model: ObstacleModel | None = None
    floor: float = 0.0


def circumscribed_polygon(model: ObstacleModel, vertices: int = POLYGON_VERTICES) -> np.ndarray:
    """A polygon (vertices, 2) m whose edges touch the fitted ellipse from outside.

    The regular polygon circumscribed about the unit circle (vertices at radius ``1/cos(pi/n)``,
    between the touching points) mapped by the ellipse's affine map: an affine map keeps
    containment and tangency, so the polygon contains the ellipse and touches it at ``n`` points.
    """
    n = int(vertices)
    phi = (np.arange(n) + 0.5) * (2.0 * math.pi / n)
    scale = 1.0 / math.cos(math.pi / n)
    a, b = model.semi_axes
    local = scale * np.column_stack([a * np.cos(phi), b * np.sin(phi)])
    c, s = math.cos(model.angle), math.sin(model.angle)
    return local @ np.array([[c, s], [-s, c]]) + model.ellipse_center


def _truth(obstacle: Obstacle) -> TrueObstacle:
    """The fitted ellipse of ``obstacle``'s points, or their convex hull if they fit no ellipse.

    An obstacle known exactly (a box, a polygon) is its footprint itself.
    """
    if obstacle.kind != "points":
        return TrueObstacle(obstacle.name, np.asarray(obstacle.points, dtype=float), float(obstacle.top), None,
                            float(obstacle.floor))
    try:
        model = fit_obstacle(obstacle)
    except InputError:
        points = np.asarray(obstacle.points, dtype=float)
        return TrueObstacle(obstacle.name, points[ConvexHull(points).vertices], float(obstacle.top), None)
    return TrueObstacle(obstacle.name, circumscribed_polygon(model), float(obstacle.top), model)


def true_obstacles(obstacles: tuple[Obstacle, ...] | list[Obstacle], rng: np.random.Generator) -> tuple[TrueObstacle, ...]:
    """Draw the true obstacles from the priors (eq. 2) with ``rng``: points + N(0, sigma), refitted."""
    out = []
    for obstacle in obstacles:
        if obstacle.kind != "points":  # known exactly: no draw
            out.append(_truth(obstacle))
            continue
        points = np.asarray(obstacle.points, dtype=float)
        perturbed = points + rng.normal(0.0, obstacle.sigma, size=points.shape)
        out.append(_truth(Obstacle(obstacle.name, perturbed, obstacle.sigma, obstacle.top)))
    return tuple(out)


def nominal_obstacles(obstacles) -> tuple[TrueObstacle, ...]:
    """The obstacles as their priors say, unperturbed (for runs without uncertainty): the planner's fits."""
    return tuple(_truth(obstacle) for obstacle in obstacles)


def distance_to_polygon(polygon: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Distance (m, (N,)) from points xy (N, 2) to the polygon's boundary."""
    a = polygon
    b = np.roll(polygon, -1, axis=0)
    ab = b - a  # (M, 2)
    ap = xy[:, None, :] - a[None, :, :]  # (N, M, 2)
    t = np.clip(np.einsum("nmk,mk->nm", ap, ab) / np.maximum(np.einsum("mk,mk->m", ab, ab), 1e-12), 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.sqrt(((xy[:, None, :] - closest) ** 2).sum(axis=2)).min(axis=1)


def collisions(obstacles: tuple[TrueObstacle, ...], positions: np.ndarray, radius: float) -> np.ndarray:
    """Which positions (N, 3) m collide with any obstacle: below its top and inside its footprint grown by ``radius`` m."""
    positions = np.atleast_2d(np.asarray(positions, dtype=float))
    hit = np.zeros(positions.shape[0], dtype=bool)
    for obstacle in obstacles:
        below = positions[:, 2] < obstacle.top
        if obstacle.floor > 0.0:  # a zone that starts in the air: below it is free
            below &= positions[:, 2] > obstacle.floor
        if not below.any():
            continue
        if obstacle.model is not None:
            # signed distance to the ellipse (negative inside); every point here is below the top
            near = clearance((obstacle.model,), positions[below]) < radius
        else:
            xy = positions[below, :2]
            near = PolygonPath(obstacle.polygon).contains_points(xy) | (distance_to_polygon(obstacle.polygon, xy) < radius)
        hit[np.flatnonzero(below)] |= near
    return hit


#: the columns of :func:`contacts`'s ``ellipses``
ELLIPSE_COLUMNS = ("fitted", "a", "b", "centre_x", "centre_y", "cos", "sin")


def ellipse_row(obstacle: TrueObstacle) -> list[float]:
    """``obstacle``'s row of :func:`contacts`'s ``ellipses`` (``fitted`` 0 for a hull: decided by :func:`collisions`)."""
    model = obstacle.model
    if model is None:
        return [0.0] * len(ELLIPSE_COLUMNS)
    return [1.0, float(model.semi_axes[0]), float(model.semi_axes[1]), float(model.ellipse_center[0]),
            float(model.ellipse_center[1]), math.cos(model.angle), math.sin(model.angle)]


@_jit
def _ellipse_distance(a_, b_, cx, cy, c, s, px, py):
    """:func:`flightops.planning.risk._ellipse_distance` of one point (px, py) m, with its operations in its
    order (the same number, bit for bit): signed distance, negative inside. c, s: the cosine and sine of
    the major axis's angle."""
    r0 = px - cx
    r1 = py - cy
    y0 = abs(r0 * c + r1 * s)
    y1 = abs(-r0 * s + r1 * c)
    q0 = y0 / a_
    q1 = y1 / b_
    inside = q0 * q0 + q1 * q1 < 1.0
    if y1 > 1e-12 * a_:
        lo = -b_ * b_ + b_ * y1
        hi = -b_ * b_ + math.hypot(a_ * y0, b_ * y1)
        for _ in range(64):
            mid = 0.5 * (lo + hi)
            v0 = a_ * y0 / (mid + a_ * a_)
            v1 = b_ * y1 / (mid + b_ * b_)
            if v0 * v0 + v1 * v1 - 1.0 > 0.0:
                lo = mid
            else:
                hi = mid
        t = 0.5 * (lo + hi)
        x0 = a_ * a_ * y0 / (t + a_ * a_)
        x1 = b_ * b_ * y1 / (t + b_ * b_)
    else:
        focal = (a_ * a_ - b_ * b_) / a_
        off = y0 < focal
        ox = a_ * a_ * y0 / (a_ * a_ - b_ * b_ if focal > 0 else 1.0) if off else a_
        ox = min(ox, a_)
        x0 = ox
        q = ox / a_
        x1 = b_ * math.sqrt(max(0.0, 1.0 - q * q)) if off else 0.0
    distance = math.hypot(y0 - x0, y1 - x1)
    return -distance if inside else distance


@_jit
def contacts(first, end, positions, boxes, ellipses, radius, hit, pending, note):
    """Which of vehicles first..end-1 touch their own obstacles: the bounding-box test of
    :class:`~flightops.sim.closed_loop.CollisionChecker`, then for a fitted obstacle :func:`collisions`'
    exact test (distance to the ellipse < ``radius``), here; a hull in reach is left to :func:`collisions`
    (``pending`` (N, K) set, if ``note``). positions (N, >= 3) m; boxes (N, K, 6) (NaN rows: no obstacle);
    ellipses (N, K, 7) (:data:`ELLIPSE_COLUMNS`); hit (N,) bool, set to the answer."""
    for i in range(first, end):
        px, py, pz = positions[i, 0], positions[i, 1], positions[i, 2]
        touching = False
        for j in range(boxes.shape[1]):  # (indexed, not sliced: a view per pair costs reference counting)
            if not (px >= boxes[i, j, 0] and px <= boxes[i, j, 2] and py >= boxes[i, j, 1]
                    and py <= boxes[i, j, 3] and pz < boxes[i, j, 4] and pz > boxes[i, j, 5]):
                continue
            if ellipses[i, j, 0] == 0.0:
                if note:
                    pending[i, j] = True
            elif _ellipse_distance(ellipses[i, j, 1], ellipses[i, j, 2], ellipses[i, j, 3], ellipses[i, j, 4],
                                   ellipses[i, j, 5], ellipses[i, j, 6], px, py) < radius:
                touching = True
        hit[i] = touching
