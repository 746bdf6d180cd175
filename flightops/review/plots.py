"""PNG plots of a review (matplotlib, no display), for people without rerun."""

from __future__ import annotations

import io

import numpy as np

from flightops.flightlog.plan_geometry import BAND_SIGMAS
from flightops.review.analysis import FlightAnalysis

_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def _png(fig) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    return buffer.getvalue()


def plot_pngs(flights: list[FlightAnalysis]) -> dict[str, bytes]:
    """File name -> PNG bytes: trajectory (top view), position, error, attitude and link plots."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    out: dict[str, bytes] = {}
    geometry = next((f.geometry for f in flights if f.geometry is not None), None)

    fig, ax = plt.subplots(figsize=(7, 7))
    if geometry is not None:
        lo, hi = geometry.workspace_lower, geometry.workspace_upper
        ax.plot([lo[0], hi[0], hi[0], lo[0], lo[0]], [lo[1], lo[1], hi[1], hi[1], lo[1]], color="0.5", lw=1)
        for obstacle in geometry.obstacles:
            ring = obstacle.outline()
            ax.fill(ring[:, 0], ring[:, 1], color="tab:red", alpha=0.5)
            for grow in (-BAND_SIGMAS * obstacle.sigma, BAND_SIGMAS * obstacle.sigma):
                band = obstacle.outline(grow)
                ax.plot(band[:, 0], band[:, 1], color="tab:red", lw=0.6, ls="--")
        for k, target in enumerate(geometry.targets):
            ax.add_patch(Circle(target[:2], geometry.sensor_radius, color="tab:green", alpha=0.08))
            ax.plot(*target[:2], "^", color="tab:green")
            ax.annotate(f"T{k}", target[:2], fontsize=7)
        if len(geometry.trajectory):
            ax.plot(geometry.trajectory[:, 0], geometry.trajectory[:, 1], color="black", lw=1, ls="--", label="planned",
                    zorder=5)
    for k, f in enumerate(flights):
        ax.plot(f.log.state.position[:, 0], f.log.state.position[:, 1], color=_COLORS[k % 6], lw=1.2, label=f.name)
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title("trajectory, top view")
    ax.legend(fontsize=8)
    out["trajectory.png"] = _png(fig)
    plt.close(fig)

    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for k, f in enumerate(flights):
        for a, axis in enumerate("xyz"):
            if len(f.log.setpoint):
                # desired on top of the (noisy) flown estimate, so it stays visible
                axes[a].plot(f.log.setpoint.t, f.log.setpoint.position[:, a], color="black" if len(flights) == 1
                             else _COLORS[k % 6], lw=0.9, ls="--", zorder=5)
            axes[a].plot(f.log.state.t, f.log.state.position[:, a], color=_COLORS[k % 6], lw=1.2, label=f.name)
            axes[a].set_ylabel(f"{axis} (m)")
    axes[0].set_title("position: desired (dashed) vs flown")
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("mission time (s)")
    out["position.png"] = _png(fig)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 3.5))
    for k, f in enumerate(flights):
        if f.error_norm is not None:
            ax.plot(f.log.state.t, f.error_norm, color=_COLORS[k % 6], lw=1, label=f.name)
    ax.set_xlabel("mission time (s)")
    ax.set_ylabel("|e| (m)")
    ax.set_title("tracking error")
    ax.legend(fontsize=8)
    out["error.png"] = _png(fig)
    plt.close(fig)

    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for k, f in enumerate(flights):
        c = _COLORS[k % 6]
        cmd, st = f.log.command, f.log.state
        roll, pitch = f.roll_pitch
        if len(cmd):
            axes[0].plot(cmd.t, cmd.thrust, color=c, lw=0.8, ls="--")
            axes[1].plot(cmd.t, np.degrees(cmd.roll), color=c, lw=0.8, ls="--")
            axes[2].plot(cmd.t, np.degrees(cmd.pitch), color=c, lw=0.8, ls="--")
        if np.isfinite(st.thrust).any():
            axes[0].plot(st.t, st.thrust, color=c, lw=1.2)
        axes[1].plot(st.t, np.degrees(roll), color=c, lw=1.2, label=f.name)
        axes[2].plot(st.t, np.degrees(pitch), color=c, lw=1.2)
    for ax, label in zip(axes, ("thrust (N)", "roll (deg)", "pitch (deg)")):
        ax.set_ylabel(label)
    axes[0].set_title("commanded (dashed) vs measured")
    axes[1].legend(fontsize=8)
    axes[-1].set_xlabel("mission time (s)")
    out["attitude.png"] = _png(fig)
    plt.close(fig)

    if any(len(f.log.link) or f.state_delay is not None for f in flights):
        fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
        for k, f in enumerate(flights):
            axes[0].plot(f.log.link.t, f.log.link.rate_hz, color=_COLORS[k % 6], label=f.name)
            axes[1].plot(f.log.link.t, 1e3 * f.log.link.latency_s, color=_COLORS[k % 6])
            if f.state_delay is not None:
                axes[2].plot(f.state_delay[0], 1e3 * f.state_delay[1], ".", ms=2, color=_COLORS[k % 6])
        axes[0].set_ylabel("rate (Hz)")
        axes[1].set_ylabel("latency (ms)")
        axes[2].set_ylabel("state delay (ms)\nabove the fastest")
        axes[2].set_xlabel("mission time (s)")
        axes[0].legend(fontsize=8)
        out["link.png"] = _png(fig)
        plt.close(fig)
    return out

