"""`flightops review`: the recording rerun reads back holds the flight, the report its metrics."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flightops.flightlog.synthetic import synthetic_flight

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def reviewed(tmp_path_factory):
    folder = tmp_path_factory.mktemp("review")
    first = synthetic_flight(rate_hz=100.0, seed=1)
    second = synthetic_flight(rate_hz=50.0, seed=2, lag_error=0.08)
    first.write(folder / "alpha.mcap")
    second.write(folder / "beta.mcap")
    result = subprocess.run([sys.executable, "-m", "flightops", "review", str(folder / "alpha.mcap"),
                             str(folder / "beta.mcap"), "-o", str(folder / "both.rrd"), "--report",
                             str(folder / "report"), "--json"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert result.returncode == 0, result.stderr
    return folder, first, second, json.loads(result.stdout)


def _read_rrd(path):
    """Per entity: the temporal rows, and the chunks (rerun's own reader of .rrd files)."""
    import rerun as rr

    reader = rr.chunk.RrdReader(path)
    assert reader.recordings(), "no recording in the .rrd"
    assert reader.blueprints(), "no blueprint in the .rrd"
    rows, chunks, static = {}, {}, set()
    for chunk in reader.stream():
        path_ = chunk.entity_path
        if chunk.is_static:
            static.add(path_)
            continue
        rows[path_] = rows.get(path_, 0) + chunk.num_rows
        chunks.setdefault(path_, []).append(chunk)
    return rows, chunks, static


def _column(chunks, name):
    values, times = [], []
    for chunk in chunks:
        batch = chunk.to_record_batch()
        values.extend(batch.column(batch.schema.get_field_index(name)).to_pylist())
        times.extend(batch.column(batch.schema.get_field_index("mission_time")).cast("int64").to_pylist())
    order = np.argsort(times, kind="stable")
    return [values[k] for k in order], np.array(times)[order] / 1e9


def test_the_recording_holds_both_flights(reviewed):
    folder, first, second, _ = reviewed
    rows, chunks, static = _read_rrd(folder / "both.rrd")
    for name, flight in (("alpha", first), ("beta", second)):
        n = len(flight.state)
        for entity in (f"/plots/position/x/{name}/flown", f"/plots/position/z/{name}/desired",
                       f"/plots/velocity/y/{name}/flown", f"/plots/error/{name}/norm", f"/plots/roll/{name}/measured",
                       f"/plots/thrust/{name}/commanded", f"/flights/{name}/vehicle"):
            assert rows.get(entity) == n, (entity, rows.get(entity), n)
        assert rows[f"/plots/link/rate/{name}"] == len(flight.link)
        assert rows[f"/modes/{name}"] == len(flight.mode)
        assert rows[f"/events/{name}"] == len(flight.mode) + len(flight.events)
        assert f"/flights/{name}/path" in static
        values, t = _column(chunks[f"/plots/position/y/{name}/flown"], "Scalars:scalars")
        np.testing.assert_allclose([v[0] for v in values], flight.state.position[:, 1])
        np.testing.assert_allclose(t, flight.state.t, atol=1e-9)
        error, _ = _column(chunks[f"/plots/error/{name}/norm"], "Scalars:scalars")
        np.testing.assert_allclose([v[0] for v in error], np.linalg.norm(flight.error, axis=1), atol=1e-9)
        translation, _ = _column(chunks[f"/flights/{name}/vehicle"], "Transform3D:translation")
        np.testing.assert_allclose(np.array([v[0] for v in translation]), flight.state.position, atol=1e-5)
        modes, _ = _column(chunks[f"/modes/{name}"], "StateChange:state")
        assert [v[0] for v in modes] == list(flight.mode.mode)
    for entity in ("/world/workspace", "/world/obstacles/pillar/body", "/world/obstacles/pillar/band",
                   "/world/roadmap", "/world/targets", "/world/sensor_spheres", "/world/planned"):
        assert entity in static, entity


def test_metrics_table_and_report(reviewed):
    folder, first, second, printed = reviewed
    report = json.loads((folder / "report" / "metrics.json").read_text())
    assert report["flights"] == printed["flights"]
    alpha, beta = printed["flights"]
    assert alpha["name"] == "alpha" and beta["name"] == "beta"
    for metrics, flight in ((alpha, first), (beta, second)):
        e = flight.error
        t = flight.state.t
        for k, axis in enumerate("xyz"):  # ISE per axis, by an independent sum (midpoint rule)
            mid = 0.5 * (e[1:, k] ** 2 + e[:-1, k] ** 2) @ np.diff(t)
            assert metrics["ise_m2s"][axis] == pytest.approx(mid, rel=1e-9)
        assert metrics["max_error_m"] == pytest.approx(np.linalg.norm(e, axis=1).max())
        assert metrics["targets"]["reached"] == metrics["targets"]["total"] == 4
        assert metrics["failsafes"]["count"] == 1
        assert 0.0 < metrics["coverage"]["efficiency"] < 1.0
        assert metrics["duration_s"] == pytest.approx(t[-1] - t[0])
    assert beta["rms_error_m"] > alpha["rms_error_m"]  # the second flight tracks worse
    for name in ("trajectory.png", "position.png", "error.png", "attitude.png", "link.png"):
        data = (folder / "report" / name).read_bytes()
        assert data.startswith(b"\x89PNG") and len(data) > 10_000


def test_a_flight_that_misses_its_targets(tmp_path):
    """A flight that never holds still at a target reaches none and covers nothing."""
    flight = synthetic_flight(rate_hz=50.0, seed=4)
    from dataclasses import replace

    drift = flight.state.position + np.array([0.5, 0.0, 0.0])
    flight = replace(flight, state=replace(flight.state, position=drift))
    flight.write(tmp_path / "off.mcap")
    from flightops.review import review_logs

    result = review_logs([tmp_path / "off.mcap"], tmp_path / "off.rrd")
    metrics = result.metrics[0]
    assert metrics["targets"]["reached"] == 0 and metrics["coverage"]["efficiency"] == 0.0
    assert metrics["rms_error_m"] > 0.45
    rows, _, _ = _read_rrd(tmp_path / "off.rrd")
    assert rows["/plots/position/x/off/flown"] == len(flight.state)


def test_the_html_report_renders_in_a_real_browser(tmp_path):
    """flightops review --html: one self-contained page; chromium runs its script (the 3D view is
    drawn), shows the metrics and the failsafe, logs no console error, and the screenshot is not
    blank. The same check on a page with a broken script fails, so it can."""
    import matplotlib.image

    from flightops.cli import main
    from flightops.flightlog.synthetic import synthetic_flight
    from tests.browser import load

    log = tmp_path / "flight.mcap"
    synthetic_flight(seed=4).write(log)
    page = tmp_path / "report" / "flight.html"
    assert main(["review", str(log), "-o", str(tmp_path / "flight.rrd"), "--html", str(page)]) == 0
    text = page.read_text()
    assert "http://" not in text.replace("http://www.w3.org", "") and "https://" not in text  # nothing fetched
    result = load(page, tmp_path / "page.png")
    assert 'data-scene-drawn="yes"' in result.dom, "the 3D view's script did not run to its end"
    assert "RMS error (m)" in result.dom and "link quality low: holding position" in result.dom
    assert "class=\"failsafe\"" in result.dom
    assert result.console_errors == [], result.console
    pixels = matplotlib.image.imread(result.screenshot)
    assert pixels.shape[0] >= 2000 and pixels[..., :3].std() > 0.05  # a page, not a blank
    broken = tmp_path / "broken.html"
    broken.write_text(text.replace('JSON.parse(document.getElementById("scene-data").textContent)', 'JSON.parse("{")'))
    failed = load(broken, tmp_path / "broken.png")
    assert failed.console_errors and 'data-scene-drawn="yes"' not in failed.dom
