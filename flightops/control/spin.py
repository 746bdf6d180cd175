"""A spinning vehicle as the outer loop sees it, and a compensator that makes it look still (not in the paper).

**Why.** When Table I's yaw torque d_eta exceeds the rotors' yaw authority (about 0.09-0.14 N·m
at hover for the paper vehicle, depending on its mass), the vehicle spins at the rate the
rotational drag allows, ``r = (|d_eta,z| - authority) / K_eta,z`` (1.5-6.5 rad/s for the 12 of 500
robustness samples, seed 0, that exceed it). The onboard attitude and rate loops work in the body
frame, so the world-frame tilt responds to the commanded tilt through the inner loop with every
body-fixed state turning at ``r``. Written for the horizontal force as the complex number
``a_x + j a_y`` (world ENU), the inner model of :mod:`flightops.control.inner_model` becomes::

    s_dot = (A + j r D) s + B a_cmd,   a = C s,   D = diag(0 hold, 0 tilt, 1 + k rate, 1 rate-integral, 1 torque)

with ``k = (J_zz - J_xx) / J_xx`` the gyroscopic coupling of the rigid body (``J w_dot = tau - w x J w``
seen from the world; k = 1 for the paper vehicle). The held command (a world-frame quaternion) and
the tilt of the body z axis do not turn (the world-frame rate of the body z axis is the body roll
and pitch rate turned by the heading; the yaw rate's share cancels). ``tests/test_spin.py`` checks
the compensator's identity, the linearised loops, and the flight of a spinning Table I vehicle.

**What it does to the loop** (paper vehicle, the paper_sil design, linearised): the inner loop's
8 rad/s poles split into a faster and a slower pair; at ``|r|`` = 6 rad/s the slow one is at
3.3 rad/s with damping 0.24, inside the outer loop's crossover (4 rad/s), and ``|G_r(4j)|`` = 2.6 at
-126° (1.08 at -45° still). The outer loop of eq. 28-29, designed for ``r = 0``, is unstable from
``|r|`` ~ 3 rad/s (least damping -0.25 at 6 rad/s): the 4 crashes of the robustness study (true
tilt 30-60° under commands of 15°, rotated 50-150° from them, then a fall). A heading lead (the
roll and pitch computed for the heading the vehicle will have, a pure rotation of the command)
is not enough: at 6 rad/s the best lead leaves a damping of 0.04, and none helps beyond 8 rad/s;
nor is a slower design (e_max 1 m: -0.07 at 6 rad/s).

**The compensator.** Between the outer loop's force and the attitude command, the horizontal force
is filtered by ``K_r(s) = G_0(s) / G_r(s)``, so the spinning vehicle delivers what the design
expects of a still one (``G_r K_r = G_0``). ``K_r`` is biproper (G_0 and G_r share B and C, so
their relative degree and high-frequency gain are equal) and stable (G_r's zeros, the rate
integrator's zero turned to ``-1.33 + j r`` 1/s, are in the left half-plane); the hold's pole, common
to both, is cancelled before realising it. The spin rate is the measured heading's rate,
low-passed (0.5 s); the inertia ratio is not known to the controller, so ``K_r`` is made for
``k`` = :data:`GYROSCOPIC_DESIGN` = 2, the robust choice over Table I's ±30 % on each of J_xx and J_zz
(k from 0.08 to 2.7): linearised, the least damping over that range is 0.13 at 3 rad/s, 0.07 at 4 and
at 6 rad/s 0.015 (k = 0.08) to 0.15 (k = 1), and -0.02 at the corner k = 2.7 (J_xx -30 %, J_zz +30 %);
made for the nominal k = 1 it would be 0.01, -0.07 and -0.19. Only the command changes: the estimator and the anti-windup of
:class:`~flightops.control.nlhinf.NLHinfBatch` keep the outer loop's own (nominal) force, so a
vehicle that does not spin flies exactly as before.

The filter is discretised exactly (zero-order hold) at the loop rate on a grid of spin rates
(:data:`RATE_STEP`), up to :data:`RATE_LIMIT`, where it stays for faster spins. The paper vehicle's
attitude loop is itself unstable in the spinning frame from 11 rad/s (k = 1; 8.5 rad/s at k = 2,
15.5 at k = 0.1): no outer-loop filter of the command makes a vehicle that spins so fast fly as a
still one. No robustness sample (seed 0) spins faster than 6.5 rad/s at hover.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import eigvals, expm
from threadpoolctl import threadpool_limits

from flightops.control.inner_model import InnerModel

#: The inertia ratio k = (J_zz - J_xx) / J_xx the compensator is made for (module docstring).
GYROSCOPIC_DESIGN = 2.0
#: Spin rates (rad/s) are taken on this grid (one discretised filter per point).
RATE_STEP = 0.05
#: The largest spin rate (rad/s) compensated; faster spins use this one.
RATE_LIMIT = 12.0
#: Grid points on each side of r = 0: point ``key`` (-KEYS..KEYS) is the spin rate ``key * RATE_STEP``.
KEYS = int(round(RATE_LIMIT / RATE_STEP))
#: How each named inner-model state turns with the body (multiples of r; "w" adds k).
_BODY_FIXED = {"hold": 0.0, "theta": 0.0, "w": 1.0, "att_int": 1.0, "I": 1.0, "tau": 1.0}


def rotating_model(model: InnerModel, spin_rate: float, gyroscopic: float) -> np.ndarray:
    """The complex A (k, k) of the horizontal inner ``model`` seen from the world with the body spinning at
    ``spin_rate`` (rad/s): ``A + j r D`` (module docstring); ``gyroscopic`` is k = (J_zz - J_xx) / J_xx."""
    a = np.array(model.A, dtype=complex)
    for i, name in enumerate(model.names):
        turn = _BODY_FIXED[name] + (gyroscopic if name == "w" else 0.0)
        a[i, i] += 1j * spin_rate * turn
    return a


def _zeros(a: np.ndarray, model: InnerModel) -> np.ndarray:
    """The transmission zeros of (a, B, C): the finite generalised eigenvalues of the Rosenbrock pencil."""
    n = a.shape[0]
    pencil = np.block([[a, model.B.astype(complex)], [model.C.astype(complex), np.zeros((1, 1), complex)]])
    e = np.zeros((n + 1, n + 1))
    e[:n, :n] = np.eye(n)
    w = eigvals(pencil, e)
    return w[np.isfinite(w)]


def _cancel(a: np.ndarray, b: np.ndarray, tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Roots ``a`` and ``b`` without the pairs they share (to ``tol`` relative)."""
    a, b = list(a), list(b)
    for x in list(a):
        match = [i for i, y in enumerate(b) if abs(x - y) <= tol * max(1.0, abs(x))]
        if match:
            a.remove(x)
            b.pop(match[0])
    return np.array(a, dtype=complex), np.array(b, dtype=complex)


