"""Stability margins of the NLH∞ outer loop, as a controls engineer reads a design.

The H∞ synthesis (:mod:`flightops.control.hinf`) guarantees an L2 gain, not a margin. This module
breaks the linear loop of one axis at the robust term ``u`` (the acceleration command the outer
loop hands the inner loop) and measures it there:

* the **loop transfer** ``L(s) = -K(s) P(s)``: ``P`` from ``u`` to the measured ``[∫e, e, e_dot]``
  (the double integrator behind the inner-loop model the synthesis designed for: hold, attitude
  and rate loops, rotors), ``K`` the estimator of eq. 29 and its feedback (with the control-rate
  weight, ``u`` is the controller's own integrator state, so it belongs to ``K``). Closing ``L``
  with negative feedback gives the loop the simulator and the executor fly (without saturation);
  :func:`loop_at_input` checks it against the synthesis' own closed loop;
* **classical margins**: every gain crossover with its phase margin and delay margin (phase margin
  / crossover frequency: the largest extra latency the loop tolerates there), every phase
  crossover with its gain margin (a loop with an integrator has one below and one above: how
  much the gain may fall and rise);
* the **disk margin** (balanced, skew 0; Seiler, Packard and Gahinet 2020, "An introduction to
  disk margins"): ``alpha = 1 / max |S - T| / 2`` over frequency, with ``S = 1 / (1 + L)`` and
  ``T = L / (1 + L)``; the loop stays stable for simultaneous gain and phase changes within the
  disk, i.e. gains in ``[(2 - alpha)/(2 + alpha), (2 + alpha)/(2 - alpha)]`` and phases within
  ``±2 atan(alpha / 2)``;
* the closed-loop poles, and gamma against its optimum.

Frequencies are found on a log grid and refined by Brent's method on the exact response.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from flightops.control.hinf import HinfController

#: the frequency grid of the margins and plots, rad/s
FREQUENCIES = np.logspace(-3, 3, 6000)


@dataclass(frozen=True)
class LoopModel:
    """``T(s) = C (sI - A)^-1 B`` from the plant's input ``u`` to the controller's output; ``L = -T``."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray

    def response(self, w) -> np.ndarray:
        """L(jw) at frequencies ``w`` (rad/s)."""
        w = np.atleast_1d(np.asarray(w, dtype=float))
        n = self.A.shape[0]
        eye = np.eye(n)
        return np.array([-(self.C @ np.linalg.solve(1j * wk * eye - self.A, self.B))[0, 0] for wk in w])

    def closed(self, gain: float = 1.0) -> np.ndarray:
        """The closed loop's state matrix with ``gain`` inserted at the break (1: the loop flown)."""
        return self.A + gain * self.B @ self.C


def loop_at_input(c: HinfController) -> LoopModel:
    """The loop of one axis broken at the robust term ``u`` (see the module docstring)."""
    p = c.plant
    ak = c.estimator_matrix + p.B2 @ c.F
    if p.control_state is None:
        ap, bp, cp = p.A, p.B2, p.C2
        ac, bc, cc = ak, c.G, c.F
    else:
        k = p.control_state
        keep = [i for i in range(p.states) if i != k]
        ap = p.A[np.ix_(keep, keep)]
        bp = p.A[keep, k:k + 1]  # where u, a state of the weighted plant, drives the others
        cp = p.C2[:, keep]
        # controller: the estimate without u, and u itself (its own integral of u_dot = F x̂)
        ac = np.block([[ak[np.ix_(keep, keep)], ak[np.ix_(keep, [k])]], [c.F[:, keep], c.F[:, k:k + 1]]])
        bc = np.vstack([c.G[keep], np.zeros((1, c.G.shape[1]))])
        cc = np.zeros((1, len(keep) + 1))
        cc[0, -1] = 1.0
    n, m = ap.shape[0], ac.shape[0]
    A = np.block([[ap, np.zeros((n, m))], [bc @ cp, ac]])
    B = np.vstack([bp, np.zeros((m, 1))])
    C = np.hstack([np.zeros((1, n)), cc])
    return LoopModel(A, B, C)


