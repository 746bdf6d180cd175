"""Obstacle models and the risk function: the conic fit of eq. 8-9 and Alg. 2.

Each obstacle is known through a few uncertain points of its boundary (eq. 2). We fit the
normalised conic of eq. 8,

    f(u, v) = theta . [u^2, v^2, u v, u, v] + 1,

by least squares (the pseudo-inverse of eq. 9) in coordinates centred on the mean of the
obstacle's own prior points, refuse a fit that is not a real, bounded ellipse, and write the
result about the ellipse's own centre ``centre``. The obstacle is the vertical elliptic cylinder ``f >= 0`` from the ground up to
its ``top``; above the top it carries no risk and may be overflown.

Where we differ from the paper, and why
---------------------------------------
* **Centred coordinates remove Alg. 2's special case.** The paper fits eq. 8 in world
  coordinates, where the constant term 1 pins ``f = 1`` at the world origin. So the sign of ``f``
  inside the ellipse depends on whether the ellipse encloses the origin, which Alg. 2 has to test,
  and an ellipse whose boundary passes *through* the origin cannot be written in this form at all
  (its constant term is 0; nearby, the fit is ill-conditioned). Centred on the mean of its own
  boundary points, which lies inside the convex hull of the points and hence inside the fitted
  ellipse of any reasonable fit, the origin is always enclosed: ``f(0) = 1 > 0``, so ``f > 0``
  inside, ``f = 0`` on the boundary and ``f < 0`` outside, always. A fit for which this is not
  so (the quadratic form is not negative definite) is not an ellipse around its points and is
  refused with an :class:`~flightops.errors.InputError`.
* **The risk is normalised at the fitted centre.** Eq. 8's constant term sets ``f = 1`` at the
  origin of its coordinates, so the origin fixes the risk's scale. In the paper that is the world
  origin: the same obstacle has a different risk field, hence a different meaning of lambda,
  depending on its distance from it. Normalised at the mean of the obstacle's points (the fit's
  own coordinates), an obstacle observed from one side only gets a weaker field, because the
  mean lies off-centre where ``f`` is below its peak: 0.5 m outside a unit circle the risk was
  0.019 with a 90 degree arc of points against 0.080 with points all round -- the planner was
  least cautious where it knew least. So after the fit, eq. 8 is re-written about the fitted
  ellipse's centre and scaled to ``f = 1`` there: ``f(w) = 1 - w^T S w`` with ``S`` the
  ellipse's shape matrix, the same conic, one risk field per ellipse whatever points found it
  (``tests/test_risk.py`` checks a one-sided observation against a full one).
* **Risk is infinite inside, not 1.** Alg. 3 sets ``P = 1`` for a point inside an obstacle, so
  with ``P_adm >= 1`` a node inside an obstacle would be admissible. :func:`risk_of` returns
  ``inf`` inside and on the boundary (below the top), so no threshold admits it.
* **The top is tested per obstacle.** Alg. 3 compares the point's height with the top of the
  single riskiest obstacle only, so a point above a low tank but close to a tall wall would pass.
  Here each obstacle contributes zero risk above its own top, and the largest contribution counts.
* **Eq. 11 on the segment, not the line.** Eq. 11 asks whether the *line* through two nodes
  meets the conic; read literally, it rejects a link whose extension beyond its end points meets
  an obstacle. :func:`segment_hits` tests the segment, in 3-D: the segment meets the cylinder
  below its top.

Configuration space: the vehicle is not a point
-----------------------------------------------
The vehicle's body is a horizontal disc of radius ``r`` (``vehicle.radius``, by default the
profile's ``body_radius``: rotor arm plus propeller), the shape the simulator's collision test
uses. The planner therefore plans for the body's centre against *configuration-space* obstacles:
each fitted ellipse grown by ``r + planner.safety_margin`` (:func:`inflate_obstacle`), with its
top raised by the margin. Every stage sees only the grown models -- nodes (Alg. 3), links
(eq. 11), risk-aware links, targets (Alg. 6) and the trajectory's clearance check and repair --
so a centre outside a grown ellipse is a body at least ``safety_margin`` clear of the fit.

The set of centres whose body touches the ellipse ``E`` (semi-axes ``a >= b``) is the Minkowski
sum ``O = E + D_d`` with the disc ``D_d`` of radius ``d = r + margin``: its boundary is the
offset curve at normal distance ``d``, which is **not** an ellipse. We stand for it by the
ellipse ``E'`` with the same centre and axes and semi-axes ``(a + g, b + g)``, ``g >= d`` the
smallest growth for which ``E'`` contains ``O`` (:func:`inflation_growth`). Proof that it does,
and that the obvious ``g = d`` does not:

1. A compact convex set is contained in another iff its support function is nowhere larger.
   For a unit direction ``n`` in the ellipse's frame and ``t = n_x^2`` in [0, 1], ``E`` has
   ``h_E^2 = b^2 + (a^2 - b^2) t``, ``O`` has ``h_O = h_E + d``, and ``E'`` has
   ``h_E'^2 = (b + g)^2 + ((a + g)^2 - (b + g)^2) t`` -- *linear* in ``t``.
2. ``G(t) = h_O^2 = h_E^2 + 2 d h_E + d^2`` is concave in ``t`` (an affine function plus the
   square root of an affine function). So ``E' >= O`` iff the line ``h_E'^2(t)`` lies above the
   concave ``G`` on [0, 1], which holds for every tangent line of ``G``.
3. The naive ``g = d`` gives the line through ``G(0) = (b + d)^2`` and ``G(1) = (a + d)^2``: the
   *chord* of a concave function, which lies **below** it. That ellipse is contained in ``O``
   (touching it only at the axes) and is not conservative unless ``a = b``: for a 1.5 x 0.6 m
   ellipse grown by 0.35 m it falls 2.5 cm short of the offset curve in the diagonal directions
   (``tests/test_risk.py`` measures it).
4. Equal growth ``g`` makes ``h_E'^2`` tangent to ``G`` at ``t*`` when
   ``a' + b' = (a + b)(1 + d / h*)`` (the slopes agree) and the values agree; with
   ``a' = a + g``, ``b' = b + g`` this is ``g = d (a + b) / (2 h*)`` where ``h* = h_E(t*)`` is the
   positive root of ``h^3 + d h^2 - a b h - d (a + b)^2 / 4``. That cubic has exactly one
   positive root (one sign change, Descartes), it lies in ``[b, (a + b) / 2]`` (the cubic is
   ``<= 0`` at ``b`` and ``>= 0`` at ``(a + b)/2``), so ``t*`` is in [0, 1] and ``g >= d``, with
   ``g = d`` exactly for a circle. By 2, ``E'`` contains ``O``; it touches ``O`` at ``t*``, so no
   smaller equal growth does. The excess over the offset curve is at most ``g - d``, reached at
   the axes (by the triangle inequality ``h_E' <= h_E + g``, so ``h_E' - h_O <= g - d``): 2.6 cm for that 1.5 x 0.6 m ellipse grown by 0.35 m, nothing for a circle (the plan's
   ``obstacles[i].inflation`` reports ``g`` beside ``d``).

An ellipse keeps everything exact and cheap: eq. 11's segment test and the risk along a link
stay quadratics, and Alg. 2's risk keeps its form.

**The risk function (Alg. 2) is evaluated on the grown ellipse**, in its own normalised conic
(``f = 1`` at the same centre ``centre``, ``f = 0`` on the grown boundary): ``P = lambda / (-f)``
is the risk of the vehicle's *body* given where its centre is, infinite when the body (with its
margin) touches the fit. This is the configuration-space reading of Alg. 2, the one consistent
with Fig. 3, where the collision probability is measured against the vehicle's distance from the
obstacle, and the one under which ``risk <= P_adm`` implies a clear body. A
consequence: the band ``risk <= P_adm`` scales with the grown ellipse (for a circle of grown
radius ``R'``, ``P <= P_adm`` is ``rho >= R' sqrt(1 + lambda / P_adm)``), so lambda calibrated
for a point vehicle is slightly more cautious here.

Conventions: world ENU, metres. ``theta`` is in metres-based units: ``theta[0:3]`` in m^-2,
``theta[3:5]`` in m^-1, for coordinates in metres relative to ``centre``. "Below the top" means
``z <= top`` everywhere in this module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from flightops.errors import InputError
from flightops.world import MissionSpec, Obstacle


@dataclass(frozen=True)
class ObstacleModel:
    """The fitted model of one obstacle.

    Attributes
    ----------
    name : str
    centre : ndarray, shape (2,), m
        The fitted ellipse's centre: the origin of the coordinates ``theta`` refers to, where
        ``f = 1`` (the fit itself is made about the mean of the prior points; see the module notes).
    theta : ndarray, shape (5,)
        Eq. 8's parameters for ``(u, v) = (x, y) - centre`` (the linear terms are 0).
    top : float, m
        Height of the obstacle's top.
    sigma : float, m
        Standard deviation of the prior boundary points (the uncertainty band of the plot).
    ellipse_center : ndarray, shape (2,), m
        Geometric centre of the fitted ellipse, world x-y.
    semi_axes : ndarray, shape (2,), m
        Semi-major and semi-minor axes ``(a, b)``, ``a >= b``.
    angle : float, rad
        Direction of the major axis from the x axis, in (-pi/2, pi/2].
    inflation : float, m
        The clearance ``d`` this model was grown by from the fit (0 for the fit itself; see
        :func:`inflate_obstacle`): a point outside it is at least ``d`` from the fitted ellipse.
    floor : float, m
        Height of the obstacle's bottom: 0 for anything standing on the ground (every obstacle of
        the paper); above 0 for a no-fly zone that starts in the air (:mod:`~flightops.planning.shapes`).
        The obstacle occupies ``floor <= z <= top``; "below the top" in this module means that.
    """

    name: str
    centre: np.ndarray
    theta: np.ndarray
    top: float
    sigma: float
    ellipse_center: np.ndarray
    semi_axes: np.ndarray
    angle: float
    inflation: float = 0.0
    floor: float = 0.0

    @property
    def bottom(self) -> float:
        """The floor as the tests use it: ``-inf`` for an obstacle on the ground (it has no underside)."""
        return self.floor if self.floor > 0.0 else -math.inf

    def spans(self, z: np.ndarray) -> np.ndarray:
        """Whether heights ``z`` lie within the obstacle's extent, ``floor <= z <= top``."""
        return (z <= self.top) & (z >= self.bottom)

    @property
    def quadratic(self) -> np.ndarray:
        """The symmetric 2x2 matrix M of the quadratic part, ``f = u^T M u + b^T u + 1`` (m^-2)."""
        t = self.theta
        return np.array([[t[0], 0.5 * t[2]], [0.5 * t[2], t[1]]])

    @property
    def linear(self) -> np.ndarray:
        """The linear part b of ``f`` (m^-1), shape (2,)."""
        return np.asarray(self.theta[3:5])


