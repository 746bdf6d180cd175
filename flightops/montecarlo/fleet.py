"""The fleet study (``flightops montecarlo fleet SPEC``, issue 13): success, makespan and separation over
Table I uncertainty for N vehicles.

Run ``r`` of N vehicles draws from the run generator of ``(N, r)`` of study ``fleet`` one vehicle
generator per vehicle (each vehicle its own Table I draw: mass, disturbances, noise, true obstacles) and
plans with the planner seed of run ``r`` alone (so the one-vehicle plan the fleet shares is the same for
every N: common random numbers). The fleet is planned by :func:`flightops.planning.fleet.plan_fleet` (N
>= 2; N = 1 flies the one-vehicle plan itself, from the spec's start), and every vehicle's every sortie is
flown as its own row of one in-process batch (:func:`flightops.sim.multi.fly_tables`, the Monte Carlo
studies' machinery), recorded, so that its true positions are put on the fleet's one clock: a sortie's
mission time plus its start on the fleet clock (the vehicle's deconfliction offset, then each sortie after
the previous one's end and the plan's gap).

Per run: **success** when no vehicle crashed or collided with an obstacle and every target of the plan
was reached (eq. 4, within the arrival distance for the dwell) by some vehicle; **makespan flown**, from
the first setpoint of any vehicle to the end of the last vehicle's last flight on the fleet clock;
**minimum separation flown** by the plan's rule (the least horizontal distance between two vehicles'
*true* positions while vertically within ``fleet.vertical_separation``, and the least 3D distance), over
the times both are flying (the batch flies each table from a hover at its first setpoint: take-off and
landing at home, and the time on the ground, are not flown; the homes are separated by the plan).

**Not modelled**: inter-vehicle physics. The vehicles fly in one batch but in separate worlds: no
downwash, no collision between vehicles (a separation below the bound is reported, not crashed).
"""

from __future__ import annotations

import math
import numpy as np

from flightops.montecarlo.runner import mean_ci, proportion_ci, run_generator

STUDY = "fleet"
DEFAULT_RUNS = 20
DEFAULT_VEHICLES = (1, 2, 3, 4)
#: s between two samples of the true positions in the separation measure (the control period is 10 ms)
COLUMNS = ("vehicles", "run", "planner_seed", "planned", "plan_error", "success", "all_reached", "crashed",
           "collided", "targets", "targets_reached", "makespan_s", "planned_makespan_s",
           "min_separation_m", "min_distance_m", "separation_bound_m")


def _sorties(spec, p, count: int, seed: int, fleet_section=None):
    """[(vehicle index, fleet start s, table)], the separation bound and vertical separation, the planned makespan."""
    if count == 1:
        tables = list(getattr(p, "sortie_setpoints", None) or [p.setpoints])
        out, start = [], 0.0
        for table in tables:
            out.append((1, start, table))
            start += float(table.t[-1] - table.t[0])
        return out, math.nan, math.nan, float(p.summary.get("duration_s", start))
    from flightops.planning.fleet import plan_fleet
    from flightops.world import parse_mission

    fspec = parse_mission(dict(spec.document, vehicles=count, **({"fleet": fleet_section} if fleet_section else {})),
                          spec.source)
    fp = plan_fleet(fspec, seed=seed, base=p)
    out = []
    for vp in fp.vehicles:
        start = float(vp.offset)
        for table in vp.setpoints:
            out.append((vp.index, start, table))
            start += float(table.t[-1] - table.t[0]) + float(vp.gap)
    fleet = fspec.fleet
    return out, float(fleet.separation), float(fleet.vertical_separation), float(fp.summary["makespan_s"])


def _separation(tracks, vertical: float) -> tuple[float, float]:
    """Least horizontal distance while vertically within ``vertical`` and least 3D distance over every pair of
    vehicles, at the common times (the control steps: every track is on the same 10 ms grid of fleet time)."""
    best_h, best_d = math.inf, math.inf
    vehicles = sorted(tracks)
    for i, a in enumerate(vehicles):
        for b in vehicles[i + 1:]:
            ta, pa = tracks[a]
            tb, pb = tracks[b]
            lo, hi = max(ta[0], tb[0]), min(ta[-1], tb[-1])
            if hi <= lo:
                continue
            grid = ta[(ta >= lo) & (ta <= hi)]
            qa = np.column_stack([np.interp(grid, ta, pa[:, k]) for k in range(3)])
            qb = np.column_stack([np.interp(grid, tb, pb[:, k]) for k in range(3)])
            d = qa - qb
            horizontal = np.hypot(d[:, 0], d[:, 1])
            close = np.abs(d[:, 2]) < vertical
            best_d = min(best_d, float(np.linalg.norm(d, axis=1).min()))
            if close.any():
                best_h = min(best_h, float(horizontal[close].min()))
    return best_h, best_d


