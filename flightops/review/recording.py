"""A rerun recording of one or more flights, built with the columnar API (``send_columns``).

Entity layout (``F`` is a flight's name, ``A`` an axis x/y/z):

- ``world/workspace`` (box), ``world/obstacles/NAME/body`` (the fitted ellipse extruded to the
  obstacle's top, a mesh), ``world/obstacles/NAME/band`` (the +-2 sigma outlines at the ground
  and the top), ``world/roadmap`` (edges), ``world/targets`` (points) and
  ``world/sensor_spheres`` (R_s), ``world/planned`` (the planned trajectory): static;
- ``flights/F/path``: the flown path coloured by tracking error (static), ``flights/F/vehicle``:
  the vehicle's pose over time (a Transform3D per state, with a body box and axes);
- ``plots/position/A/F/{flown,desired}``, ``plots/velocity/A/F/{flown,desired}``,
  ``plots/error/F/{norm,x,y,z}``, ``plots/thrust/F/{commanded,measured}``,
  ``plots/roll|pitch/F/{commanded,measured}``, ``plots/link/rate/F``, ``plots/link/latency/F``;
- ``modes/F`` (StateChange: the flight mode), ``events/F`` (TextLog).

Every time series is on the ``mission_time`` timeline (a duration, s), so flights of different
days overlay.
"""

from __future__ import annotations

import re

import numpy as np
import rerun as rr

from flightops.flightlog.plan_geometry import BAND_SIGMAS, PlanGeometry
from flightops.flightlog.scene import box_edges
from flightops.review.analysis import FlightAnalysis

TIMELINE = "mission_time"
#: Distinct colours for overlaid flights (RGB).
FLIGHT_COLORS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75))
DESIRED_COLOR = (120, 120, 120)
MAX_PATH_SEGMENTS = 5000


def entity_name(name: str) -> str:
    """A flight name usable as one entity-path part."""
    return re.sub(r"[^A-Za-z0-9_-]", "_", name) or "flight"


def _time(t: np.ndarray) -> list:
    return [rr.TimeColumn(TIMELINE, duration=np.asarray(t, dtype=float))]


def _scalars(rec: rr.RecordingStream, path: str, t: np.ndarray, values: np.ndarray, name: str, color,
             width: float = 1.5) -> None:
    rec.log(path, rr.SeriesLines(names=name, colors=[color], widths=width), static=True)
    rec.send_columns(path, indexes=_time(t), columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)))


def _prism(outline: np.ndarray, top: float) -> tuple[np.ndarray, np.ndarray]:
    """A closed polygon (n+1, 2) extruded from z = 0 to ``top``: vertices and triangles."""
    ring = outline[:-1]
    n = len(ring)
    bottom = np.column_stack([ring, np.zeros(n)])
    upper = np.column_stack([ring, np.full(n, top)])
    centre_b = np.array([[*ring.mean(axis=0), 0.0]])
    centre_t = np.array([[*ring.mean(axis=0), top]])
    vertices = np.vstack([bottom, upper, centre_b, centre_t])
    k = np.arange(n)
    k1 = (k + 1) % n
    sides = np.vstack([np.column_stack([k, k1, n + k1]), np.column_stack([k, n + k1, n + k])])
    caps = np.vstack([np.column_stack([np.full(n, 2 * n), k1, k]), np.column_stack([np.full(n, 2 * n + 1), n + k, n + k1])])
    return vertices, np.vstack([sides, caps]).astype(np.uint32)