@dataclass(frozen=True)
class Margins:
    """The margins of one loop (see the module docstring). Frequencies rad/s, gains dB, phases deg, delays s."""

    gain_crossovers: list  # [(w, phase margin deg, delay margin s)]
    phase_crossovers: list  # [(w, gain margin dB: how far |L| is below (+) or above (-) 1 there)]
    disk_alpha: float
    disk_gain_db: tuple
    disk_phase_deg: float
    disk_frequency: float
    stable: bool

    @property
    def phase_margin(self) -> float:
        return min((pm for _, pm, _ in self.gain_crossovers), default=math.inf)

    @property
    def delay_margin(self) -> float:
        return min((dm for _, _, dm in self.gain_crossovers), default=math.inf)

    @property
    def gain_margin_up(self) -> float:
        """dB the gain may rise before the loop is unstable (from the phase crossovers above |L| = 1)."""
        return min((g for _, g in self.phase_crossovers if g > 0), default=math.inf)

    @property
    def gain_margin_down(self) -> float:
        """dB the gain may fall (negative), from the phase crossovers where |L| > 1."""
        return max((g for _, g in self.phase_crossovers if g < 0), default=-math.inf)

    def as_dict(self) -> dict:
        return {"stable": self.stable,
                "gain_crossovers": [{"w_rad_s": w, "phase_margin_deg": pm, "delay_margin_s": dm}
                                    for w, pm, dm in self.gain_crossovers],
                "phase_crossovers": [{"w_rad_s": w, "gain_margin_db": g} for w, g in self.phase_crossovers],
                "phase_margin_deg": self.phase_margin, "delay_margin_s": self.delay_margin,
                "gain_margin_up_db": self.gain_margin_up, "gain_margin_down_db": self.gain_margin_down,
                "disk": {"alpha": self.disk_alpha, "gain_db": list(self.disk_gain_db), "phase_deg": self.disk_phase_deg,
                         "w_rad_s": self.disk_frequency}}


def _refine(f, w: np.ndarray, values: np.ndarray) -> list[float]:
    """The frequencies where ``values`` (f on the grid ``w``) change sign, refined by brentq on log w."""
    roots = []
    for i in np.flatnonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0):
        lo, hi = math.log(w[i]), math.log(w[i + 1])
        roots.append(math.exp(brentq(lambda x: f(math.exp(x)), lo, hi, xtol=1e-12)))
    return roots


def margins(loop: LoopModel, frequencies: np.ndarray = FREQUENCIES) -> Margins:
    """The classical and disk margins of ``loop`` (module docstring)."""
    w = np.asarray(frequencies, dtype=float)
    L = loop.response(w)
    stable = bool(np.all(np.linalg.eigvals(loop.closed()).real < 0))

    def magnitude(x):
        return abs(loop.response(x)[0]) - 1.0

    def imaginary_on_negative_axis(x):
        value = loop.response(x)[0]
        return value.imag

    crossovers = []
    for wc in _refine(magnitude, w, np.abs(L) - 1.0):
        phase = math.degrees(np.angle(loop.response(wc)[0]))  # (-180, 180]
        pm = 180.0 + phase if phase <= 0 else phase - 180.0
        pm = (pm + 180.0) % 360.0 - 180.0
        crossovers.append((wc, pm, math.radians(pm) / wc if pm > 0 else 0.0))
    phase_crossings = []
    for wp in _refine(imaginary_on_negative_axis, w, L.imag):
        value = loop.response(wp)[0]
        if value.real < 0:  # on the negative real axis: the -180 deg crossings
            phase_crossings.append((wp, -20.0 * math.log10(abs(value))))
    s_minus_t = np.abs((1.0 - L) / (1.0 + L)) / 2.0  # |S - T| / 2
    k = int(np.argmax(s_minus_t))
    alpha = 1.0 / float(s_minus_t[k])
    if alpha < 2.0:
        gain = (20.0 * math.log10((2.0 - alpha) / (2.0 + alpha)), 20.0 * math.log10((2.0 + alpha) / (2.0 - alpha)))
    else:
        gain = (-math.inf, math.inf)
    return Margins(gain_crossovers=crossovers, phase_crossovers=phase_crossings, disk_alpha=alpha,
                   disk_gain_db=gain, disk_phase_deg=math.degrees(2.0 * math.atan(alpha / 2.0)),
                   disk_frequency=float(w[k]), stable=stable)


