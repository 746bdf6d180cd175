"""The statistics of each study from its rows: JSON-ready dicts with confidence intervals.

Means carry a Student-t interval (:func:`~flightops.montecarlo.runner.mean_ci`), rates a Wilson
score interval (:func:`~flightops.montecarlo.runner.proportion_ci`). Sets compared over the same
samples (common random numbers) are compared *paired*: success rates by McNemar's exact test on
the discordant samples (``scipy.stats.binomtest``), continuous figures by the Wilcoxon
signed-rank test (``scipy.stats.wilcoxon``).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from flightops.montecarlo import collision_model as cm
from flightops.montecarlo.missions import MissionStudy
from flightops.montecarlo.runner import mean_ci, proportion_ci

#: the generation budget the paper's GA converges in (Fig. 4)
PAPER_GENERATIONS = 250
#: the paper's bound on the desired roll and pitch (Fig. 13), degrees
PAPER_TILT_DEG = 15.0
#: Fig. 3's distance bins, m
DISTANCE_BIN = 0.1


def ga_histories(rows: list[dict]) -> list[np.ndarray]:
    """The GA's best cost per generation (m) of each planned run."""
    out = []
    for r in rows:
        text = r.get("ga_history")
        if isinstance(text, str) and text.strip():
            out.append(np.array([float(v) for v in text.split()]))
        elif isinstance(text, (int, float)) and not isinstance(text, bool):
            out.append(np.array([float(text)]))
    return out


def convergence_generation(history: np.ndarray) -> int:
    """The first generation (1-based) whose best cost equals the GA's final best."""
    h = np.asarray(history, dtype=float)
    return int(np.flatnonzero(h <= h[-1])[0]) + 1


def padded_histories(histories: list[np.ndarray]) -> np.ndarray:
    """Histories (runs, generations) padded with each run's last cost (a GA that stopped has converged)."""
    if not histories:
        return np.zeros((0, 0))
    g = max(len(h) for h in histories)
    return np.array([np.concatenate([h, np.full(g - len(h), h[-1])]) for h in histories])


def _values(rows, key):
    return [r[key] for r in rows if isinstance(r.get(key), (int, float)) and not isinstance(r.get(key), bool)]


def _count(rows, key):
    return sum(1 for r in rows if r.get(key) is True)


def _rate(rows, key, among=None):
    pool = [r for r in rows if among is None or r.get(among) is True]
    return proportion_ci(_count(pool, key), len(pool))


def _cv(ci: dict) -> float | None:
    return ci["std"] / ci["mean"] if ci.get("n", 0) > 1 and ci["mean"] else None


FLIGHT_FIGURES = ("plan_distance_m", "plan_duration_s", "distance_m", "flight_time_s", "ise_x", "ise_y", "ise_z",
                  "iadu_force_x", "iadu_force_y", "iadu_force_z", "iadu_force", "iadu_roll", "iadu_pitch",
                  "iadu_thrust", "rms_error_m", "max_error_m", "peak_tilt_deg", "peak_roll_deg", "peak_pitch_deg",
                  "peak_true_roll_deg", "peak_true_pitch_deg",
                  "targets_reached", "coverage_efficiency", "ga_generations", "ga_cost_m", "targets")


def set_summary(rows: list[dict]) -> dict:
    """The figures of one set of plan-and-fly runs."""
    flown = [r for r in rows if r.get("flown") is True]
    out = {
        "runs": len(rows), "planned": _count(rows, "planned"), "flown": len(flown),
        "success": _rate(rows, "success"),
        "collided": proportion_ci(_count(flown, "collided"), len(rows)),
        "crashed": proportion_ci(_count(flown, "crashed"), len(rows)),
        "targets_missed": proportion_ci(sum(1 for r in flown if r.get("all_reached") is False), len(rows)),
        "planning_failed": proportion_ci(len(rows) - _count(rows, "planned"), len(rows)),
        "figures": {k: mean_ci(_values(flown if k not in ("plan_distance_m", "plan_duration_s", "ga_generations",
                                                             "ga_cost_m", "targets") else rows, k))
                    for k in FLIGHT_FIGURES},
    }
    # A crashed flight's ISE and IADU measure the crash (the vehicle on the ground, the setpoints
    # moving on), not the tracking: the distributions of Figs. 6, 7 and 13 leave them out.
    intact = [r for r in flown if r.get("crashed") is False]
    out["figures_without_crashes"] = {k: mean_ci(_values(intact, k)) for k in FLIGHT_FIGURES
                                      if k not in ("plan_distance_m", "plan_duration_s", "ga_generations",
                                                   "ga_cost_m", "targets")}
    tilt_ok = [r for r in intact if max(r["peak_roll_deg"], r["peak_pitch_deg"]) <= PAPER_TILT_DEG]
    out["within_15_deg"] = proportion_ci(len(tilt_ok), len(intact))
    # The commands are clipped at 15 deg by the controller's own envelope, so their share counts how
    # often the envelope release fired; the attitude flown is what Fig. 13 bounds on a vehicle.
    flown_ok = [r for r in intact if "peak_true_roll_deg" in r
                and max(r["peak_true_roll_deg"], r["peak_true_pitch_deg"]) <= PAPER_TILT_DEG]
    out["within_15_deg_flown"] = proportion_ci(len(flown_ok), len(intact))
    errors = sorted({str(r["plan_error"]) for r in rows if r.get("planned") is False})
    if errors:
        out["plan_errors"] = errors[:5]
    return out


