"""The short markdown report of a study: each result next to the paper's claim for the same figure."""

from __future__ import annotations

import math

#: the lower ends (m) of the distance bins quoted in the risk report's table
SHOWN_DISTANCES = (-0.2, 0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.5, 2.0)


def _num(value, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a" if value is None or math.isnan(value) else ("∞" if value > 0 else "-∞")
    return f"{value:.{digits}g}"


def _ci(ci: dict, digits: int = 3) -> str:
    if not ci or not ci.get("n"):
        return "n/a"
    return f"{_num(ci['mean'], digits)} [{_num(ci['ci_low'], digits)}, {_num(ci['ci_high'], digits)}]"


def _med(ci: dict, digits: int = 3) -> str:
    if not ci or not ci.get("n"):
        return "n/a"
    return f"{_num(ci['median'], digits)} ({_ci(ci, digits)})"


def _spread(ci: dict, digits: int = 3) -> str:
    if not ci or not ci.get("n"):
        return "n/a"
    return f"{_ci(ci, digits)}, std {_num(ci['std'], digits)}, 5-95 % {_num(ci['p05'], digits)}-{_num(ci['p95'], digits)}"


def _rate(p: dict) -> str:
    if not p or not p.get("n"):
        return "n/a"
    return (f"{100 * p['rate']:.1f} % [{100 * p['ci_low']:.1f}, {100 * p['ci_high']:.1f}] "
            f"({p['successes']}/{p['n']})")


def _table(rows: list[tuple[str, str, str]]) -> list[str]:
    lines = ["| figure | this study | the paper |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return lines


def _header(summary: dict, meta: dict) -> list[str]:
    lines = [f"# `{summary['study']}` study on `{summary['mission']}`", ""]
    lines.append(f"{summary['runs']} runs, seed {meta.get('seed')}, {meta.get('elapsed_s', 0):.0f} s on "
                 f"{meta.get('workers', '?')} worker(s){' (cluster)' if meta.get('cluster') else ''}; "
                 f"controller {meta.get('controller', 'nlhinf')}, physics {meta.get('physics_rate_hz', 500):g} Hz, "
                 f"control {meta.get('control_rate_hz', 100):g} Hz. Intervals are 95 % (Student-t for means, "
                 "Wilson for rates). Every run is reproducible from (study, seed, run index): "
                 "`--replay K` re-flies run K and writes its flight log.")
    lines.append("")
    return lines


def risk_report(summary: dict, meta: dict) -> list[str]:
    lam = summary["lambda"]
    adm = summary["allowable_risk"]
    rows = [
        ("Fig. 3: collision probability vs distance", ", ".join(
            f"{100 * b['rate']:.0f} % at {b['low']:.1f}-{b['high']:.1f} m (n={b['n']})" for b in summary["bins"]
            if b["n"] and round(b["low"], 1) in SHOWN_DISTANCES) + " (all bins: fig3_collision_probability.png)",
         "an inverse relationship between the collision probability and the distance from the obstacles"),
        ("collisions of random paths (no planner)", _rate(summary["collision_rate"]) + "; passes outside the "
         "fitted ellipses: " + _rate(summary["collision_rate_outside"]),
         "the collision risk without the planner 'establishes the necessity' of risk-aware planning"),
        ("λ of Alg. 2", f"{_num(lam['estimate'])} [{_num(lam['ci_low'])}, {_num(lam['ci_high'])}] by maximum "
         f"likelihood of P(collision) = min(1, λ/(−f)) over {lam['passes_used']} passes "
         f"({lam['collisions_used']} collided; {lam['excluded_through_ellipse']} through an ellipse left out)",
         "λ is read from Fig. 3 (value not given)"),
        ("P_adm for a collision probability of " + f"{adm['target_probability']:g} per approach",
         f"{_num(adm['recommended'])} (model {_num(adm['model'])}, isotonic check {_num(adm['empirical'])})",
         "P_adm values compared in Fig. 8 (not given)"),
    ]
    lines = _table(rows)
    lines += ["", f"The spec said λ = {summary['spec_values']['risk_lambda']:g}, P_adm = "
              f"{summary['spec_values']['allowable_risk']:g}; the fitted values are in `{meta.get('fitted_spec', '')}` "
              "(a copy of the spec that `flightops plan` accepts).", ""]
    if meta.get("fitted_plan"):
        lines += [f"Planning the fitted spec: {meta['fitted_plan']}.", ""]
    lines += ["Model: a pass's risk is the largest P = λ/(−f) along its desired path (f the fitted conic, eq. 8); "
              "it collides with probability min(1, P). Crashes: " + _rate(summary["crashed"]) + ".", ""]
    check = summary.get("fit_check", {})
    gap = check.get("largest_gap")
    if gap:
        lines += [f"Fit check: the largest gap between the observed and the fitted rate is at {gap['low']:.1f}-"
                  f"{gap['high']:.1f} m: {100 * gap['observed']:.0f} % observed against {100 * gap['model']:.0f} % "
                  f"fitted (n={gap['n']})."
                  + (" λ sits within 5 % of its upper bound (1 / the largest unit risk of a pass that did not collide): one λ "
                     "cannot give both the steep rise near the obstacles and the tail, so the interval is cut by "
                     "the bound and the model is optimistic near the obstacles; the recommended P_adm is the "
                     "isotonic one for that reason." if check.get("at_upper_bound") else ""), ""]
    return lines


def robustness_report(summary: dict, meta: dict) -> list[str]:
    s = next(iter(summary["sets"].values()))
    f = s["figures"]
    w = s["figures_without_crashes"]
    ga = summary["ga"]
    spread = summary["spread"]
    cv = lambda k: f"{100 * spread[k]:.1f} %" if spread.get(k) is not None else "n/a"  # noqa: E731
    rows = [
        ("Fig. 4: GA convergence", f"final cost reached at generation {_spread(ga['convergence_generation'])}; "
         f"by 250: {_rate(ga['converged_by_250'])}; spread of the final cost {cv_text(ga['cost_spread_at_end'])}",
         "converged for all samples in almost 250 generations, a slight variation bound"),
        ("Fig. 5: total distance (m)", f"{_spread(f['plan_distance_m'])}; coefficient of variation "
         f"{cv('plan_distance_m')}", "similar results for every sample (narrow distribution)"),
        ("Fig. 5: total time (s)", f"{_spread(f['plan_duration_s'])}; coefficient of variation "
         f"{cv('plan_duration_s')}", "similar results for every sample"),
        ("Fig. 6: ISE x (m²·s)", f"{_spread(w['ise_x'])}; max {_num(w['ise_x'].get('max'))}",
         "bounded, almost normal"),
        ("Fig. 6: ISE y (m²·s)", f"{_spread(w['ise_y'])}; max {_num(w['ise_y'].get('max'))}",
         "bounded, almost normal"),
        ("Fig. 7: IADU of the force (N)", f"{_spread(w['iadu_force'])}; max {_num(w['iadu_force'].get('max'))}",
         "the control effort remains bounded"),
        ("Fig. 13: peak desired roll / pitch (deg)", f"{_spread(w['peak_roll_deg'])} / {_spread(w['peak_pitch_deg'])}"
         f"; flights within ±15°: {_rate(s['within_15_deg'])}", "between -15° and 15° (SITL flight)"),
        ("Fig. 13 on the vehicle: peak roll / pitch flown (deg)",
         f"{_spread(w['peak_true_roll_deg'])} / {_spread(w['peak_true_pitch_deg'])}"
         f"; flights within ±15°: {_rate(s['within_15_deg_flown'])}", "between -15° and 15° (SITL flight)"),
        ("peak true tilt (deg)", _spread(w["peak_tilt_deg"]), "-"),
        ("with the crashed flights: ISE x / y (m²·s), IADU (N)",
         f"{_ci(f['ise_x'])} / {_ci(f['ise_y'])}, {_ci(f['iadu_force'])}; max ISE x {_num(f['ise_x'].get('max'))}",
         "-"),
        ("flights: collided / crashed / all targets reached",
         f"{_rate(s['collided'])} / {_rate(s['crashed'])} / {_rate(s['success'])} succeeded", "-"),
    ]
    return _table(rows) + ["", "ISE, IADU and attitude are over the flights that did not crash (a crash's ISE "
                           "measures the crash); the crashes are counted in the last row.", ""]


def cv_text(value) -> str:
    return "n/a" if value is None else f"{100 * value:.1f} %"


def success_report(summary: dict, meta: dict) -> list[str]:
    rows = []
    for label, s in summary["sets"].items():
        rows.append((f"Fig. 8: {label}", f"success {_rate(s['success'])}; collision-free "
                     f"{_rate(s.get('collision_free'))}; collided {_rate(s['collided'])}, crashed "
                     f"{_rate(s['crashed'])}, targets missed {_rate(s['targets_missed'])}, no plan "
                     f"{_rate(s['planning_failed'])}",
                     "the integrated planner improves the success rate over plain PRM; not 100 % at any P_adm"))
    lines = _table(rows) + ["", "Paired comparisons over the same samples (difference of success rates; McNemar's "
                            "exact test on the samples where exactly one succeeded):", ""]
    for title, key in (("success", "comparisons"), ("collision-free", "comparisons_collision_free")):
        for name, c in summary.get(key, {}).items():
            diff = c.get("difference")
            lines.append(f"- {title}, {name}: {'n/a' if diff is None else f'{100 * diff:+.1f} points'} "
                         f"({c['a_only']} vs {c['b_only']} discordant of {c['samples']}, "
                         f"p = {_num(c['mcnemar_p'], 2)})")
    lines += ["", "The paper (Section V-A): risk-aware links are future work that should 'further reduce the failure "
              "risk'; the `risk-aware@...` sets are that work, the `paper@...` sets the paper's node-only risk.", ""]
    return lines


def coverage_report(summary: dict, meta: dict) -> list[str]:
    rows = []
    claims = {"proposed": "resembles the ideal coverage, a narrow variation bound",
              "ideal": "known environment, no uncertainty or disturbance",
              "plain-prm": "the IPRM baseline is outperformed by the proposed planner"}
    for label, s in summary["sets"].items():
        rows.append((f"Fig. 9: {label}", f"coverage efficiency {_spread(s['figures']['coverage_efficiency'])}; "
                     f"targets reached {_ci(s['figures']['targets_reached'])}", claims.get(label, "-")))
    lines = _table(rows) + [""]
    for name, c in summary.get("comparisons", {}).items():
        if c.get("samples"):
            lines.append(f"- {name}: median difference {_num(c['median_difference'])} over {c['samples']} samples "
                         f"(Wilcoxon p = {_num(c['wilcoxon_p'], 2)})")
    lines += ["", "Coverage efficiency = (volume seen once) / (free volume) on a voxel grid, an R_s sphere at each "
              "target held per eq. 4 (`flightops.review.metrics.coverage_efficiency`). The paper's IPRM [49] is "
              "replaced by a plain PRM with the same tour, trajectory and controller.", ""]
    return lines


def controllers_report(summary: dict, meta: dict) -> list[str]:
    rows = []
    for label, s in summary["sets"].items():
        f = s["figures_without_crashes"]
        rows.append((label, f"median (mean [CI]): ISE x {_med(f['ise_x'])}, y {_med(f['ise_y'])}, z "
                     f"{_med(f['ise_z'])}; IADU force {_med(f['iadu_force'])}; peak tilt {_med(f['peak_tilt_deg'])}°; "
                     f"max error {_med(f['max_error_m'])} m; collided {_rate(s['collided'])}, "
                     f"crashed {_rate(s['crashed'])}, success {_rate(s['success'])}",
                     "NLH∞ keeps the tracking error and effort bounded (no PID comparison in the paper)"))
    lines = _table(rows) + ["", "ISE, IADU and tilt over the flights that did not crash. Paired over the same "
                            "samples, neither crashed (NLH∞ minus PID):", ""]
    return lines + _comparison_lines(summary) + [""]


def latency_report(summary: dict, meta: dict) -> list[str]:
    rows = []
    for label, s in summary["sets"].items():
        f = s["figures_without_crashes"]
        rows.append((label, f"median (mean [CI]): RMS error {_med(f['rms_error_m'])} m, max error "
                     f"{_med(f['max_error_m'])} m, peak tilt {_med(f['peak_tilt_deg'])}°; crashed {_rate(s['crashed'])}, "
                     f"success {_rate(s['success'])}", "the paper assumes no latency"))
    lines = _table(rows) + ["", "The vehicles fly with the set's position-source latency; the NLH∞ design is the "
                            "profile's own (made for its latency), so this is the latency it did not expect. "
                            "Paired over the same samples against the first set:", ""]
    return lines + _comparison_lines(summary) + [""]


def _comparison_lines(summary: dict) -> list[str]:
    lines = []
    for name, c in summary.get("comparisons", {}).items():
        if "median_difference" in c:
            lines.append(f"- {name}: median difference {_num(c['median_difference'])}, median ratio "
                         f"{_num(c['median_ratio'])} (Wilcoxon p = {_num(c['wilcoxon_p'], 2)})")
        elif "difference" in c and c["difference"] is not None:
            lines.append(f"- {name}: {100 * c['difference']:+.1f} points (McNemar p = {_num(c['mcnemar_p'], 2)})")
    return lines


def report(summary: dict, meta: dict, figure_names: list[str]) -> str:
    """The markdown text for ``summary`` (and the run's ``meta``: seed, time, workers, ...)."""
    body = {"risk": risk_report, "robustness": robustness_report, "success": success_report,
            "coverage": coverage_report, "controllers": controllers_report,
            "latency": latency_report}[summary["study"]](summary, meta)
    lines = _header(summary, meta) + body
    if figure_names:
        lines += ["## Figures", ""] + [f"![{n}]({n})" for n in figure_names] + [""]
    return "\n".join(lines)
