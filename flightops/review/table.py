"""The metrics table of a review: the rows a person reads, in the terminal and on the HTML page."""

from __future__ import annotations

#: The rows of the human metrics table: (label, getter over a flight's metrics dict, format).
TABLE_ROWS = (
    ("duration (s)", lambda m: m.get("duration_s"), "{:.2f}"),
    ("distance (m)", lambda m: m.get("distance_m"), "{:.2f}"),
    ("ISE x (m^2 s)", lambda m: m.get("ise_m2s", {}).get("x"), "{:.4f}"),
    ("ISE y (m^2 s)", lambda m: m.get("ise_m2s", {}).get("y"), "{:.4f}"),
    ("ISE z (m^2 s)", lambda m: m.get("ise_m2s", {}).get("z"), "{:.4f}"),
    ("RMS error (m)", lambda m: m.get("rms_error_m"), "{:.4f}"),
    ("max error (m)", lambda m: m.get("max_error_m"), "{:.4f}"),
    ("MISSION: RMS error (m)", lambda m: m.get("mission_phase", {}).get("rms_error_m"), "{:.4f}"),
    ("MISSION: max error (m)", lambda m: m.get("mission_phase", {}).get("max_error_m"), "{:.4f}"),
    ("IADU thrust (N)", lambda m: m.get("iadu", {}).get("thrust_N"), "{:.3f}"),
    ("IADU thrust (0..1)", lambda m: m.get("iadu", {}).get("thrust_normalised"), "{:.3f}"),
    ("IADU roll (rad)", lambda m: m.get("iadu", {}).get("roll_rad"), "{:.3f}"),
    ("IADU pitch (rad)", lambda m: m.get("iadu", {}).get("pitch_rad"), "{:.3f}"),
    ("peak tilt (deg)", lambda m: m.get("peak_tilt_deg"), "{:.2f}"),
    ("battery min (V)", lambda m: m.get("battery_v", {}).get("min"), "{:.2f}"),
    ("targets reached", lambda m: (f"{m['targets']['reached']}/{m['targets']['total']}" if "targets" in m else None),
     "{}"),
    ("coverage efficiency", lambda m: m.get("coverage", {}).get("efficiency"), "{:.4f}"),
    ("failsafes fired", lambda m: m.get("failsafes", {}).get("count"), "{}"),
    ("state delay p99 (ms)", lambda m: m.get("state_delay", {}).get("p99_ms"), "{:.1f}"),
    ("aligned: clock shift (s)", lambda m: m.get("aligned_to", {}).get("shift_s"), "{:.3f}"),
    ("log complete", lambda m: m.get("complete_log"), "{}"),
)


def format_table(metrics: list[dict]) -> str:
    """The metrics as a text table, one column per flight."""
    names = [m["name"] for m in metrics]
    width = max([len(n) for n in names] + [10])
    lines = [f"{'':22s}" + "".join(f"{n:>{width + 2}s}" for n in names)]
    for label, get, fmt in TABLE_ROWS:
        cells = []
        for m in metrics:
            value = get(m)
            cells.append("-" if value is None else fmt.format(value))
        lines.append(f"{label:22s}" + "".join(f"{c:>{width + 2}s}" for c in cells))
    return "\n".join(lines)