def _frozen(values) -> np.ndarray:
    array = np.array(values, dtype=float)
    array.flags.writeable = False
    return array


def fit_obstacle(obstacle: Obstacle, source: str = "<mission>", index: int = 0) -> ObstacleModel:
    """Fit eq. 8 to one obstacle's prior boundary points by least squares (eq. 9).

    Parameters
    ----------
    obstacle : Obstacle
        Its ``points`` (m, shape (n, 2), n >= 5), ``top`` and ``sigma``.
    source, index
        The spec file and the obstacle's index, for the error message.

    Returns
    -------
    ObstacleModel

    Raises
    ------
    InputError
        On field ``obstacles[index].points`` if the points do not determine a unique conic or the
        conic is not a real ellipse around them (not negative definite, or empty).

    Notes
    -----
    The design matrix is built in coordinates scaled by the points' RMS radius (so its columns
    have comparable size whatever the obstacle's size) and the solution is scaled back; this does
    not change the least-squares solution, only its conditioning.
    """
    field = f"obstacles[{index}].points"
    points = np.asarray(obstacle.points, dtype=float)
    centre = points.mean(axis=0)
    rel = points - centre
    scale = float(np.sqrt(np.mean(np.sum(rel**2, axis=1))))
    if not scale > 0.0:
        raise InputError(source, field, "distinct boundary points", "all points equal")
    u, v = rel[:, 0] / scale, rel[:, 1] / scale
    design = np.column_stack([u * u, v * v, u * v, u, v])
    solution, _, rank, _ = np.linalg.lstsq(design, -np.ones(len(points)), rcond=None)
    if rank < 5:
        raise InputError(source, field, "boundary points that determine one conic (no 4 of 5 on a line)",
                         f"rank {rank} of 5")
    theta = solution / np.array([scale**2, scale**2, scale**2, scale, scale])
    quad = np.array([[theta[0], 0.5 * theta[2]], [0.5 * theta[2], theta[1]]])
    # A real ellipse with f > 0 inside: the quadratic form is negative definite (the discriminant
    # theta3^2 - 4 theta1 theta2 < 0 and theta1 < 0), and f at the ellipse's centre is positive.
    discriminant = theta[2] ** 2 - 4.0 * theta[0] * theta[1]
    if not (discriminant < 0.0 and theta[0] < 0.0):
        kind = "a hyperbola or parabola" if discriminant >= 0.0 else "an ellipse that does not enclose its points"
        raise InputError(source, field, "boundary points that fit an ellipse around them (eq. 8-9)",
                         f"a fit that is {kind}")
    linear = theta[3:5]
    centre_offset = -0.5 * np.linalg.solve(quad, linear)
    peak = 1.0 + 0.5 * float(linear @ centre_offset)  # f at the ellipse's centre
    if not peak > 0.0:
        raise InputError(source, field, "boundary points that fit a real ellipse (eq. 8-9)", "an empty ellipse")
    # Ellipse (u - u_e)^T (-M / peak) (u - u_e) = 1: semi-axes from the eigenvalues.
    eigenvalues, eigenvectors = np.linalg.eigh(-quad / peak)  # ascending: the first is the major axis
    semi_axes = 1.0 / np.sqrt(eigenvalues)
    major = eigenvectors[:, 0]
    angle = math.atan2(major[1], major[0])
    if angle <= -math.pi / 2:
        angle += math.pi
    elif angle > math.pi / 2:
        angle -= math.pi
    # Eq. 8 again, re-centred on the fitted ellipse's centre and normalised there (f = 1 at the
    # centre, 0 on the boundary): f(w) = 1 - w^T (-M / peak) w, no linear term. See the module notes.
    shape = -quad / peak
    normalised = np.array([-shape[0, 0], -shape[1, 1], -2.0 * shape[0, 1], 0.0, 0.0])
    return ObstacleModel(
        name=obstacle.name, centre=_frozen(centre + centre_offset), theta=_frozen(normalised), top=float(obstacle.top),
        sigma=float(obstacle.sigma), ellipse_center=_frozen(centre + centre_offset), semi_axes=_frozen(semi_axes),
        angle=float(angle),
    )