def log_plan(rec: rr.RecordingStream, geometry: PlanGeometry, root: str = "world") -> None:
    """The plan's static scene under ``root``."""
    edges = box_edges(geometry.workspace_lower, geometry.workspace_upper).reshape(-1, 2, 3)
    rec.log(f"{root}/workspace", rr.LineStrips3D(edges, colors=[(160, 160, 160)], radii=0.01), static=True)
    for obstacle in geometry.obstacles:
        name = entity_name(obstacle.name)
        vertices, triangles = _prism(obstacle.outline(), obstacle.top)
        rec.log(f"{root}/obstacles/{name}/body", rr.Mesh3D(vertex_positions=vertices, triangle_indices=triangles,
                                                          albedo_factor=(217, 77, 51, 200)), static=True)
        band = BAND_SIGMAS * obstacle.sigma
        strips = []
        for grow in (-band, band):
            ring = obstacle.outline(grow)
            for z in (0.0, obstacle.top):
                strips.append(np.column_stack([ring, np.full(len(ring), z)]))
        rec.log(f"{root}/obstacles/{name}/band", rr.LineStrips3D(strips, colors=[(217, 77, 51, 120)], radii=0.005),
                static=True)
    if len(geometry.edges):
        segments = geometry.nodes[geometry.edges]  # (m, 2, 3)
        rec.log(f"{root}/roadmap", rr.LineStrips3D(segments, colors=[(110, 110, 220, 90)], radii=0.003), static=True)
        rec.log(f"{root}/roadmap/nodes", rr.Points3D(geometry.nodes, radii=0.015, colors=[(110, 110, 220)]),
                static=True)
    if len(geometry.targets):
        labels = [f"T{k}" for k in range(len(geometry.targets))]
        rec.log(f"{root}/targets", rr.Points3D(geometry.targets, radii=0.05, colors=[(40, 170, 70)], labels=labels),
                static=True)
        if geometry.sensor_radius > 0:
            rec.log(f"{root}/sensor_spheres", rr.Ellipsoids3D(
                centers=geometry.targets, half_sizes=np.full((len(geometry.targets), 3), geometry.sensor_radius),
                colors=[(40, 170, 70, 40)], fill_mode=rr.components.FillMode.MajorWireframe), static=True)
    if len(geometry.trajectory) > 1:
        rec.log(f"{root}/planned", rr.LineStrips3D([geometry.trajectory], colors=[(25, 100, 255)], radii=0.01),
                static=True)


def _error_colors(error_norm: np.ndarray, scale: float) -> np.ndarray:
    """Green (0) to yellow to red (>= scale) per segment, RGB uint8."""
    error_norm = np.nan_to_num(np.asarray(error_norm, dtype=float), nan=0.0)
    x = np.clip(error_norm / scale if scale > 0 else np.zeros_like(error_norm), 0.0, 1.0)
    r = np.clip(2.0 * x, 0.0, 1.0)
    g = np.clip(2.0 * (1.0 - x), 0.0, 1.0)
    return (np.column_stack([r, g, np.zeros_like(x)]) * 255).astype(np.uint8)


def log_flight(rec: rr.RecordingStream, flight: FlightAnalysis, color) -> None:
    """One flight's path, pose, time series, modes and events."""
    name = entity_name(flight.name)
    log = flight.log
    state, setpoint, command, link = log.state, log.setpoint, log.command, log.link
    t = state.t
    if len(state):
        # The flown path, coloured by tracking error, decimated to at most MAX_PATH_SEGMENTS.
        step = max(1, int(np.ceil((len(t) - 1) / MAX_PATH_SEGMENTS)))
        points = state.position[::step]
        if len(points) > 1:
            segments = np.stack([points[:-1], points[1:]], axis=1)
            e = flight.error_norm[::step][:-1] if flight.error_norm is not None else np.zeros(len(segments))
            rec.log(f"flights/{name}/path", rr.LineStrips3D(segments, colors=_error_colors(e, flight.error_scale),
                                                            radii=0.012), static=True)
        q = state.quaternion_wxyz
        rec.log(f"flights/{name}/vehicle/body", rr.Boxes3D(half_sizes=[[0.12, 0.12, 0.03]], colors=[color]),
                static=True)
        rec.log(f"flights/{name}/vehicle", rr.TransformAxes3D(axis_length=0.25), static=True)
        rec.send_columns(f"flights/{name}/vehicle", indexes=_time(t),
                         columns=rr.Transform3D.columns(translation=state.position,
                                                        quaternion=np.column_stack([q[:, 1:], q[:, :1]])))
        for k, axis in enumerate("xyz"):
            _scalars(rec, f"plots/position/{axis}/{name}/flown", t, state.position[:, k], f"{flight.name} {axis}", color)
            _scalars(rec, f"plots/velocity/{axis}/{name}/flown", t, state.velocity[:, k], f"{flight.name} v{axis}",
                     color)
        roll, pitch = flight.roll_pitch
        _scalars(rec, f"plots/roll/{name}/measured", t, roll, f"{flight.name} roll", color)
        _scalars(rec, f"plots/pitch/{name}/measured", t, pitch, f"{flight.name} pitch", color)
        if np.isfinite(state.thrust).any():
            _scalars(rec, f"plots/thrust/{name}/measured", t, state.thrust, f"{flight.name} thrust", color)
    if len(setpoint):
        for k, axis in enumerate("xyz"):
            _scalars(rec, f"plots/position/{axis}/{name}/desired", setpoint.t, setpoint.position[:, k],
                     f"{flight.name} {axis} desired", DESIRED_COLOR, 1.0)
            _scalars(rec, f"plots/velocity/{axis}/{name}/desired", setpoint.t, setpoint.velocity[:, k],
                     f"{flight.name} v{axis} desired", DESIRED_COLOR, 1.0)
    if flight.error is not None:
        _scalars(rec, f"plots/error/{name}/norm", t, flight.error_norm, f"{flight.name} |e|", color, 2.0)
        for k, axis in enumerate("xyz"):
            _scalars(rec, f"plots/error/{name}/{axis}", t, flight.error[:, k], f"{flight.name} e{axis}", color, 0.8)
    if len(command):
        dim = tuple(int(c * 0.6) for c in color)
        _scalars(rec, f"plots/thrust/{name}/commanded", command.t, command.thrust, f"{flight.name} thrust cmd", dim)
        _scalars(rec, f"plots/roll/{name}/commanded", command.t, command.roll, f"{flight.name} roll cmd", dim)
        _scalars(rec, f"plots/pitch/{name}/commanded", command.t, command.pitch, f"{flight.name} pitch cmd", dim)
    if len(link):
        _scalars(rec, f"plots/link/rate/{name}", link.t, link.rate_hz, f"{flight.name} rate (Hz)", color)
        _scalars(rec, f"plots/link/latency/{name}", link.t, link.latency_s, f"{flight.name} latency (s)", color)
    if flight.state_delay is not None:
        _scalars(rec, f"plots/link/state_delay/{name}", flight.state_delay[0], flight.state_delay[1],
                 f"{flight.name} state delay (s)", color)
    if len(log.mode):
        rec.send_columns(f"modes/{name}", indexes=_time(log.mode.t),
                         columns=rr.StateChange.columns(state=[str(m) for m in log.mode.mode]))
    if len(log.events):
        levels = {0: "TRACE", 1: "DEBUG", 2: "INFO", 3: "WARN", 4: "ERROR", 5: "CRITICAL"}
        rec.send_columns(f"events/{name}", indexes=_time(log.events.t), columns=rr.TextLog.columns(
            text=[f"[{k}] {x}" for k, x in zip(log.events.kind, log.events.text)],
            level=[levels.get(int(v), "INFO") for v in log.events.level]))


