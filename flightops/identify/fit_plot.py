"""The fit plot (PNG bytes, matplotlib without a display): measured against the identified model.

Five panels over each log's flight time: the acceleration on x, y, z (m/s^2; measured is the
logged velocity's derivative, low-passed as the fit low-passes it, at the identified latency;
model is eq. 3 with the identified mass, drag and constant force, from the logged attitude and
thrust command) and roll and pitch (deg; measured, the identified inner-loop model's response to
the logged command, and the command itself, faint). Only the first log is drawn when several
were fitted: the figures are the joint fit's, the picture is one flight.
"""

from __future__ import annotations

import io

import numpy as np

from flightops.identify.identification import Identification


def fit_plot_png(identification: Identification, log: int = 0) -> bytes:
    """PNG bytes of the fit plot for the ``log``-th fitted log (module docstring)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    fit = identification
    chosen = [k for k, s in enumerate(fit.segments) if s.log == log]
    fig, axes = plt.subplots(5, 1, figsize=(11, 11), sharex=True)
    labels = ("a_x (m/s²)", "a_y (m/s²)", "a_z (m/s²)", "roll (deg)", "pitch (deg)")
    for n, k in enumerate(chosen):
        s = fit.segments[k]
        first = n == 0
        for i in range(3):
            axes[i].plot(s.t, fit.translation.measured[k][:, i], color="black", lw=1.0,
                         label="measured (filtered)" if first else None)
            axes[i].plot(s.t, fit.translation.predicted[k][:, i], color="tab:orange", lw=1.0,
                         label="model" if first else None)
        predicted = np.degrees(fit.attitude.predicted[k])
        for i, (measured, command) in enumerate(((s.roll, s.roll_cmd), (s.pitch, s.pitch_cmd))):
            ax = axes[3 + i]
            ax.plot(s.t, np.degrees(command), color="0.75", lw=0.5, label="commanded" if first else None)
            ax.plot(s.t, np.degrees(measured), color="black", lw=1.0, label="measured" if first else None)
            ax.plot(s.t, predicted[:, i], color="tab:orange", lw=1.0, label="model" if first else None)
    for ax, label in zip(axes, labels):
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[3].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("mission time (s)")
    m, lat, c = fit["mass"], fit["latency"], fit.attitude.inertia_scale
    drag = ", ".join(f"{fit['drag_' + a].value:.3f}" for a in "xyz")
    axes[0].set_title(f"{fit.logs[log]}\nidentified: mass {m.value:.3f} kg [{m.low:.3f}, {m.high:.3f}], "
                      f"drag {drag} N/(m/s), "
                      f"inertia x{c:.2f}, latency {lat.value * 1e3:.0f} ms "
                      f"(residuals {fit.translation.rms:.2f} m/s², {np.degrees(fit.attitude.rms):.2f}°)", fontsize=9)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    plt.close(fig)
    return buffer.getvalue()