def fit_obstacles(spec: MissionSpec) -> tuple[ObstacleModel, ...]:
    """Alg. 2: the fitted model of every obstacle of ``spec`` (see :func:`fit_obstacle`).

    An obstacle known exactly (a box or a polygon) gives the ellipses that cover it
    (:func:`flightops.planning.shapes.polygon_cover`, named ``NAME#k``), so the result may hold
    more models than the spec has obstacles; :func:`source_name` maps a model to its obstacle.
    """
    from flightops.planning.shapes import polygon_cover

    models: list[ObstacleModel] = []
    for k, ob in enumerate(spec.obstacles):
        if ob.kind == "points":
            models.append(fit_obstacle(ob, spec.source, k))
        else:
            models.extend(polygon_cover(ob.points, ob.name, ob.top, ob.floor))
    return tuple(models)


def source_name(model: ObstacleModel) -> str:
    """The name of the spec obstacle a model stands for (a cover's ``NAME#k`` -> ``NAME``)."""
    return model.name.split("#", 1)[0]


def inflation_growth(a: float, b: float, distance: float) -> float:
    """The equal growth ``g`` of both semi-axes that makes an ellipse contain its offset region.

    Parameters
    ----------
    a, b : float, m
        Semi-axes of the ellipse, ``a >= b > 0``.
    distance : float, m
        The offset ``d >= 0``: the region is every point within ``d`` of the ellipse.

    Returns
    -------
    float
        ``g >= d``, m: the smallest growth for which the ellipse with semi-axes
        ``(a + g, b + g)`` contains the ellipse's ``d``-offset region (the module notes prove it):
        ``g = d (a + b) / (2 h)`` with ``h`` the positive root of
        ``h^3 + d h^2 - a b h - d (a + b)^2 / 4`` (``scipy.optimize.brentq`` on its bracket
        ``[b, (a + b) / 2]``). ``g = d`` for a circle or ``d = 0``.
    """
    a, b, d = float(a), float(b), float(distance)
    if a < b:
        a, b = b, a
    if not b > 0.0 or not d >= 0.0:
        raise ValueError(f"expected semi-axes > 0 and a distance >= 0, got a={a}, b={b}, d={d}")
    if d == 0.0 or a - b <= 1e-12 * a:
        return d
    mid = 0.5 * (a + b)

    def cubic(h: float) -> float:
        return ((h + d) * h - a * b) * h - d * mid * mid

    if cubic(mid) <= 0.0:  # a rounding-level root at the upper end of the bracket
        return d
    from scipy.optimize import brentq  # here: importing scipy.optimize costs 0.35 s of every command's start

    h = brentq(cubic, b, mid, xtol=1e-15 * mid, rtol=4 * np.finfo(float).eps, maxiter=200)
    return d * mid / h


