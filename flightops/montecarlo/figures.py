"""PNG figures of each study, drawn like the paper's (Figs. 3-9, 13).

Matplotlib's object API (``Figure`` + the Agg canvas), never pyplot: no global figure state, no
display needed. Each function returns ``{file name: PNG bytes}``.
"""

from __future__ import annotations

import io
import math

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from scipy import stats

from flightops.montecarlo.summaries import PAPER_GENERATIONS, PAPER_TILT_DEG, ga_histories, padded_histories

BLUE, RED, GREY, GREEN = "#1f5fa8", "#c0392b", "#7f8c8d", "#2e8b57"


def _png(fig: Figure) -> bytes:
    FigureCanvasAgg(fig)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120, bbox_inches="tight")
    return buffer.getvalue()


def _figure(rows: int = 1, cols: int = 1, size=(6.4, 4.2)):
    fig = Figure(figsize=size)
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.flat:
        ax.grid(True, alpha=0.35)
    return fig, axes


def _numbers(rows, key):
    return np.array([r[key] for r in rows if isinstance(r.get(key), (int, float)) and not isinstance(r.get(key), bool)
                     and math.isfinite(r[key])], dtype=float)


def _pdf(ax, values: np.ndarray, label: str, colour: str = BLUE, unit: str = "") -> None:
    """A probability density: histogram normalised to area 1 and the normal of the same mean and std."""
    if values.size == 0:
        ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center")
        return
    bins = max(5, min(40, int(np.sqrt(values.size)) + 1))
    low, high = float(values.min()), float(values.max())
    label_mc = "Monte Carlo"
    q1, q3 = np.percentile(values, [25, 75])
    top = float(q3 + 3.0 * (q3 - q1))  # Tukey's far-out fence
    if values.size >= 20 and high > top > low:  # a long tail: show the bulk, say what is cut
        high = top
        label_mc += f" ({int(np.sum(values > top))} beyond {top:.3g} not shown)"
    ax.hist(values, bins=bins, range=(low, high), density=True, color=colour, alpha=0.55, edgecolor="white",
            label=label_mc)
    shown = values[values <= high]
    if shown.size > 1 and shown.std() > 0:
        x = np.linspace(low, high, 200)
        ax.plot(x, stats.norm.pdf(x, shown.mean(), shown.std(ddof=1)), color="k", lw=1.2,
                label="normal fit" + (" (shown values)" if shown.size < values.size else ""))
    ax.set_xlabel(f"{label}{f' ({unit})' if unit else ''}")
    ax.set_ylabel("probability density")
    ax.legend(fontsize=8)


def risk_figures(rows: list[dict], summary: dict) -> dict[str, bytes]:
    """Fig. 3: collision probability against the distance from the obstacles."""
    fig, axes = _figure(2, 1, (6.4, 6.0))
    ax, count_ax = axes[0, 0], axes[1, 0]
    bins = [b for b in summary["bins"] if b["n"]]
    centres = np.array([(b["low"] + b["high"]) / 2 for b in bins])
    rate = np.array([b["rate"] for b in bins])
    low = np.maximum(0.0, rate - np.array([b["ci_low"] for b in bins]))
    high = np.maximum(0.0, np.array([b["ci_high"] for b in bins]) - rate)
    ax.errorbar(centres, rate, yerr=[low, high], fmt="o", color=BLUE, capsize=3, label="observed (95 % Wilson)")
    model = [(c, b["model"]) for c, b in zip(centres, bins) if b.get("model") is not None]
    lam = summary["lambda"]["estimate"]
    if model and lam is not None and math.isfinite(lam):
        mc, mp = zip(*model)
        ax.plot(mc, mp, "-", color=RED, label=f"fitted P = λ/(−f), λ = {lam:.3g}")
    ax.axvline(0.0, color=GREY, lw=0.8)
    ax.set_ylabel("collision probability")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title("Collision conditional probability in random paths (Fig. 3)")
    ax.legend(fontsize=8)
    width = bins[0]["high"] - bins[0]["low"] if bins else 0.1
    count_ax.bar(centres, [b["n"] for b in bins], width=0.9 * width, color=GREY, label="passes")
    count_ax.bar(centres, [b["collisions"] for b in bins], width=0.9 * width, color=RED, label="collided")
    count_ax.set_xlabel("distance of the desired path from the fitted obstacle boundary (m)")
    count_ax.set_ylabel("passes")
    count_ax.legend(fontsize=8)
    return {"fig3_collision_probability.png": _png(fig)}


