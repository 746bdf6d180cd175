"""A picture of a plan: top (x-y) and side (x-z) views.

The obstacles known exactly (boxes, polygons; hatched when they start above the ground), the
uncertain ones' fitted ellipses with a band of +-sigma (the prior points' uncertainty) along the
boundary's normal and their prior points, the roadmap's links and nodes, the targets with their
sensor radius, the trajectory, and the cells of the free volume no target sees (the coverage
check's grid, :mod:`~flightops.planning.coverage`). The PNG is rendered without a timestamp or version in its
metadata, so the same plan gives the same bytes.
"""

from __future__ import annotations

import io

import numpy as np

from flightops.planning.risk import ellipse_outline


def plan_png(plan, dpi: int = 100) -> bytes:
    """PNG bytes of ``plan`` (a :class:`~flightops.planning.planner.Plan`)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Polygon, Rectangle

    spec = plan.spec
    lower, upper = spec.workspace.lower, spec.workspace.upper
    graph = plan.targets.roadmap
    nodes = np.asarray(graph.nodes)
    edges = np.asarray(graph.edges)
    positions = plan.setpoints.position
    targets = plan.targets.points

    figure = Figure(figsize=(12, 6.2))
    FigureCanvasAgg(figure)
    top, side = figure.subplots(1, 2, gridspec_kw={"width_ratios": [1.0, 1.0]})

    for ax, (i, j), title in ((top, (0, 1), "top view (x-y)"), (side, (0, 2), "side view (x-z)")):
        ax.add_patch(Rectangle((lower[i], lower[j]), upper[i] - lower[i], upper[j] - lower[j], fill=False,
                               edgecolor="0.3", linestyle="--", linewidth=1.0))
        if len(edges):
            segments = np.stack([nodes[edges[:, 0]][:, [i, j]], nodes[edges[:, 1]][:, [i, j]]], axis=1)
            ax.add_collection(LineCollection(segments, colors="tab:red", linewidths=0.4, alpha=0.25))
        ax.plot(nodes[:, i], nodes[:, j], ".", color="tab:blue", markersize=2.5, label="roadmap nodes")
        ax.plot(positions[:, i], positions[:, j], "-", color="tab:green", linewidth=1.4, label="trajectory")
        ax.plot(targets[:, i], targets[:, j], "*", color="black", markersize=9, label="targets")
        ax.plot([spec.start[i]], [spec.start[j]], "s", color="tab:purple", markersize=7, label="start")
        ax.set_title(title)
        ax.set_xlabel("x east (m)")
        ax.set_ylabel("y north (m)" if j == 1 else "z up (m)")
        ax.set_aspect("equal")
        margin = 0.05 * float(np.max(upper - lower))
        ax.set_xlim(lower[i] - margin, upper[i] + margin)
        ax.set_ylim((lower[j] if j == 1 else 0.0) - margin, upper[j] + margin)

    for grown in plan.inflated:  # the configuration-space obstacle the centre was planned against
        outline = ellipse_outline(grown)
        top.plot(outline[:, 0], outline[:, 1], "--", color="black", linewidth=0.7, alpha=0.7)
    if plan.inflated:
        top.plot([], [], "--", color="black", linewidth=0.7, label="grown for the body")
    exact = [ob for ob in spec.obstacles if ob.kind != "points"]
    for obstacle in exact:  # known exactly: the footprint, and its box in the side view
        footprint = np.asarray(obstacle.points)
        top.add_patch(Polygon(footprint, closed=True, facecolor="tab:gray", alpha=0.5, edgecolor="black",
                              linewidth=1.0, hatch="//" if obstacle.floor > 0 else None))
        top.annotate(f"{obstacle.name} ({obstacle.floor:g}-{obstacle.top:g} m)", footprint.mean(axis=0), fontsize=7,
                     ha="center", va="center")
        height = min(obstacle.top, upper[2] + 0.05 * float(np.max(upper - lower))) - obstacle.floor
        side.add_patch(Rectangle((footprint[:, 0].min(), obstacle.floor), np.ptp(footprint[:, 0]), height,
                                 facecolor="tab:gray", alpha=0.5, edgecolor="black", linewidth=1.0))
    by_name = {ob.name: ob for ob in spec.obstacles}
    for model in plan.models:  # the fits of the uncertain ones (an exact footprint's cover is NAME#k)
        obstacle = by_name.get(model.name)
        if obstacle is None or obstacle.kind != "points":
            continue
        outer = ellipse_outline(model, model.sigma)
        inner = ellipse_outline(model, -min(model.sigma, 0.95 * float(model.semi_axes[1])))
        band = np.vstack([outer, inner[::-1]])
        top.add_patch(Polygon(band, closed=True, facecolor="tab:orange", alpha=0.25, edgecolor="none"))
        boundary = ellipse_outline(model)
        top.add_patch(Polygon(boundary, closed=True, facecolor="tab:gray", alpha=0.5, edgecolor="black",
                              linewidth=1.0))
        top.plot(obstacle.points[:, 0], obstacle.points[:, 1], "x", color="black", markersize=4)
        top.annotate(f"{model.name} (top {model.top:g} m)", model.ellipse_center, fontsize=7, ha="center",
                     va="center")
        x_lo, x_hi = boundary[:, 0].min(), boundary[:, 0].max()
        height = min(model.top, upper[2] + 0.05 * float(np.max(upper - lower)))
        side.add_patch(Rectangle((x_lo - model.sigma, 0.0), x_hi - x_lo + 2 * model.sigma, height,
                                 facecolor="tab:orange", alpha=0.25, edgecolor="none"))
        side.add_patch(Rectangle((x_lo, 0.0), x_hi - x_lo, height, facecolor="tab:gray", alpha=0.5,
                                 edgecolor="black", linewidth=1.0))

    seen = getattr(plan, "coverage", None)
    if seen is not None and len(seen.uncovered):
        # the share of each column (top view) or row (side view) of grid cells no target sees
        for ax, (i, j, k) in ((top, (0, 1, 2)), (side, (0, 2, 1))):
            bins = [np.arange(lower[a], upper[a] + seen.spacing, seen.spacing) for a in (i, j)]
            depth = max(1.0, (upper[k] - lower[k]) / seen.spacing)
            counts, xe, ye = np.histogram2d(seen.uncovered[:, i], seen.uncovered[:, j], bins=bins)
            share = np.ma.masked_equal(np.minimum(counts / depth, 1.0), 0.0)
            ax.pcolormesh(xe, ye, share.T, cmap="Reds", vmin=0.0, vmax=1.0, alpha=0.55, shading="flat",
                          zorder=0.5)
        top.plot([], [], "s", color="tab:red", alpha=0.55, markersize=7,
                 label=f"not covered ({100.0 * (1.0 - seen.share):.1f} % of the free volume; darker: more of the column)")

    for target in targets:
        top.add_patch(Circle((target[0], target[1]), spec.sensor_radius, fill=False, edgecolor="black",
                             linewidth=0.5, alpha=0.4))
        side.add_patch(Circle((target[0], target[2]), spec.sensor_radius, fill=False, edgecolor="black",
                              linewidth=0.5, alpha=0.4))

    summary = plan.summary
    covered = f", {100.0 * summary['coverage']:.1f} % covered" if "coverage" in summary else ""
    figure.suptitle(f"{spec.name}: {summary['targets']} targets, {summary['waypoints']} waypoints, "
                    f"{summary['distance_m']:.1f} m in {summary['duration_s']:.1f} s{covered} ({plan.config_name}, "
                    f"seed {plan.seed})", fontsize=10)
    handles, labels = top.get_legend_handles_labels()
    figure.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    figure.tight_layout(rect=(0.0, 0.05, 1.0, 0.96))
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi, metadata={"Software": None})
    return buffer.getvalue()