def inflate_obstacle(model: ObstacleModel, distance: float, raise_top: float = 0.0) -> ObstacleModel:
    """The configuration-space obstacle: ``model`` grown to contain every point within ``distance``.

    Parameters
    ----------
    model : ObstacleModel
        A fitted obstacle (``model.inflation == 0``).
    distance : float, m
        ``d = vehicle radius + safety margin`` (>= 0).
    raise_top : float, m
        How far the top is raised (the safety margin: the body is a flat disc, see the module
        notes), >= 0.

    Returns
    -------
    ObstacleModel
        Same centre, axes direction, ``centre`` and ``sigma``; semi-axes grown by
        :func:`inflation_growth` (so it contains the ``d``-offset region of the fit, and a point
        outside it is at least ``d`` from the fitted ellipse); ``theta`` its eq. 8 conic in
        coordinates centred on ``centre``, normalised to ``f(centre) = 1`` as the fit is;
        ``inflation = d``; ``top`` raised by ``raise_top``.
    """
    d = float(distance)
    if not d >= 0.0 or not raise_top >= 0.0:
        raise ValueError(f"distance, raise_top: expected lengths >= 0 m, got {distance!r}, {raise_top!r}")
    if model.inflation != 0.0:
        raise ValueError(f"{model.name}: already inflated by {model.inflation} m")
    if d == 0.0 and raise_top == 0.0:
        return model
    a, b = float(model.semi_axes[0]), float(model.semi_axes[1])
    g = inflation_growth(a, b, d)
    semi = np.array([a + g, b + g])
    c, s = math.cos(model.angle), math.sin(model.angle)
    rotation = np.array([[c, -s], [s, c]])
    shape = rotation @ np.diag(1.0 / semi**2) @ rotation.T  # (x - e)^T S (x - e) <= 1
    offset = np.asarray(model.ellipse_center) - np.asarray(model.centre)  # e in centred coordinates
    peak = 1.0 - float(offset @ shape @ offset)  # > 0: the centre is inside the fit, hence inside this
    quad = -shape / peak
    linear = 2.0 * (shape @ offset) / peak
    theta = np.array([quad[0, 0], quad[1, 1], 2.0 * quad[0, 1], linear[0], linear[1]])
    return ObstacleModel(
        name=model.name, centre=model.centre, theta=_frozen(theta), top=float(model.top) + float(raise_top),
        sigma=model.sigma, ellipse_center=model.ellipse_center, semi_axes=_frozen(semi), angle=model.angle,
        inflation=d, floor=max(0.0, float(model.floor) - float(raise_top)) if model.floor > 0.0 else 0.0,
    )


