"""``flightops review LOG --html out.html``: one self-contained page per review, like PX4 Flight
Review's, for a person who has neither rerun nor Python at hand.

The page holds the metrics table (the same rows as the terminal's), the PNG plots (embedded as
data URIs), the events with failsafes marked, and a 3D view of planned against flown: the
workspace box, the obstacles' outlines at ground and top, the planned trajectory, the targets and
each flight's path, drawn on a 2D canvas by a few lines of script (drag to turn, wheel to zoom).
Nothing is fetched from the network: the file works offline and can be mailed. Text from the log
is escaped; the 3D data goes in as JSON inside a ``<script type="application/json">`` block.
"""

from __future__ import annotations

import base64
import html
import json
from datetime import datetime, timezone

import numpy as np

from flightops import __version__
from flightops.flightlog.scene import box_edges
from flightops.review.analysis import FlightAnalysis

_FLIGHT_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b")
#: Points per drawn path at most (a long flight is decimated for the page).
MAX_PATH_POINTS = 4000

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 1.5rem auto; max-width: 1100px;
       color: #222; padding: 0 1rem; }
h1 { font-size: 1.5rem; margin-bottom: 0.2rem; } h2 { font-size: 1.15rem; margin-top: 2rem; border-bottom: 1px solid #ddd; }
.meta { color: #666; font-size: 0.9rem; }
table { border-collapse: collapse; font-size: 0.9rem; }
th, td { padding: 0.25rem 0.7rem; border-bottom: 1px solid #eee; text-align: right; }
th:first-child, td:first-child { text-align: left; }
tr.failsafe td { background: #fdecea; color: #a61b1b; font-weight: 600; }
tr.warning td { background: #fff8e1; }
td.text, th.text { text-align: left; }
img { max-width: 100%; border: 1px solid #eee; margin: 0.5rem 0; }
#view { width: 100%; height: 520px; border: 1px solid #ddd; cursor: grab; background: #fcfcfc; }
.legend span { display: inline-block; margin-right: 1rem; font-size: 0.85rem; }
.legend i { display: inline-block; width: 1.2rem; height: 0.25rem; vertical-align: middle; margin-right: 0.3rem; }
"""

# A minimal orbit view: orthographic projection of 3D polylines and points onto a canvas.
_SCRIPT = """
(function () {
  const scene = JSON.parse(document.getElementById("scene-data").textContent);
  const canvas = document.getElementById("view");
  const ctx = canvas.getContext("2d");
  let yaw = -0.6, pitch = 0.55, zoom = 1.0, dragging = null;
  const lo = scene.bounds[0], hi = scene.bounds[1];
  const centre = [0, 1, 2].map(k => (lo[k] + hi[k]) / 2);
  const span = Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) || 1;
  function project(p) {
    const x = p[0] - centre[0], y = p[1] - centre[1], z = p[2] - centre[2];
    const cx = Math.cos(yaw), sx = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
    const u = cx * x - sx * y, w = sx * x + cx * y;
    const v = cp * z - sp * w;
    const s = zoom * Math.min(canvas.width, canvas.height) / (1.4 * span);
    return [canvas.width / 2 + s * u, canvas.height / 2 - s * v];
  }
  function polyline(points, color, width, dash) {
    if (points.length < 2) return;
    ctx.beginPath(); ctx.strokeStyle = color; ctx.lineWidth = width; ctx.setLineDash(dash || []);
    let q = project(points[0]); ctx.moveTo(q[0], q[1]);
    for (let k = 1; k < points.length; k++) { q = project(points[k]); ctx.lineTo(q[0], q[1]); }
    ctx.stroke(); ctx.setLineDash([]);
  }
  function draw() {
    const ratio = window.devicePixelRatio || 1;
    canvas.width = canvas.clientWidth * ratio; canvas.height = canvas.clientHeight * ratio;
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    for (const edge of scene.box) polyline(edge, "#aaa", 1);
    for (const ring of scene.obstacles) polyline(ring, "rgba(217,77,51,0.8)", 1.5);
    polyline(scene.planned, "#222", 1.5, [6, 4]);
    for (const flight of scene.flights) polyline(flight.path, flight.color, 2);
    ctx.fillStyle = "#2ca02c";
    for (const t of scene.targets) { const q = project(t); ctx.fillRect(q[0] - 3, q[1] - 3, 6, 6); }
  }
  canvas.addEventListener("mousedown", e => { dragging = [e.clientX, e.clientY]; });
  window.addEventListener("mouseup", () => { dragging = null; });
  window.addEventListener("mousemove", e => {
    if (!dragging) return;
    yaw += (e.clientX - dragging[0]) * 0.01; pitch += (e.clientY - dragging[1]) * 0.01;
    pitch = Math.max(-1.55, Math.min(1.55, pitch)); dragging = [e.clientX, e.clientY]; draw();
  });
  canvas.addEventListener("wheel", e => { e.preventDefault(); zoom *= Math.exp(-e.deltaY * 0.001); draw(); },
                          { passive: false });
  window.addEventListener("resize", draw);
  draw();
  document.body.dataset.sceneDrawn = "yes";
})();
"""


def _rounded(points: np.ndarray, limit: int = MAX_PATH_POINTS) -> list:
    points = np.asarray(points, dtype=float)
    points = points[np.isfinite(points).all(axis=1)] if len(points) else points
    step = max(1, int(np.ceil(len(points) / limit)))
    return np.round(points[::step], 3).tolist()


def scene_data(flights: list[FlightAnalysis]) -> dict:
    """The 3D view's contents: bounds, workspace edges, obstacle rings, planned path, targets, flown paths."""
    geometry = next((f.geometry for f in flights if f.geometry is not None), None)
    paths = [{"name": f.name, "color": _FLIGHT_COLORS[k % len(_FLIGHT_COLORS)], "path": _rounded(f.log.state.position)}
             for k, f in enumerate(flights)]
    scene = {"box": [], "obstacles": [], "planned": [], "targets": [], "flights": paths}
    every = [np.asarray(p["path"]).reshape(-1, 3) for p in paths]
    if geometry is not None:
        lo, hi = geometry.workspace_lower.tolist(), geometry.workspace_upper.tolist()
        scene["box"] = np.round(box_edges(lo, hi).reshape(-1, 2, 3), 3).tolist()
        for obstacle in geometry.obstacles:
            ring = obstacle.outline()
            for z in (0.0, obstacle.top):
                scene["obstacles"].append(np.round(np.column_stack([ring, np.full(len(ring), z)]), 3).tolist())
        scene["planned"] = _rounded(geometry.trajectory)
        scene["targets"] = np.round(geometry.targets, 3).tolist()
        every.append(np.array([lo, hi]))
    points = np.vstack([p for p in every if len(p)]) if any(len(p) for p in every) else np.zeros((1, 3))
    scene["bounds"] = [points.min(axis=0).tolist(), points.max(axis=0).tolist()]
    return scene


def _metrics_table(metrics: list[dict]) -> str:
    from flightops.review.table import TABLE_ROWS

    head = "".join(f"<th>{html.escape(m['name'])}</th>" for m in metrics)
    rows = []
    for label, get, fmt in TABLE_ROWS:
        values = [get(m) for m in metrics]
        if all(v is None for v in values):
            continue
        cells = "".join(f"<td>{'-' if v is None else html.escape(fmt.format(v))}</td>" for v in values)
        rows.append(f"<tr><td>{html.escape(label)}</td>{cells}</tr>")
    return f"<table><tr><th></th>{head}</tr>{''.join(rows)}</table>"


def _events_table(flights: list[FlightAnalysis]) -> str:
    levels = {1: "debug", 2: "info", 3: "warning", 4: "error", 5: "fatal"}
    rows = []
    for f in flights:
        events = f.log.events
        for t, level, kind, text in zip(events.t, events.level, events.kind, events.text):
            css = "failsafe" if kind == "failsafe" else "warning" if int(level) >= 3 else ""
            rows.append((float(t), f"<tr class='{css}'><td>{html.escape(f.name)}</td><td>{float(t):.2f}</td>"
                                    f"<td>{levels.get(int(level), '')}</td><td class='text'>{html.escape(str(kind))}</td>"
                                    f"<td class='text'>{html.escape(str(text))}</td></tr>"))
    if not rows:
        return "<p>No events.</p>"
    rows.sort(key=lambda r: r[0])
    return ("<table><tr><th>flight</th><th>t (s)</th><th>level</th><th class='text'>kind</th><th class='text'>what</th></tr>"
            + "".join(r[1] for r in rows) + "</table>")


def render_html(flights: list[FlightAnalysis], metrics: list[dict], pngs: dict[str, bytes]) -> str:
    """The whole page as text."""
    names = ", ".join(f.name for f in flights)
    first = flights[0].log if flights else None
    mission = html.escape(str(first.mission.get("name", ""))) if first else ""
    vehicle = html.escape(str(first.vehicle.get("profile", ""))) if first else ""
    made = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    legend = "".join(f"<span><i style='background:{_FLIGHT_COLORS[k % 6]}'></i>{html.escape(f.name)}</span>"
                     for k, f in enumerate(flights))
    images = "".join(f"<img alt='{html.escape(name)}' src='data:image/png;base64,{base64.b64encode(data).decode()}'>"
                     for name, data in pngs.items())
    scene = json.dumps(scene_data(flights), separators=(",", ":")).replace("</", "<\\/")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>flight review: {html.escape(names)}</title>
<meta name="viewport" content="width=device-width, initial-scale=1"><style>{_CSS}</style></head>
<body>
<h1>Flight review: {html.escape(names)}</h1>
<p class="meta">mission {mission or '?'} &middot; vehicle {vehicle or '?'} &middot; made {made} by flightops {__version__}</p>
<h2>Metrics</h2>
{_metrics_table(metrics)}
<h2>Planned against flown</h2>
<p class="legend"><span><i style="background:#222"></i>planned</span>{legend}<span><i style="background:#2ca02c"></i>targets</span><span><i style="background:#d94d33"></i>obstacles</span> &middot; drag to turn, wheel to zoom</p>
<canvas id="view"></canvas>
<script type="application/json" id="scene-data">{scene}</script>
<h2>Events and failsafes</h2>
{_events_table(flights)}
<h2>Plots</h2>
{images}
<script>{_SCRIPT}</script>
</body></html>
"""