def compensator(model: InnerModel, spin_rate: float, gyroscopic: float = GYROSCOPIC_DESIGN):
    """``K_r = G_0 / G_r`` as a complex state space (A, B, C, D): (n, n), (n,), (n,), scalar.

    The poles of K_r are G_0's poles and G_r's zeros, its zeros G_r's poles and G_0's zeros; common
    roots (the hold's pole) cancelled; controllable canonical form (D = 1: equal high-frequency gains).
    """
    a0 = np.array(model.A, dtype=complex)
    ar = rotating_model(model, spin_rate, gyroscopic)
    top = np.concatenate([_zeros(a0, model), np.linalg.eigvals(ar)])
    bottom = np.concatenate([np.linalg.eigvals(a0), _zeros(ar, model)])
    top, bottom = _cancel(top, bottom)
    num, den = np.atleast_1d(np.poly(top)), np.atleast_1d(np.poly(bottom))  # all cancelled (r = 0): K_r = 1
    num, den = num / den[0], den / den[0]
    n = len(den) - 1
    a = np.zeros((n, n), dtype=complex)
    b = np.zeros(n, dtype=complex)
    if n:
        a[0, :] = -den[1:]
        a[1:, :-1] = np.eye(n - 1)
        b[0] = 1.0
    c = num[1:] - num[0] * den[1:]
    return a, b, c, complex(num[0])


