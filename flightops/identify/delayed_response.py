"""The response of a linear model to a sampled, held command that reaches it a little late.

Both fits need it: the attitude fit runs the profile's inner-loop model on the logged roll and
pitch commands, and the translational fit runs the rotors' lag on the logged thrust command. A
logged command ``u[n]`` (time ``n dt``) is held until the next one (the link's sample-and-hold)
and reaches the model ``delay`` seconds later. With ``delay = (k + f) dt`` (``k`` whole samples,
``0 <= f < 1``) the exact discrete model over one sample is the textbook delayed zero-order hold
(the modified z-transform; Franklin, Powell & Workman, *Digital Control of Dynamic Systems*,
sec. 4.3.4)::

    x[n+1] = Phi x[n] + Gamma_late u[n-k-1] + Gamma_now u[n-k]
    Phi = e^{A dt},  Gamma_now = int_0^{(1-f) dt} e^{A s} ds B,  Gamma_late = e^{A (1-f) dt} int_0^{f dt} e^{A s} ds B

so a delay that is not a whole number of samples is exact, not rounded; the fits need that (a
latency of 30 ms on a 10 ms grid is found to a millisecond).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm
from scipy.signal import fftconvolve


def _integral(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^{A h}, int_0^h e^{A s} ds B) from one matrix exponential of the augmented system."""
    k, m = A.shape[0], B.shape[1]
    block = np.zeros((k + m, k + m))
    block[:k, :k] = A
    block[:k, k:] = B
    e = expm(block * h)
    return e[:k, :k], e[:k, k:]


def _impulse(phi: np.ndarray, gamma: np.ndarray, C: np.ndarray, length: int) -> np.ndarray:
    """h[n] = C phi^(n-1) gamma for n = 1..length-1 (h[0] = 0): (length, p, m).

    The powers are built by doubling (phi^n gamma for n < 2^j from those for n < 2^(j-1)): a dozen
    matrix products instead of one per sample.
    """
    g = np.empty((max(length - 1, 1),) + gamma.shape)
    g[0] = gamma
    filled, power = 1, phi
    while filled < g.shape[0]:
        take = min(filled, g.shape[0] - filled)
        g[filled:filled + take] = np.matmul(power, g[:take])
        filled += take
        power = power @ power
    h = np.zeros((length, C.shape[0], gamma.shape[1]))
    h[1:] = np.matmul(C, g[:length - 1])
    return h


def delayed_response(A: np.ndarray, B: np.ndarray, C: np.ndarray, u: np.ndarray, dt: float,
                     delay: float) -> np.ndarray:
    """Output y[n] (at the sample times) of ``x' = A x + B u(t - delay)``, ``y = C x``, from rest.

    Parameters
    ----------
    A, B, C : the continuous model, (k, k), (k, m), (p, k); A stable.
    u : the held command, (N,) or (N, m), one value per sample of ``dt`` seconds (held until the next).
    dt : the sample period, s.
    delay : the pure delay before the command acts, s (>= 0).

    Returns
    -------
    (N,) or (N, p) the output at the sample times (y[n] is the state at n dt, before u[n] acts: no
    feed-through).

    Notes
    -----
    Computed as the convolution of the command with the model's impulse response (FFT), not as a
    recursion: a Python loop over the samples costs milliseconds per call and a fit makes hundreds,
    and a transfer-function filter (``ss2tf`` + ``lfilter``) loses the low digits of an
    eight-state model whose poles crowd near z = 1 (the fitted inertia then moved the output by
    noise). The impulse response is cut where the slowest mode has decayed to 1e-12 of its start.
    """
    u = np.asarray(u, dtype=float)
    single = u.ndim == 1
    u2 = u[:, None] if single else u
    n = u2.shape[0]
    if delay < 0:
        raise ValueError("delayed_response: the delay must be >= 0")
    whole = int(np.floor(delay / dt + 1e-9))
    frac = max(delay / dt - whole, 0.0)
    phi, gamma_now = _integral(A, B, (1.0 - frac) * dt)
    if frac > 0:
        phi_f, gamma_f = _integral(A, B, frac * dt)
        gamma_late = phi @ gamma_f
        phi = phi @ phi_f
    else:
        gamma_late = np.zeros_like(gamma_now)
    radius = float(np.max(np.abs(np.linalg.eigvals(phi))))
    if radius >= 1.0:
        raise ValueError("delayed_response: the model must be stable")
    length = min(n, int(np.ceil(np.log(1e-12) / np.log(radius))) + 2 if radius > 0 else 2)
    # x[n+1] = phi x[n] + gamma_now u[n - whole] + gamma_late u[n - whole - 1]
    h = np.zeros((min(n, length + whole + 1), C.shape[0], u2.shape[1]))
    now = _impulse(phi, gamma_now, C, length)
    h[whole:whole + length] += now[:h.shape[0] - whole]
    if frac > 0 and whole + 1 < h.shape[0]:
        late = _impulse(phi, gamma_late, C, length)
        h[whole + 1:whole + 1 + length] += late[:h.shape[0] - whole - 1]
    y = np.zeros((n, C.shape[0]))
    for i in range(C.shape[0]):
        for j in range(u2.shape[1]):
            if np.any(h[:, i, j]):
                y[:, i] += fftconvolve(u2[:, j], h[:, i, j])[:n]
    return y[:, 0] if single and C.shape[0] == 1 else y


def first_order_lag(time_constant: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of ``y' = (u - y) / time_constant`` (unit DC gain), time_constant s > 0."""
    return (np.array([[-1.0 / time_constant]]), np.array([[1.0 / time_constant]]), np.array([[1.0]]))