def loop_plots_png(loop: LoopModel, result: Margins, title: str, dpi: int = 100) -> bytes:
    """Bode (magnitude, phase) and Nyquist plots of ``L`` with the margins marked, as PNG bytes."""
    import io

    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    w = FREQUENCIES
    L = loop.response(w)
    figure = Figure(figsize=(12, 5.5))
    FigureCanvasAgg(figure)
    grid = figure.add_gridspec(2, 2, width_ratios=[1.3, 1.0])
    mag, phase, nyq = figure.add_subplot(grid[0, 0]), figure.add_subplot(grid[1, 0]), figure.add_subplot(grid[:, 1])
    mag.semilogx(w, 20 * np.log10(np.abs(L)), color="tab:blue")
    mag.axhline(0.0, color="0.5", linewidth=0.8)
    mag.set_ylabel("|L| (dB)")
    unwrapped = np.degrees(np.unwrap(np.angle(L)))
    if result.gain_crossovers:  # whole turns off, so that the phase at the first crossover is in (-360, 0]
        at = unwrapped[min(np.searchsorted(w, result.gain_crossovers[0][0]), len(w) - 1)]
        unwrapped = unwrapped - 360.0 * math.ceil(at / 360.0)
    phase.semilogx(w, unwrapped, color="tab:blue")
    for k in range(-3, 2):
        phase.axhline(-180.0 + 360.0 * k, color="0.5", linewidth=0.8)
    phase.set_ylim(unwrapped.min() - 20, unwrapped.max() + 20)
    phase.set_ylabel("phase L (deg)")
    phase.set_xlabel("frequency (rad/s)")
    for wc, pm, dm in result.gain_crossovers:
        mag.axvline(wc, color="tab:green", linestyle="--", linewidth=0.8)
        phase.axvline(wc, color="tab:green", linestyle="--", linewidth=0.8)
        phase.annotate(f"PM {pm:.0f} deg\n(delay {1000 * dm:.0f} ms)", (wc, unwrapped[np.searchsorted(w, wc)]),
                       fontsize=8, color="tab:green")
    for wp, gm in result.phase_crossovers:
        mag.axvline(wp, color="tab:red", linestyle=":", linewidth=0.8)
        mag.annotate(f"GM {gm:+.1f} dB", (wp, -gm), fontsize=8, color="tab:red")
    nyq.plot(L.real, L.imag, color="tab:blue", label="L(jw), w > 0")
    nyq.plot(L.real, -L.imag, color="tab:blue", alpha=0.35, label="w < 0")
    nyq.plot([-1], [0], "x", color="black", markersize=8)
    phi = np.linspace(0, 2 * np.pi, 361)
    alpha = result.disk_alpha
    if alpha < 2.0:  # the balanced disk's exclusion region around -1 (the image of |f - 1| <= alpha/2 ...)
        lo, hi = -(2.0 + alpha) / (2.0 - alpha), -(2.0 - alpha) / (2.0 + alpha)
        centre, radius = 0.5 * (lo + hi), 0.5 * (hi - lo)
        nyq.plot(centre + radius * np.cos(phi), radius * np.sin(phi), "--", color="tab:red", linewidth=0.8,
                 label=f"disk margin: gain {result.disk_gain_db[0]:.1f}/+{result.disk_gain_db[1]:.1f} dB, "
                       f"phase ±{result.disk_phase_deg:.0f} deg")
    nyq.plot(np.cos(phi), np.sin(phi), ":", color="0.5", linewidth=0.8)
    nyq.set_xlim(-4, 2)
    nyq.set_ylim(-3, 3)
    nyq.set_aspect("equal")
    nyq.set_xlabel("Re L")
    nyq.set_ylabel("Im L")
    nyq.legend(fontsize=7, loc="lower right")
    nyq.set_title("Nyquist")
    mag.set_title("Bode, loop broken at the robust term u")
    figure.suptitle(title, fontsize=10)
    figure.tight_layout(rect=(0, 0, 1, 0.95))
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi, metadata={"Software": None})
    return buffer.getvalue()