def discretise(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold (Phi, Gamma) of ``x_dot = a x + b u`` over ``dt``."""
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1), dtype=complex)
    m[:n, :n] = a
    m[:n, n] = b
    e = expm(m * dt)
    return e[:n, :n], e[:n, n]


#: the filters built so far, shared by every compensator of this process: (model, dt, k, key, order) ->
#: (Phi, Gamma, C, D, steady); a memo of a pure function (each costs milliseconds of scipy, and every
#: batch of a Monte Carlo study would otherwise build the same few hundred again)
_BUILT: dict[tuple, tuple] = {}


def _grid_filter(model: InnerModel, dt: float, gyroscopic: float, key: int, order: int) -> tuple:
    """The discretised K_r of grid point ``key`` padded to ``order`` states (see :meth:`SpinCompensator.filter`)."""
    memo = (model.A.tobytes(), model.B.tobytes(), model.C.tobytes(), model.A.shape, model.names, float(dt),
            float(gyroscopic), int(key), int(order))
    if memo in _BUILT:
        return _BUILT[memo]
    a, b, c, d = compensator(model, key * RATE_STEP, gyroscopic)
    m = a.shape[0]
    phi, gamma = discretise(a, b, dt)
    steady = np.linalg.solve(np.eye(m) - phi, gamma) if m else gamma  # state of a held unit input
    padded = [np.zeros((order, order), dtype=complex)] + [np.zeros(order, dtype=complex) for _ in range(3)]
    padded[0][:m, :m] = phi
    for out, part in zip(padded[1:], (gamma, c, steady)):
        out[:m] = part
    for array in padded:
        array.setflags(write=False)  # shared
    if len(_BUILT) > 100_000:  # a bound, never met by a study (481 points per design and rate)
        _BUILT.clear()
    _BUILT[memo] = built = (padded[0], padded[1], padded[2], d, padded[3])
    return built


class SpinCompensator:
    """``K_r`` for N vehicles at one loop period, tabulated on the spin-rate grid.

    ``step(rows, spin_rate, force)``: the compensated horizontal force (complex, (len(rows),)) of the
    vehicles ``rows``; a vehicle entering compensation starts with its filter at the steady state of
    its input (K_r has DC gain 1: no jump). ``reset(mask)`` stops it for the vehicles in ``mask``.

    ``grid``: the filters built so far as arrays over the grid's 2 KEYS + 1 points, index ``key + KEYS``
    (phi (K, order, order), gamma, c, steady (K, order), d (K,) complex, have (K,) bool), for the
    compiled loop (:mod:`flightops.control.fast_nlhinf`), which asks :meth:`build` for those it lacks.
    """

    def __init__(self, model: InnerModel, n: int, dt: float, gyroscopic: float = GYROSCOPIC_DESIGN):
        self.model = model
        self.dt = float(dt)
        self.gyroscopic = float(gyroscopic)
        self.n = n
        self._table: dict[int, tuple] = {}
        order = compensator(model, RATE_STEP, gyroscopic)[0].shape[0]
        self.state = np.zeros((n, order), dtype=complex)
        self.active = np.zeros(n, dtype=bool)
        size = 2 * KEYS + 1
        self.grid = (np.zeros((size, order, order), dtype=complex), np.zeros((size, order), dtype=complex),
                     np.zeros((size, order), dtype=complex), np.zeros(size, dtype=complex),
                     np.zeros((size, order), dtype=complex), np.zeros(size, dtype=bool))

    def build(self, indices) -> None:
        """Build the filters of the grid points ``indices`` (``key + KEYS``, as ``grid`` indexes them), on one
        BLAS thread (6 x 6 matrices: more threads only wait for each other, 5 s instead of 0.9 s for all
        481 on a loaded 2-core machine; the numbers are the same)."""
        with threadpool_limits(limits=1):
            for index in np.unique(np.asarray(indices, dtype=int)):
                self.filter((int(index) - KEYS) * RATE_STEP)

    def filter(self, spin_rate: float) -> tuple:
        """(Phi, Gamma, C, D, steady) of the grid point nearest ``spin_rate`` (clipped to RATE_LIMIT).

        Every grid point has the state size of the first: where more roots cancel (at r = 0 all of
        them: K_0 = 1), the filter is padded with states that stay at zero and are not read.
        """
        key = int(round(float(np.clip(spin_rate, -RATE_LIMIT, RATE_LIMIT)) / RATE_STEP))
        if key not in self._table:
            self._table[key] = built = _grid_filter(self.model, self.dt, self.gyroscopic, key, self.state.shape[1])
            for table, part in zip(self.grid, built):  # phi, gamma, c, d, steady
                table[key + KEYS] = part
            self.grid[-1][key + KEYS] = True
        return self._table[key]

    def reset(self, mask: np.ndarray) -> None:
        self.active[mask] = False
        self.state[mask] = 0.0

    def step(self, rows: np.ndarray, spin_rate: np.ndarray, force: np.ndarray) -> np.ndarray:
        """One period for the vehicles ``rows``: output ``C x + D f`` then ``x <- Phi x + Gamma f``."""
        out = np.empty(len(rows), dtype=complex)
        for j, i in enumerate(rows):  # one vehicle at a time: its numbers never depend on the batch
            phi, gamma, c, d, steady = self.filter(spin_rate[i])
            f = complex(force[j])
            if not self.active[i]:
                self.state[i] = steady * f
                self.active[i] = True
            x = self.state[i]
            out[j] = (c * x).sum() + d * f
            self.state[i] = phi @ x + gamma * f
        return out