def robustness_figures(rows: list[dict], summary: dict) -> dict[str, bytes]:
    """Figs. 4-7 and the peak desired roll and pitch (Fig. 13's bound)."""
    flown = [r for r in rows if r.get("flown") is True and r.get("crashed") is False]
    crashed = sum(1 for r in rows if r.get("crashed") is True)
    note = f" ({len(flown)} flights; {crashed} crashed, left out)" if crashed else f" ({len(flown)} flights)"
    out = {}
    fig, axes = _figure()
    ax = axes[0, 0]
    padded = padded_histories(ga_histories(rows))
    if padded.size:
        g = np.arange(1, padded.shape[1] + 1)
        ax.fill_between(g, padded.min(axis=0), padded.max(axis=0), color=BLUE, alpha=0.15, label="variation bound")
        ax.fill_between(g, np.percentile(padded, 5, axis=0), np.percentile(padded, 95, axis=0), color=BLUE,
                        alpha=0.3, label="5-95 %")
        ax.plot(g, padded.mean(axis=0), color=BLUE, lw=1.8, label="average")
        ax.axvline(PAPER_GENERATIONS, color=RED, ls="--", lw=1, label="250 generations (paper)")
    ax.set_xlabel("generation")
    ax.set_ylabel("best tour cost (m)")
    ax.set_title("Genetic optimisation, all samples (Fig. 4)")
    ax.legend(fontsize=8)
    out["fig4_ga_cost.png"] = _png(fig)

    fig, axes = _figure(2, 1, (6.4, 6.0))
    _pdf(axes[0, 0], _numbers(rows, "plan_distance_m"), "total travelling distance", BLUE, "m")
    _pdf(axes[1, 0], _numbers(rows, "plan_duration_s"), "total time", GREEN, "s")
    axes[0, 0].set_title("Distance and time of the plans (Fig. 5)")
    out["fig5_distance_time.png"] = _png(fig)

    fig, axes = _figure(1, 2, (9.0, 3.8))
    _pdf(axes[0, 0], _numbers(flown, "ise_x"), "ISE x", BLUE, "m²·s")
    _pdf(axes[0, 1], _numbers(flown, "ise_y"), "ISE y", GREEN, "m²·s")
    fig.suptitle("Tracking error ISE in X and Y (Fig. 6)" + note)
    out["fig6_ise.png"] = _png(fig)

    fig, axes = _figure(1, 3, (12.0, 3.8))
    for ax, key, colour in zip(axes[0], ("iadu_force_x", "iadu_force_y", "iadu_force_z"), (BLUE, GREEN, RED)):
        _pdf(ax, _numbers(flown, key), f"IADU of the force, {key[-1]}", colour, "N")
    fig.suptitle("Control effort IADU (Fig. 7)" + note)
    out["fig7_iadu.png"] = _png(fig)

    fig, axes = _figure(2, 2, (9.0, 7.0))
    for row, (prefix, what) in enumerate((("peak", "desired"), ("peak_true", "flown"))):
        for ax, axis, colour in zip(axes[row], ("roll", "pitch"), (BLUE, GREEN)):
            _pdf(ax, _numbers(flown, f"{prefix}_{axis}_deg"), f"peak {what} {axis}", colour, "deg")
            ax.axvline(PAPER_TILT_DEG, color=RED, ls="--", lw=1)
    fig.suptitle("Peak roll and pitch per flight, desired and flown (the ±15° of Fig. 13)" + note)
    out["fig13_peak_attitude.png"] = _png(fig)
    return out


def success_figures(rows: list[dict], summary: dict) -> dict[str, bytes]:
    """Fig. 8: success and failure per set."""
    labels = list(summary["sets"])
    fig, axes = _figure(2, 1, size=(max(6.4, 1.1 * len(labels) + 2), 7.5))
    ax = axes[0, 0]
    x = np.arange(len(labels))
    success = np.array([100 * (summary["sets"][s]["success"]["rate"] or 0.0) for s in labels])
    low = np.maximum(0.0, success - np.array([100 * (summary["sets"][s]["success"]["ci_low"] or 0.0) for s in labels]))
    high = np.maximum(0.0, np.array([100 * (summary["sets"][s]["success"]["ci_high"] or 0.0) for s in labels])
                      - success)
    ax.bar(x, success, color=GREEN, label="success")
    ax.bar(x, 100 - success, bottom=success, color=RED, alpha=0.7, label="failure")
    ax.errorbar(x, success, yerr=[low, high], fmt="none", ecolor="k", capsize=4)
    for xi, s in zip(x, success):
        ax.text(xi, s / 2 if s >= 10 else s + 4, f"{s:.0f}%", ha="center", va="center",
                color="white" if s >= 10 else "k", fontsize=9)
    names = [s.replace("@", "\nP_adm=") for s in labels]
    ax.set_xticks(x, names, fontsize=8)
    ax.set_ylabel("runs (%)")
    ax.set_ylim(0, 100)
    ax.set_title("Success (no collision, every target reached) per planner (Fig. 8)")
    ax.legend(fontsize=8, loc="upper right")
    free_ax = axes[1, 0]
    free = [summary["sets"][s].get("collision_free") or {} for s in labels]
    rate = np.array([100 * (f.get("rate") or 0.0) for f in free])
    err_low = np.maximum(0.0, rate - np.array([100 * (f.get("ci_low") or 0.0) for f in free]))
    err_high = np.maximum(0.0, np.array([100 * (f.get("ci_high") or 0.0) for f in free]) - rate)
    free_ax.bar(x, rate, color=BLUE)
    free_ax.errorbar(x, rate, yerr=[err_low, err_high], fmt="none", ecolor="k", capsize=4)
    free_ax.set_xticks(x, names, fontsize=8)
    free_ax.set_ylabel("collision-free flights (%)")
    free_ax.set_ylim(0, 100)
    return {"fig8_success.png": _png(fig)}