def run_fleet_study(spec, counts, runs: int, seed: int, physics_rate_hz: float = 500.0,
                    control_rate_hz: float = 100.0, progress=None) -> list[dict]:
    """Rows (:data:`COLUMNS`), one per (N, run)."""
    from flightops.control.mission_design import MissionDesignInputs, mission_design
    from flightops.errors import FlightopsError
    from flightops.planning.planner import plan
    from flightops.sim.multi import fly_tables
    from flightops.sim.uncertainty import UncertaintyModel
    from flightops.vehicle.profiles import get_profile

    from flightops.world import parse_mission

    original = spec.document
    spec = parse_mission({k: v for k, v in spec.document.items() if k not in ("vehicles", "fleet")}, spec.source) \
        if spec.vehicles > 1 else spec  # the one-vehicle spec; N vehicles are set per N
    profile = get_profile(spec.vehicle.profile, f"{spec.source}: vehicle.profile")
    design = mission_design(profile, control_rate_hz, MissionDesignInputs.of_spec(spec))
    bases = {}
    rows = []
    # the spec's fleet section, its homes left out (they are the spec's N's): its separations kept
    fleet_section = {k: v for k, v in (original.get("fleet") or {}).items() if k != "homes"}
    done, total = 0, len(counts) * runs
    for count in counts:
        entries = []  # (run, planner seed, sorties or error, bound, vertical, planned makespan, rngs)
        for r in range(runs):
            planner_seed = int(run_generator(STUDY, seed, r).integers(0, 2**31 - 1))
            vehicle_rngs = run_generator(STUDY, seed, 1_000_000 * count + r).spawn(count)
            try:
                if r not in bases:
                    bases[r] = plan(spec, seed=planner_seed)
                sorties, bound, vertical, planned = _sorties(spec, bases[r], count, planner_seed, fleet_section)
            except FlightopsError as exc:
                entries.append((r, planner_seed, f"{type(exc).__name__}: {exc}", None, None, None, None))
                continue
            # each sortie its own row; a vehicle's sorties draw from its own generator, one stream each
            rngs = []
            for vehicle in range(1, count + 1):
                own = [s for s in sorties if s[0] == vehicle]
                rngs.extend(vehicle_rngs[vehicle - 1].spawn(len(own)) if len(own) > 1 else [vehicle_rngs[vehicle - 1]])
            entries.append((r, planner_seed, sorties, bound, vertical, planned, rngs))
        flyable = [e for e in entries if not isinstance(e[2], str)]
        tables = [s[2] for e in flyable for s in e[2]]
        rngs = [g for e in flyable for g in e[6]]
        flights = fly_tables(tables, profile, rngs, uncertainty=UncertaintyModel.named("table1"), design=design,
                             physics_rate_hz=physics_rate_hz, control_rate_hz=control_rate_hz,
                             obstacles=spec.obstacles, arrival_distance=spec.arrival_distance, dwell=spec.dwell_time,
                             max_tilt=spec.vehicle.max_tilt, record=True) if tables else []
        k = 0
        for e in entries:
            r, planner_seed, sorties = e[0], e[1], e[2]
            row = dict.fromkeys(COLUMNS, "")
            row.update(vehicles=count, run=r, planner_seed=planner_seed)
            done += 1
            if progress is not None:
                progress(done, total)
            if isinstance(sorties, str):
                row.update(planned=False, plan_error=sorties.replace("\n", " "), success=False)
                rows.append(row)
                continue
            bound, vertical, planned = e[3], e[4], e[5]
            own = flights[k:k + len(sorties)]
            k += len(sorties)
            tracks: dict = {}
            reached, all_targets, ends, starts = set(), set(), [], []
            crashed = collided = False
            for (vehicle, start, table), flight in zip(sorties, own):
                rec = flight.recording
                t = rec.time + start
                tracks.setdefault(vehicle, []).append((t, rec.position))
                starts.append(start + float(table.t[0]))
                ends.append(float(t[-1]))
                crashed |= bool(flight.metrics.crashed[0])
                collided |= bool(flight.metrics.collided[0])
                keys = [tuple(np.round(p, 6)) for p in flight.targets]
                all_targets.update(keys)
                reached.update(key for key, hit in zip(keys, flight.targets_reached) if hit)
            joined = {v: (np.concatenate([t for t, _ in parts]), np.concatenate([p for _, p in parts]))
                      for v, parts in tracks.items()}
            sep, dist = _separation(joined, vertical) if count > 1 else (math.inf, math.inf)
            all_reached = reached >= all_targets
            row.update(planned=True, plan_error="", crashed=crashed, collided=collided, targets=len(all_targets),
                       targets_reached=len(reached), all_reached=all_reached,
                       success=all_reached and not crashed and not collided,
                       makespan_s=max(ends) - min(starts), planned_makespan_s=planned,
                       min_separation_m=sep if math.isfinite(sep) else "",
                       min_distance_m=dist if math.isfinite(dist) else "",
                       separation_bound_m=bound if math.isfinite(bound) else "")
            rows.append(row)
    return rows


