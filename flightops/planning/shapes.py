"""Obstacles known exactly (walls, buildings, no-fly zones), covered by ellipses for the planner.

The paper knows an obstacle only through uncertain boundary points and fits one ellipse (eq.
8-9). A real site also has footprints known exactly: a box (a building, a container), a polygon
(a building's outline, a no-fly zone from a map). Every stage of the planner works on ellipses --
exact segment tests, closed-form risk, exact clearance -- so an exact footprint is handed to it
as a *cover*: ellipses whose union contains the footprint, so that whatever clears the ellipses
clears the footprint. The cover is built so it overhangs the footprint little:

1. a polygon is cut into triangles (ear clipping: any simple polygon, convex or not);
2. each convex piece is wrapped in its smallest-area bounding rectangle (one side along an edge
   of the piece: rotating calipers, Freeman and Shapira 1975);
3. a rectangle of sides ``w >= h`` is cut into ``k = ceil(w / h)`` near-square cells along its
   length and each cell ``(w/k) x h`` is covered by the smallest ellipse through its corners, the
   one with semi-axes ``(w/k) / sqrt(2)`` and ``h / sqrt(2)`` (the affine image of a square's
   circumscribed circle: the minimum-area ellipse around a rectangle). Near-square cells keep the
   overhang of every ellipse at most ``(sqrt(2) - 1) / 2 = 0.21`` of the cell's longer side.

A box is its rectangle (step 3 directly). The covering ellipses are :class:`ObstacleModel` with
``sigma = 0`` (nothing uncertain), each named after its obstacle (``NAME#k``). Heights: each keeps
its obstacle's ``top`` (the ceiling) and ``floor``: a no-fly zone may start above the ground.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from flightops.planning.risk import ObstacleModel

#: the polygon area below which a triangle is dropped as degenerate (m^2)
_TINY_AREA = 1e-9


def ellipse_model(name: str, centre, semi_axes, angle: float, top: float, floor: float = 0.0) -> ObstacleModel:
    """An :class:`ObstacleModel` of a known ellipse (semi-axes ``a >= b`` in any order), ``f = 1`` at its centre."""
    a, b = float(semi_axes[0]), float(semi_axes[1])
    if b > a:
        a, b = b, a
        angle += math.pi / 2
    angle = (angle + math.pi / 2) % math.pi - math.pi / 2
    if angle <= -math.pi / 2:
        angle += math.pi
    c, s = math.cos(angle), math.sin(angle)
    rotation = np.array([[c, -s], [s, c]])
    shape = rotation @ np.diag([1.0 / a**2, 1.0 / b**2]) @ rotation.T
    theta = np.array([-shape[0, 0], -shape[1, 1], -2.0 * shape[0, 1], 0.0, 0.0])
    centre = np.asarray(centre, dtype=float)
    frozen = [np.array(v, dtype=float) for v in (centre, theta, centre, (a, b))]
    for v in frozen:
        v.flags.writeable = False
    return ObstacleModel(name=name, centre=frozen[0], theta=frozen[1], top=float(top), sigma=0.0,
                         ellipse_center=frozen[2], semi_axes=frozen[3], angle=float(angle), floor=float(floor))


def rectangle_cover(centre, length: float, width: float, angle: float, name: str, top: float,
                    floor: float = 0.0) -> list[ObstacleModel]:
    """Ellipses covering the rectangle ``length x width`` centred at ``centre``, its length along ``angle``."""
    length, width = float(length), float(width)
    if width > length:
        length, width = width, length
        angle += math.pi / 2
    width = max(width, 1e-6)
    cells = max(1, math.ceil(length / width - 1e-9))
    cell = length / cells
    direction = np.array([math.cos(angle), math.sin(angle)])
    centre = np.asarray(centre, dtype=float)
    models = []
    for k in range(cells):
        offset = (k + 0.5) * cell - length / 2.0
        models.append(ellipse_model(name, centre + offset * direction,
                                    (cell / math.sqrt(2.0), width / math.sqrt(2.0)), angle, top, floor))
    return models


def min_area_rectangle(points: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    """The smallest-area rectangle around convex ``points`` (m, (n, 2)) -> (centre, length, width, angle)."""
    points = np.asarray(points, dtype=float)
    best = None
    for i in range(len(points)):
        edge = points[(i + 1) % len(points)] - points[i]
        norm = math.hypot(*edge)
        if norm < 1e-12:
            continue
        u = edge / norm
        v = np.array([-u[1], u[0]])
        pu, pv = points @ u, points @ v
        area = np.ptp(pu) * np.ptp(pv)
        if best is None or area < best[0] - 1e-12:
            mid = 0.5 * (pu.max() + pu.min()) * u + 0.5 * (pv.max() + pv.min()) * v
            best = (area, mid, float(np.ptp(pu)), float(np.ptp(pv)), math.atan2(u[1], u[0]))
    if best is None:
        raise ValueError("a polygon with no extent")
    return best[1], best[2], best[3], best[4]


def _signed_area(polygon: np.ndarray) -> float:
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def is_simple(polygon: np.ndarray) -> bool:
    """Whether no two edges of the polygon (m, (n, 2)) cross or touch, other than neighbours at their vertex."""
    p = np.asarray(polygon, dtype=float)
    n = len(p)

    def orient(a, b, c):
        return np.sign((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    def on_segment(a, b, c):  # c on segment ab, given collinear
        return min(a[0], b[0]) - 1e-12 <= c[0] <= max(a[0], b[0]) + 1e-12 and \
            min(a[1], b[1]) - 1e-12 <= c[1] <= max(a[1], b[1]) + 1e-12

    for i in range(n):
        a, b = p[i], p[(i + 1) % n]
        for j in range(i + 1, n):
            if j == i or (j + 1) % n == i or j == (i + 1) % n:
                continue  # the same edge or a neighbour
            c, d = p[j], p[(j + 1) % n]
            o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
            if o1 != o2 and o3 != o4:
                return False
            if (o1 == 0 and on_segment(a, b, c)) or (o2 == 0 and on_segment(a, b, d)) or \
                    (o3 == 0 and on_segment(c, d, a)) or (o4 == 0 and on_segment(c, d, b)):
                return False
    return True


def triangulate(polygon: np.ndarray) -> list[np.ndarray]:
    """Ear clipping of a simple polygon (m, (n, 2), either orientation) -> triangles ((3, 2) each).

    Raises ValueError for a polygon that is not simple (:func:`is_simple`).
    """
    if not is_simple(polygon):
        raise ValueError("not a simple polygon (its edges cross)")
    points = np.asarray(polygon, dtype=float)
    if _signed_area(points) < 0:
        points = points[::-1]
    index = list(range(len(points)))
    triangles = []

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    guard = 0
    while len(index) > 3 and guard < 10 * len(points) ** 2:
        guard += 1
        for k in range(len(index)):
            i, j, m = index[k - 1], index[k], index[(k + 1) % len(index)]
            a, b, c = points[i], points[j], points[m]
            if cross(a, b, c) <= 1e-12:  # reflex or flat: not an ear
                continue
            others = [points[q] for q in index if q not in (i, j, m)]
            if any(cross(a, b, p) >= -1e-12 and cross(b, c, p) >= -1e-12 and cross(c, a, p) >= -1e-12
                   for p in others):
                continue
            triangles.append(np.array([a, b, c]))
            del index[k]
            break
        else:
            raise ValueError("not a simple polygon (its edges cross)")
    if len(index) == 3:
        triangles.append(points[index])
    return [t for t in triangles if abs(_signed_area(t)) > _TINY_AREA]


def polygon_cover(polygon: np.ndarray, name: str, top: float, floor: float = 0.0) -> list[ObstacleModel]:
    """Ellipses covering a simple polygon: its convex pieces' bounding rectangles, cut near-square.

    A convex polygon is one piece; a concave one is cut into triangles first.
    """
    polygon = np.asarray(polygon, dtype=float)
    pieces = [polygon] if is_convex(polygon) else triangulate(polygon)
    models = []
    for piece in pieces:
        centre, length, width, angle = min_area_rectangle(piece)
        models.extend(rectangle_cover(centre, length, width, angle, name, top, floor))
    return [replace(m, name=f"{name}#{k}") for k, m in enumerate(models)]


def is_convex(polygon: np.ndarray) -> bool:
    """Whether the simple polygon turns the same way at every vertex."""
    p = np.asarray(polygon, dtype=float)
    d1 = np.roll(p, -1, axis=0) - p
    d2 = np.roll(p, -2, axis=0) - np.roll(p, -1, axis=0)
    turns = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    return bool(np.all(turns >= -1e-12) or np.all(turns <= 1e-12))


def box_corners(centre, size, yaw: float) -> np.ndarray:
    """The four corners (m, (4, 2)) of a box footprint ``size = (along x, along y)`` turned by ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    half = np.asarray(size, dtype=float) / 2.0
    local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(centre, dtype=float)