def _sets_box(ax, rows, labels, key, ylabel):
    data = [_numbers([r for r in rows if r["set"] == s and r.get("flown") is True], key) for s in labels]
    ax.boxplot([d if d.size else np.array([np.nan]) for d in data], tick_labels=labels, showmeans=True)
    ax.set_ylabel(ylabel)


def coverage_figures(rows: list[dict], summary: dict) -> dict[str, bytes]:
    """Fig. 9: coverage efficiency per planner."""
    labels = list(summary["sets"])
    fig, axes = _figure()
    ax = axes[0, 0]
    _sets_box(ax, rows, labels, "coverage_efficiency", "coverage efficiency")
    means = [summary["sets"][s]["figures"]["coverage_efficiency"]["mean"] for s in labels]
    for i, m in enumerate(means, start=1):
        if m is not None:
            ax.text(i + 0.25, m, f"{m:.3f}", fontsize=8, va="center")
    ax.set_title("Coverage efficiency (Fig. 9)")
    return {"fig9_coverage.png": _png(fig)}


def controllers_figures(rows: list[dict], summary: dict) -> dict[str, bytes]:
    """NLH∞ against the PID baseline over the same samples."""
    labels = list(summary["sets"])
    fig, axes = _figure(2, 2, (9.0, 7.0))
    for ax, (key, ylabel) in zip(axes.flat, (("ise_x", "ISE x (m²·s)"), ("ise_y", "ISE y (m²·s)"),
                                             ("iadu_force", "IADU of the force (N)"),
                                             ("peak_tilt_deg", "peak tilt (deg)"))):
        _sets_box(ax, rows, labels, key, ylabel)
    fig.suptitle("NLH∞ against the PID baseline, same samples")
    return {"controllers.png": _png(fig)}


def latency_figures(rows: list[dict], summary: dict) -> dict[str, bytes]:
    """Tracking error, peak tilt and success against the position source's latency, same vehicles."""
    labels = list(summary["sets"])
    fig, axes = _figure(1, 3, (13.0, 4.0))
    _sets_box(axes[0, 0], rows, labels, "rms_error_m", "RMS tracking error (m, log)")
    axes[0, 0].set_yscale("log")  # the runs that diverge are metres off, the others centimetres
    _sets_box(axes[0, 1], rows, labels, "peak_tilt_deg", "peak commanded tilt (deg)")
    ax = axes[0, 2]
    rates = [summary["sets"][s]["success"] for s in labels]
    rate = [100 * (r["rate"] or 0.0) for r in rates]
    low = [100 * (r["ci_low"] or 0.0) for r in rates]
    high = [100 * (r["ci_high"] or 0.0) for r in rates]
    ax.errorbar(range(len(labels)), rate, yerr=[[m - lo for m, lo in zip(rate, low)], [hi - m for m, hi in zip(rate, high)]],
                fmt="o-", capsize=3)
    ax.set_xticks(range(len(labels)), labels)
    ax.set_ylabel("success (%, 95 % CI)")
    for a in axes.flat:
        a.tick_params(axis="x", labelrotation=30)
    fig.suptitle("Latency the design did not expect (NLH∞ designed for the profile's own), same samples")
    return {"latency.png": _png(fig)}


def figures(name: str, rows: list[dict], summary: dict) -> dict[str, bytes]:
    """The figures of study ``name``."""
    return {"risk": risk_figures, "robustness": robustness_figures, "success": success_figures,
            "coverage": coverage_figures, "controllers": controllers_figures,
            "latency": latency_figures}[name](rows, summary)