def open_recording(blueprint, rrd_path=None, *, spawn: bool = False, recording_id: str | None = None,
                   viewer: str | None = None) -> "rr.RecordingStream":
    """A review's recording stream (a single flight's or a fleet's) with ``blueprint``, sending to an ``.rrd``
    file and/or a viewer started for it (``spawn``) and/or one already open (``viewer``: HOST:PORT or a rerun
    gRPC URL), its world ENU (z up)."""
    from flightops.review.live import grpc_url

    rec = rr.RecordingStream("flightops_review", recording_id=recording_id, send_properties=False)
    sinks = []
    if spawn:
        rec.spawn(connect=False)
        sinks.append(rr.GrpcSink())
    if viewer is not None:
        sinks.append(rr.GrpcSink(grpc_url(viewer)))
    if rrd_path is not None:
        sinks.append(rr.FileSink(str(rrd_path)))
    rec.set_sinks(*sinks, default_blueprint=blueprint)
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    return rec


def write_recording(flights: list[FlightAnalysis], rrd_path=None, *, spawn: bool = False,
                    recording_id: str | None = None, viewer: str | None = None) -> None:
    """Send the flights and their plans, with the review blueprint, to an ``.rrd`` file and/or a
    viewer started for them (``spawn``) and/or a viewer already open (``viewer``: HOST:PORT or a
    rerun gRPC URL). The file is complete when this returns."""
    from flightops.review.blueprint import build_blueprint

    rec = open_recording(build_blueprint(has_link=any(len(f.log.link) or f.state_delay is not None for f in flights)),
                         rrd_path, spawn=spawn, recording_id=recording_id, viewer=viewer)
    seen: dict[str, str] = {}
    for flight in flights:
        if flight.geometry is None:
            continue
        key = flight.plan_hash or flight.name
        if not seen:
            log_plan(rec, flight.geometry, "world")
            seen[key] = "world"
        elif key not in seen:
            seen[key] = f"world/{entity_name(flight.name)}"
            log_plan(rec, flight.geometry, seen[key])
    for k, flight in enumerate(flights):
        log_flight(rec, flight, FLIGHT_COLORS[k % len(FLIGHT_COLORS)])
    rec.flush()
    rec.disconnect()