def summarize(rows: list[dict]) -> dict:
    """Per N: success (Wilson interval), makespan flown and planned, least separation flown (Student-t
    intervals) and the share of runs whose separation flown fell below the bound."""
    out = {}
    for count in sorted({r["vehicles"] for r in rows}):
        group = [r for r in rows if r["vehicles"] == count]
        below = [r for r in group if isinstance(r["min_separation_m"], float) and isinstance(r["separation_bound_m"], float)]
        out[str(count)] = {
            "runs": len(group), "planned": sum(1 for r in group if r["planned"] is True),
            "success": proportion_ci(sum(1 for r in group if r["success"] is True), len(group)),
            "makespan_s": mean_ci([r["makespan_s"] for r in group]),
            "planned_makespan_s": mean_ci([r["planned_makespan_s"] for r in group]),
            "min_separation_m": mean_ci([r["min_separation_m"] for r in group]),
            "min_distance_m": mean_ci([r["min_distance_m"] for r in group]),
            "separation_bound_m": next((r["separation_bound_m"] for r in below), None),
            "below_bound": proportion_ci(sum(1 for r in below if r["min_separation_m"] < r["separation_bound_m"]),
                                         len(below)),
        }
    return {"study": STUDY, "by_vehicles": out,
            "not_modelled": "inter-vehicle physics (downwash, collisions between vehicles): each vehicle flies in "
                            "its own world; separation is measured, not enforced"}


def figure(summary: dict) -> bytes:
    """Success, makespan and least separation flown against N, with their 95 % intervals."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    from flightops.review.plots import _png

    groups = summary["by_vehicles"]
    n = np.array([int(k) for k in groups])
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))

    def errorbar(ax, key, field, label):
        values = [groups[str(k)][key] for k in n]
        mid = np.array([v.get(field) if v.get(field) is not None else np.nan for v in values], dtype=float)
        lo = np.array([v["ci_low"] if v.get("ci_low") is not None else np.nan for v in values], dtype=float)
        hi = np.array([v["ci_high"] if v.get("ci_high") is not None else np.nan for v in values], dtype=float)
        err = np.nan_to_num(np.vstack([mid - lo, hi - mid]), nan=0.0)
        ax.errorbar(n, mid, yerr=err, marker="o", capsize=4, label=label)

    errorbar(axes[0], "success", "rate", "success")
    axes[0].set_ylim(-0.05, 1.05)
    axes[0].set_ylabel("success rate")
    errorbar(axes[1], "makespan_s", "mean", "flown")
    errorbar(axes[1], "planned_makespan_s", "mean", "planned")
    axes[1].set_ylabel("makespan (s)")
    axes[1].legend()
    errorbar(axes[2], "min_separation_m", "mean", "least horizontal, flown")
    bounds = [groups[str(k)]["separation_bound_m"] for k in n]
    if any(b is not None for b in bounds):
        axes[2].plot(n, [b if b is not None else np.nan for b in bounds], "r--", label="planned bound")
    axes[2].set_ylabel("separation (m)")
    axes[2].legend()
    for ax in axes:
        ax.set_xlabel("vehicles")
        ax.set_xticks(n)
        ax.grid(alpha=0.3)
    fig.suptitle("fleet study (Table I uncertainty per vehicle; inter-vehicle physics not modelled)")
    fig.tight_layout()
    data = _png(fig)
    plt.close(fig)
    return data


__all__ = ["run_fleet_study", "summarize", "figure", "COLUMNS", "DEFAULT_RUNS", "DEFAULT_VEHICLES"]