def inflate_obstacles(models: tuple[ObstacleModel, ...], distance: float,
                      raise_top: float = 0.0) -> tuple[ObstacleModel, ...]:
    """:func:`inflate_obstacle` for every model."""
    return tuple(inflate_obstacle(m, distance, raise_top) for m in models)


def conic_value(model: ObstacleModel, xy: np.ndarray) -> np.ndarray:
    """Eq. 8: ``f`` at world points ``xy`` (m, shape (..., 2)); > 0 inside, 0 on, < 0 outside."""
    xy = np.asarray(xy, dtype=float)
    u = xy[..., 0] - model.centre[0]
    v = xy[..., 1] - model.centre[1]
    t = model.theta
    return t[0] * u * u + t[1] * v * v + t[2] * u * v + t[3] * u + t[4] * v + 1.0


def _risk_from_conic(f: np.ndarray, lam: float) -> np.ndarray:
    """Alg. 2's risk for conic values ``f``: ``lam / (-f)`` outside, ``inf`` inside or on."""
    f = np.asarray(f, dtype=float)
    out = np.full(f.shape, np.inf)
    outside = f < 0.0
    out[outside] = lam / (-f[outside])
    return out


# --------------------------------------------------------------------------------------------
# Spatial pruning. A stage that tests many points or segments against many obstacles only needs
# the pairs that are close: outside the disc of radius ``a`` (the semi-major axis) about an
# ellipse's centre a point is outside it, and outside the disc of radius ``a sqrt(1 + lam / P)``
# its risk is below P (with ``f = 1 - q`` and ``q >= |w|^2 / a^2``, risk = lam / (q - 1)). The
# tests below evaluate the conic only for the pairs within reach, found with one vectorised
# distance test per obstacle (cheap next to the conic), so their cost grows with the pairs that
# matter, not with points x obstacles.


def _reach(model: ObstacleModel, lam: float = 0.0, bound: float = math.inf) -> float:
    """The radius (m) about ``model.centre`` beyond which a point is outside and its risk < ``bound``."""
    a = float(model.semi_axes[0])
    if not math.isfinite(bound) or lam == 0.0:
        return a
    return a * math.sqrt(1.0 + lam / bound)


#: points or segments per block in the pruned tests (bounds their points x obstacles arrays to a few MB)
_CHUNK = 4096


def _geometry(models: tuple[ObstacleModel, ...]) -> tuple[np.ndarray, ...]:
    """Centres (K, 2), semi-major axes, semi-minor axes, tops and floors (K,) of the models."""
    centres = np.array([m.centre for m in models], dtype=float).reshape(-1, 2)
    major = np.array([float(m.semi_axes[0]) for m in models])
    minor = np.array([float(m.semi_axes[1]) for m in models])
    tops = np.array([float(m.top) for m in models])
    floors = np.array([m.bottom for m in models])
    return centres, major, minor, tops, floors