def _by_set(rows: list[dict], context: MissionStudy) -> dict[str, list[dict]]:
    groups = {s.label: [] for s in context.sets}
    for r in rows:
        groups.setdefault(str(r["set"]), []).append(r)
    return groups


def collision_free(row: dict) -> bool:
    """Flown without touching a true obstacle."""
    return row.get("flown") is True and row.get("collided") is False


def paired_success(rows_a: list[dict], rows_b: list[dict], outcome=None) -> dict:
    """Set A against set B on the same samples: rate difference and McNemar's exact p-value.

    ``outcome(row) -> bool`` (default: the row's ``success``).
    """
    outcome = outcome or (lambda row: row.get("success") is True)
    a = {r["sample"]: bool(outcome(r)) for r in rows_a}
    b = {r["sample"]: bool(outcome(r)) for r in rows_b}
    common = sorted(set(a) & set(b))
    only_a = sum(1 for j in common if a[j] and not b[j])
    only_b = sum(1 for j in common if b[j] and not a[j])
    n = len(common)
    diff = (only_a - only_b) / n if n else None
    discordant = only_a + only_b
    p = float(stats.binomtest(only_a, discordant, 0.5).pvalue) if discordant else 1.0
    return {"samples": n, "difference": diff, "a_only": only_a, "b_only": only_b, "mcnemar_p": p}


def paired_figure(rows_a: list[dict], rows_b: list[dict], key: str) -> dict:
    """Set A against set B on the same samples for one figure: median of A - B and the Wilcoxon p-value.

    Only samples flown in both sets without a crash count (a crash's figures measure the crash).
    """
    a = {r["sample"]: r.get(key) for r in rows_a if r.get("flown") is True and r.get("crashed") is False}
    b = {r["sample"]: r.get(key) for r in rows_b if r.get("flown") is True and r.get("crashed") is False}
    common = [j for j in sorted(set(a) & set(b)) if all(isinstance(v, (int, float)) and math.isfinite(v)
                                                        for v in (a[j], b[j]))]
    if not common:
        return {"samples": 0}
    d = np.array([a[j] - b[j] for j in common], dtype=float)
    ratio = [a[j] / b[j] for j in common if b[j]]
    p = float(stats.wilcoxon(d).pvalue) if len(common) > 1 and np.any(d != 0) else 1.0
    return {"samples": len(common), "median_difference": float(np.median(d)),
            "median_ratio": float(np.median(ratio)) if ratio else None, "wilcoxon_p": p}


def summarize_missions(name: str, rows: list[dict], context: MissionStudy) -> dict:
    """Robustness, success, coverage and controllers studies."""
    groups = _by_set(rows, context)
    summary = {"study": name, "mission": context.spec.name, "runs": len(rows),
               "sets": {label: set_summary(group) for label, group in groups.items()}}
    if name == "robustness":
        group = groups[context.sets[0].label]
        histories = ga_histories(group)
        conv = [convergence_generation(h) for h in histories]
        padded = padded_histories(histories)
        summary["ga"] = {
            "convergence_generation": mean_ci(conv),
            "converged_by_250": proportion_ci(sum(1 for c in conv if c <= PAPER_GENERATIONS), len(conv)),
            "final_cost_m": mean_ci([float(h[-1]) for h in histories]),
            "cost_spread_at_end": (float(padded[:, -1].std(ddof=1) / padded[:, -1].mean())
                                   if len(histories) > 1 else None),
        }
        s = summary["sets"][context.sets[0].label]
        summary["spread"] = {k: _cv(s["figures"][k]) for k in ("plan_distance_m", "plan_duration_s")}
        summary["spread"].update({k: _cv(s["figures_without_crashes"][k]) for k in ("distance_m", "ise_x", "ise_y",
                                                                                   "iadu_force")})
    if name == "success":
        base = groups.get("plain-prm", [])
        comparisons, no_collision = {}, {}
        for s in context.sets:
            if s.label == "plain-prm":
                continue
            pairs = [("plain-prm", base)]
            if s.planner == "risk-aware":
                paper = f"paper@{s.allowable_risk:g}"
                pairs.append((paper, groups.get(paper, [])))
            for other, rows_b in pairs:
                comparisons[f"{s.label} vs {other}"] = paired_success(groups[s.label], rows_b)
                no_collision[f"{s.label} vs {other}"] = paired_success(groups[s.label], rows_b, collision_free)
        summary["comparisons"] = comparisons
        summary["comparisons_collision_free"] = no_collision
        for label, group in groups.items():
            summary["sets"][label]["collision_free"] = proportion_ci(sum(collision_free(r) for r in group), len(group))
    if name == "coverage":
        prop = groups.get("proposed", [])
        summary["comparisons"] = {
            "proposed vs ideal": paired_figure(prop, groups.get("ideal", []), "coverage_efficiency"),
            "proposed vs plain-prm": paired_figure(prop, groups.get("plain-prm", []), "coverage_efficiency"),
        }
    if name == "controllers":
        a, b = groups.get("nlhinf", []), groups.get("pid", [])
        summary["comparisons"] = {f"nlhinf vs pid: {k}": paired_figure(a, b, k)
                                  for k in ("ise_x", "ise_y", "ise_z", "iadu_force", "iadu_roll", "iadu_pitch",
                                            "peak_tilt_deg", "max_error_m")}
        summary["comparisons"]["nlhinf vs pid: success"] = paired_success(a, b)
    if name == "latency":  # each latency against the first set's (0 ms by default), paired over the same vehicles
        first = context.sets[0].label
        base = groups.get(first, [])
        summary["comparisons"] = {}
        for s in context.sets[1:]:
            for k in ("rms_error_m", "max_error_m", "peak_tilt_deg"):
                summary["comparisons"][f"{s.label} vs {first}: {k}"] = paired_figure(groups.get(s.label, []), base, k)
            summary["comparisons"][f"{s.label} vs {first}: success"] = paired_success(groups.get(s.label, []), base)
    return summary