def _points_near(models: tuple[ObstacleModel, ...], points: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(N, K): point n is below model k's top and within ``radii[k]`` horizontally of its centre."""
    centres, _, _, tops, floors = _geometry(models)
    rel = points[:, None, :2] - centres[None, :, :]
    z = points[:, 2][:, None]
    return (z <= tops[None, :]) & (z >= floors[None, :]) & (np.einsum("nkj,nkj->nk", rel, rel) <= (radii * radii)[None, :])


def _segments_near(models: tuple[ObstacleModel, ...], a: np.ndarray, b: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(E, K): segment e has a point below model k's top within ``radii[k]`` horizontally of its centre."""
    centres, _, _, tops, floors = _geometry(models)
    d = b[:, :2] - a[:, :2]
    rel = centres[None, :, :] - a[:, None, :2]
    length2 = np.einsum("ej,ej->e", d, d)
    safe = np.where(length2 > 0.0, length2, 1.0)
    s = np.clip(np.einsum("ekj,ej->ek", rel, d) / safe[:, None], 0.0, 1.0) * (length2 > 0.0)[:, None]
    gap = rel - s[..., None] * d[:, None, :]
    low = ((np.minimum(a[:, 2], b[:, 2])[:, None] <= tops[None, :])
           & (np.maximum(a[:, 2], b[:, 2])[:, None] >= floors[None, :]))
    return low & (np.einsum("ekj,ekj->ek", gap, gap) <= (radii * radii)[None, :])


def _near_points(models: tuple[ObstacleModel, ...], points: np.ndarray, radii: np.ndarray):
    """(k, rows) for each model k with points within reach, block by block (rows index ``points``)."""
    for start in range(0, len(points), _CHUNK):
        near = _points_near(models, points[start:start + _CHUNK], radii)
        for k in np.flatnonzero(near.any(axis=0)):
            yield k, start + np.flatnonzero(near[:, k])


def _near_segments(models: tuple[ObstacleModel, ...], a: np.ndarray, b: np.ndarray, radii: np.ndarray):
    """(k, rows) for each model k with segments within reach, block by block (rows index ``a``, ``b``)."""
    for start in range(0, len(a), _CHUNK):
        near = _segments_near(models, a[start:start + _CHUNK], b[start:start + _CHUNK], radii)
        for k in np.flatnonzero(near.any(axis=0)):
            yield k, start + np.flatnonzero(near[:, k])


def _reaches(models: tuple[ObstacleModel, ...], lam: float = 0.0, bound: float = math.inf) -> np.ndarray:
    return np.array([_reach(m, lam, bound) for m in models])


def risk_within(models: tuple[ObstacleModel, ...], points: np.ndarray, lam: float, bound: float) -> np.ndarray:
    """Whether each point's risk (:func:`risk_of`) is <= ``bound``, testing only the obstacles within reach."""
    points = np.atleast_2d(np.asarray(points, dtype=float))
    ok = np.ones(points.shape[0], dtype=bool)
    models = tuple(models)
    if not models:
        return ok
    for k, rows in _near_points(models, points, _reaches(models, lam, bound)):
        ok[rows] &= _risk_from_conic(conic_value(models[k], points[rows, :2]), lam) <= bound
    return ok


def segment_risk_within(models: tuple[ObstacleModel, ...], a: np.ndarray, b: np.ndarray, lam: float,
                        bound: float) -> np.ndarray:
    """Whether each segment's largest risk (:func:`segment_max_risk`) is <= ``bound``, pruned by reach."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    b = np.atleast_2d(np.asarray(b, dtype=float))
    ok = np.ones(a.shape[0], dtype=bool)
    models = tuple(models)
    if not models:
        return ok
    for k, rows in _near_segments(models, a, b, _reaches(models, lam, bound)):
        peak = _segment_conic_peak(models[k], a[rows], b[rows])
        risk = np.zeros(len(rows))
        present = peak > -np.inf
        risk[present] = _risk_from_conic(peak[present], lam)
        ok[rows] &= risk <= bound
    return ok


def risk_of(models: tuple[ObstacleModel, ...], points: np.ndarray, lam: float) -> np.ndarray:
    """Alg. 2 / Alg. 3: the largest collision risk at each point.

    Parameters
    ----------
    models : the fitted obstacles.
    points : ndarray, shape (N, 3), m, world ENU.
    lam : float
        Alg. 2's lambda (>= 0).

    Returns
    -------
    ndarray, shape (N,)
        ``max_k P_k``: for an obstacle whose top is at or above the point, ``lam / (-f_k)``
        outside its ellipse and ``inf`` inside or on it (the paper says 1; see the module notes);
        zero from an obstacle the point is above. Zero with no obstacles.
    """
    points = np.atleast_2d(np.asarray(points, dtype=float))
    risk = np.zeros(points.shape[0])
    for model in models:
        below = model.spans(points[:, 2])
        if not below.any():
            continue
        risk[below] = np.maximum(risk[below], _risk_from_conic(conic_value(model, points[below, :2]), lam))
    return risk


def inside_any(models: tuple[ObstacleModel, ...], points: np.ndarray) -> np.ndarray:
    """Whether each point (m, shape (N, 3)) lies inside or on an obstacle, below its top."""
    points = np.atleast_2d(np.asarray(points, dtype=float))
    hit = np.zeros(points.shape[0], dtype=bool)
    models = tuple(models)
    if not models:
        return hit
    for k, rows in _near_points(models, points, _reaches(models)):
        hit[rows] |= conic_value(models[k], points[rows, :2]) >= 0.0
    return hit


def _segment_conic_peak(model: ObstacleModel, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The largest ``f`` along each segment's part below the top (``-inf`` if none is below).

    Along ``p(s) = a + s (b - a)``, ``s`` in [0, 1], the conic is the quadratic
    ``f(s) = A s^2 + B s + C`` with ``A = d^T M d <= 0`` (M negative definite), so ``f`` is concave
    and its maximum over an interval is at the vertex ``-B / (2A)`` clamped into the interval, or
    at an end when ``A = 0`` (a vertical segment). The part below the top is the interval of
    ``s`` where ``z(s) <= top`` (``z`` is linear in ``s``).
    """
    d = b - a
    u0 = a[:, :2] - model.centre
    dxy = d[:, :2]
    quad, lin = model.quadratic, model.linear
    A = np.einsum("ni,ij,nj->n", dxy, quad, dxy)
    B = 2.0 * np.einsum("ni,ij,nj->n", u0, quad, dxy) + dxy @ lin
    C = np.einsum("ni,ij,nj->n", u0, quad, u0) + u0 @ lin + 1.0
    # Interval of s in [0, 1] with floor <= z(s) <= top.
    lo = np.zeros(len(a))
    hi = np.ones(len(a))
    az, dz = a[:, 2], d[:, 2]
    rising = dz > 0.0
    falling = dz < 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        crossing = (model.top - az) / dz
        under = (model.bottom - az) / dz
    hi = np.where(rising, np.minimum(hi, crossing), np.where(falling, np.minimum(hi, under), hi))
    lo = np.where(falling, np.maximum(lo, crossing), np.where(rising, np.maximum(lo, under), lo))
    level = ~(rising | falling)
    empty = (lo > hi) | (level & ((az > model.top) | (az < model.bottom)))
    # Vertex of the concave parabola, clamped into [lo, hi]; A == 0 -> constant or linear in s.
    with np.errstate(divide="ignore", invalid="ignore"):
        vertex = np.where(A < 0.0, -B / (2.0 * A), np.where(B > 0.0, hi, lo))
    s = np.clip(vertex, lo, hi)
    peak = (A * s + B) * s + C
    # Guard the ends too (covers rounding in the vertex and A == 0 exactly).
    peak = np.maximum(peak, np.maximum((A * lo + B) * lo + C, (A * hi + B) * hi + C))
    return np.where(empty, -np.inf, peak)


def segment_hits(models: tuple[ObstacleModel, ...], a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Eq. 11: whether each 3-D segment ``a -> b`` meets an obstacle below its top.

    Parameters
    ----------
    a, b : ndarray, shape (N, 3), m
        Segment ends.

    Returns
    -------
    ndarray of bool, shape (N,)
        True where some point of the segment with ``z <= top`` lies inside or on the fitted
        ellipse (``f >= 0``): the quadratic ``f(s)`` along the segment has a non-negative value on
        the part of [0, 1] below the top, i.e. ``L(p_i, p_j) - f = 0`` has a solution there or the
        segment lies inside. Vectorised over segments; one pass per obstacle.
    """
    a = np.atleast_2d(np.asarray(a, dtype=float))
    b = np.atleast_2d(np.asarray(b, dtype=float))
    hit = np.zeros(a.shape[0], dtype=bool)
    models = tuple(models)
    if not models:
        return hit
    for k, rows in _near_segments(models, a, b, _reaches(models)):
        hit[rows] |= _segment_conic_peak(models[k], a[rows], b[rows]) >= 0.0
    return hit


def segment_max_risk(models: tuple[ObstacleModel, ...], a: np.ndarray, b: np.ndarray, lam: float) -> np.ndarray:
    """The largest risk along each segment (risk-aware links, the paper's Section V-A future work).

    Parameters
    ----------
    a, b : ndarray, shape (N, 3), m
    lam : float, Alg. 2's lambda.

    Returns
    -------
    ndarray, shape (N,)
        ``max over obstacles of max over the segment's part below the top of lam / (-f)``; ``inf``
        where the segment meets an obstacle, 0 where it is above every top. The risk is monotone
        in ``f`` outside the ellipse, so its maximum is at the maximum of the concave quadratic
        ``f(s)``: found exactly (see :func:`_segment_conic_peak`), not by sampling.
    """
    a = np.atleast_2d(np.asarray(a, dtype=float))
    b = np.atleast_2d(np.asarray(b, dtype=float))
    risk = np.zeros(a.shape[0])
    for model in models:
        peak = _segment_conic_peak(model, a, b)
        present = peak > -np.inf
        risk[present] = np.maximum(risk[present], _risk_from_conic(peak[present], lam))
    return risk


def _ellipse_distance(model: ObstacleModel, xy: np.ndarray) -> np.ndarray:
    """Signed Euclidean distance (m) from world points ``xy`` (shape (N, 2)) to the fitted ellipse.

    Negative inside. The closest point ``x`` on the ellipse ``sum (x_i / a_i)^2 = 1`` to a point
    ``y`` (in the ellipse's frame, folded into the first quadrant) satisfies
    ``x_i = a_i^2 y_i / (t + a_i^2)`` for the root ``t > -b^2`` of the decreasing function
    ``F(t) = sum (a_i y_i / (t + a_i^2))^2 - 1``; the root is bracketed by
    ``[-b^2 + b y_1, -b^2 + |(a y_0, b y_1)|]`` and found by bisection (hand-written because it is
    vectorised over all points; no library offers point-to-ellipse distance). On the major axis
    (``y_1 = 0``) inside the evolute the closest point is off-axis and given in closed form.
    """
    a_, b_ = float(model.semi_axes[0]), float(model.semi_axes[1])
    c, s = math.cos(model.angle), math.sin(model.angle)
    rel = np.asarray(xy, dtype=float) - model.ellipse_center
    y0 = np.abs(rel[:, 0] * c + rel[:, 1] * s)
    y1 = np.abs(-rel[:, 0] * s + rel[:, 1] * c)
    inside = (y0 / a_) ** 2 + (y1 / b_) ** 2 < 1.0
    x0 = np.empty_like(y0)
    x1 = np.empty_like(y1)
    tiny = 1e-12 * a_
    general = y1 > tiny
    if general.any():
        g0, g1 = y0[general], y1[general]
        lo = -b_ * b_ + b_ * g1
        hi = -b_ * b_ + np.hypot(a_ * g0, b_ * g1)
        for _ in range(64):  # the bracket is < 1e3 m^2 wide: 64 halvings reach float resolution
            mid = 0.5 * (lo + hi)
            value = (a_ * g0 / (mid + a_ * a_)) ** 2 + (b_ * g1 / (mid + b_ * b_)) ** 2 - 1.0
            lo = np.where(value > 0.0, mid, lo)
            hi = np.where(value > 0.0, hi, mid)
        t = 0.5 * (lo + hi)
        x0[general] = a_ * a_ * g0 / (t + a_ * a_)
        x1[general] = b_ * b_ * g1 / (t + b_ * b_)
    axis = ~general
    if axis.any():
        g0 = y0[axis]
        focal = (a_ * a_ - b_ * b_) / a_
        off = g0 < focal
        with np.errstate(invalid="ignore", divide="ignore"):
            ox = np.where(off, a_ * a_ * g0 / np.where(focal > 0, a_ * a_ - b_ * b_, 1.0), a_)
        ox = np.minimum(ox, a_)
        x0[axis] = ox
        x1[axis] = np.where(off, b_ * np.sqrt(np.maximum(0.0, 1.0 - (ox / a_) ** 2)), 0.0)
    distance = np.hypot(y0 - x0, y1 - x1)
    return np.where(inside, -distance, distance)


def clearance(models: tuple[ObstacleModel, ...], points: np.ndarray) -> np.ndarray:
    """Horizontal distance (m) from each point to the nearest fitted obstacle boundary.

    Parameters
    ----------
    points : ndarray, shape (N, 3), m

    Returns
    -------
    ndarray, shape (N,)
        For each point, the smallest signed horizontal Euclidean distance to the boundary of an
        obstacle whose top is at or above the point (negative inside it); ``inf`` if the point is
        above every obstacle (or there are none). Accurate to well under a millimetre.
    """
    points = np.atleast_2d(np.asarray(points, dtype=float))
    result = np.full(points.shape[0], np.inf)
    models = tuple(models)
    if not models or not len(points):
        return result
    # Prune: the distance to an ellipse lies between |p - c| - a and |p - c| - b, so only the
    # obstacles whose lower bound is below a point's smallest upper bound can be its nearest.
    centres, major, minor, tops, floors = _geometry(models)
    for start in range(0, len(points), _CHUNK):
        chunk = points[start:start + _CHUNK]
        below = (chunk[:, 2][:, None] <= tops[None, :]) & (chunk[:, 2][:, None] >= floors[None, :])
        centre_distance = np.linalg.norm(chunk[:, None, :2] - centres[None, :, :], axis=2)
        upper = np.where(below, centre_distance - minor, np.inf).min(axis=1)
        candidate = below & (centre_distance - major[None, :] <= upper[:, None])
        part = result[start:start + _CHUNK]
        for k, model in enumerate(models):
            rows = np.flatnonzero(candidate[:, k])
            if len(rows):
                part[rows] = np.minimum(part[rows], _ellipse_distance(model, chunk[rows, :2]))
    return result


def min_clearance(models: tuple[ObstacleModel, ...], points: np.ndarray, first_guess: float = 1.0) -> float:
    """``clearance(models, points).min()``, found from the points near an obstacle only.

    A point farther than ``a + R`` from an ellipse's centre is more than ``R`` from the ellipse,
    so the points within ``a + R`` of each centre (a k-d tree query) hold every distance up to
    ``R``; if their smallest is <= ``R`` it is the minimum, otherwise ``R`` doubles. ``inf`` when
    every point is above every top (or there are none).
    """
    points = np.atleast_2d(np.asarray(points, dtype=float))
    models = tuple(models)
    if not models or not len(points):
        return math.inf
    _, major, _, tops, floors = _geometry(models)
    if not (points[:, 2].min() <= tops.max() and points[:, 2].max() >= floors.min()):
        return math.inf
    tree = cKDTree(points[:, :2])
    reach = float(first_guess)
    span = float(np.ptp(points[:, :2], axis=0).max()) + 2.0 * float(major.max()) + 1.0
    while True:
        best = math.inf
        for model, a in zip(models, major):
            rows = np.asarray(tree.query_ball_point(model.centre, a + reach), dtype=int)
            rows = rows[model.spans(points[rows, 2])] if len(rows) else rows
            if len(rows):
                best = min(best, float(_ellipse_distance(model, points[rows, :2]).min()))
        if best <= reach or reach > span:
            return best
        reach *= 2.0


def ellipse_outline(model: ObstacleModel, offset: float = 0.0, count: int = 181) -> np.ndarray:
    """Points (m, shape (count, 2)) of the fitted boundary moved ``offset`` m along its outward normal.

    The curve at a normal offset from an ellipse is not an ellipse; this gives it exactly (used
    for the uncertainty band of the plot: ``offset = +-sigma``).
    """
    phi = np.linspace(0.0, 2.0 * math.pi, count)
    a_, b_ = model.semi_axes
    local = np.column_stack([a_ * np.cos(phi), b_ * np.sin(phi)])
    normal = np.column_stack([b_ * np.cos(phi), a_ * np.sin(phi)])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    local = local + offset * normal
    c, s = math.cos(model.angle), math.sin(model.angle)
    rotation = np.array([[c, -s], [s, c]])
    return local @ rotation.T + model.ellipse_center