def summarize_risk(rows: list[dict], context) -> dict:
    """The risk study: Fig. 3's rates, lambda by maximum likelihood, P_adm for the target probability."""
    r = np.array([float(row["unit_risk"]) for row in rows], dtype=float)
    y = np.array([row["collided"] is True for row in rows], dtype=bool)
    d = np.array([float(row["clearance_m"]) for row in rows], dtype=float)
    fit = cm.fit_lambda(r, y)
    adm = cm.allowable_risk(fit, r, y, context.target_probability)
    top = max(context.clearance_range[1], float(np.nanmax(d)) if d.size else 0.0)
    edges = np.arange(math.floor(min(context.clearance_range[0], 0.0) / DISTANCE_BIN) * DISTANCE_BIN,
                      top + DISTANCE_BIN, DISTANCE_BIN)
    bins = cm.binned_rates(d, y, edges)
    if math.isfinite(fit.lam):
        predicted = cm.collision_probability(fit.lam, r)
        for b in bins:
            sel = (d >= b["low"]) & (d < b["high"])
            b["model"] = float(predicted[sel].mean()) if sel.any() else None
    outside = d > 0
    fitted_bins = [b for b in bins if b["n"] >= 10 and b.get("model") is not None and b["low"] >= 0]
    worst = max(fitted_bins, key=lambda b: abs(b["rate"] - b["model"]), default=None)
    at_bound = bool(math.isfinite(fit.lam) and math.isfinite(fit.upper_bound) and fit.lam > 0
                    and fit.upper_bound - fit.lam < 0.05 * fit.upper_bound)
    fit_check = {
        # the estimate pinned at 1 / max r of the passes that did not collide: the one-parameter shape
        # cannot follow the observed rate near the obstacles (and the interval is cut by the bound)
        "at_upper_bound": at_bound,
        "largest_gap": None if worst is None else {"low": worst["low"], "high": worst["high"], "observed": worst["rate"],
                                                    "model": worst["model"], "n": worst["n"]},
    }
    return {
        "study": "risk", "mission": context.spec.name, "runs": len(rows),
        "collision_rate": proportion_ci(int(y.sum()), len(rows)),
        "collision_rate_outside": proportion_ci(int(y[outside].sum()), int(outside.sum())),
        "crashed": proportion_ci(sum(1 for row in rows if row["crashed"] is True), len(rows)),
        "lambda": {"estimate": fit.lam, "ci_low": fit.ci_low, "ci_high": fit.ci_high, "confidence": fit.confidence,
                   "log_likelihood": fit.log_likelihood, "passes_used": fit.n, "collisions_used": fit.collisions,
                   "excluded_through_ellipse": fit.excluded_inside, "excluded_no_risk": fit.excluded_zero,
                   "upper_bound": fit.upper_bound},
        "fit_check": fit_check,
        "allowable_risk": {"target_probability": adm.target, "model": adm.model, "empirical": adm.empirical,
                           "recommended": adm.recommended},
        "spec_values": {"risk_lambda": context.spec.planner.risk_lambda,
                        "allowable_risk": context.spec.planner.allowable_risk},
        "bins": bins,
        "max_error_m": mean_ci([float(row["max_error_m"]) for row in rows]),
    }


def summarize(name: str, rows: list[dict], context) -> dict:
    """The summary of study ``name``."""
    if name == "risk":
        return summarize_risk(rows, context)
    return summarize_missions(name, rows, context)
