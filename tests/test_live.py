"""``flightops fly --live``: the flight streamed to a rerun server while it flies.

The server is rerun's own (``python -m rerun --serve-grpc``-style, here ``--save``: it takes the
stream over gRPC and writes what it received to an .rrd), so the stream goes through a real
socket to rerun's real receiver, and the test reads back what arrived.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flightops.errors import InputError
from flightops.review.live import grpc_url
from tests.crazyflie_flights import plan_lab_mission

REPO = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_live_addresses():
    assert grpc_url("127.0.0.1:9876") == "rerun+http://127.0.0.1:9876/proxy"
    assert grpc_url("rerun+http://viewer.lab:9000/proxy") == "rerun+http://viewer.lab:9000/proxy"
    with pytest.raises(InputError, match="--live"):
        grpc_url("not an address")


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    return plan_lab_mission(tmp_path_factory.mktemp("lab"))


def test_a_bad_live_address_is_refused_before_anything_is_written(lab, tmp_path):
    logs = tmp_path / "logs"
    process = subprocess.run([sys.executable, "-m", "flightops", "fly", str(lab.setpoints), "--link", "sim",
                              "--duration", "1", "--log", str(logs), "--live", "nowhere"],
                             cwd=REPO, capture_output=True, text=True, timeout=120)
    assert process.returncode == 2, process.stderr
    assert "--live" in process.stderr and "HOST:PORT" in process.stderr
    assert not logs.exists() or not list(logs.iterdir())


class RerunServer:
    """rerun's own gRPC receiver (``python -m rerun --save FILE``), writing what it receives."""

    def __init__(self, folder: Path):
        self.port, self.saved = _free_port(), folder / "received.rrd"
        self.process = subprocess.Popen([sys.executable, "-m", "rerun", "--port", str(self.port), "--save",
                                         str(self.saved)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                        start_new_session=True)  # a group: the native viewer is its child
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", self.port)) == 0:
                    return
            time.sleep(0.2)
        self.stop()
        pytest.fail(f"rerun's server did not listen on {self.port}")

    def stop(self) -> None:
        """SIGINT to the whole group (``python -m rerun`` runs the native binary as its child, which
        outlived a SIGINT to the wrapper alone: receivers were left running after the suite); the group is
        given 20 s to save and leave, then killed."""
        group = self.process.pid
        try:
            os.killpg(group, signal.SIGINT)
        except ProcessLookupError:
            return
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            self.process.poll()
            try:
                os.killpg(group, 0)  # anyone of the group left?
            except ProcessLookupError:
                break
            time.sleep(0.1)
        else:
            try:
                os.killpg(group, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self.process.wait(timeout=5)

    def rows(self) -> dict[str, int]:
        """Temporal rows received per entity (after :meth:`stop`)."""
        import rerun as rr

        rows: dict[str, int] = {}
        for chunk in rr.chunk.RrdReader(self.saved).stream():
            if not chunk.is_static:
                rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
        return rows


def _flightops(*args: str, timeout: float = 180):
    return subprocess.run([sys.executable, "-m", "flightops", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.timeout(240)
def test_a_flight_streams_live_to_a_rerun_server(lab, tmp_path):
    from flightops.flightlog import read_log

    server = RerunServer(tmp_path)
    try:
        process = _flightops("fly", str(lab.setpoints), "--link", "sim", "--duration", "4", "--log",
                             str(tmp_path / "logs"), "--live", f"127.0.0.1:{server.port}", "--json")
        assert process.returncode == 0, process.stderr
        assert f"live: streaming the flight to rerun+http://127.0.0.1:{server.port}/proxy" in process.stderr
        report = json.loads(process.stdout)
        time.sleep(1.0)
    finally:
        server.stop()
    log = read_log(report["log"])
    rows = server.rows()
    name = "crazyflie_lab"
    # every state the log has reached the viewer, on the review's entity paths
    assert rows.get(f"/flights/{name}/vehicle", 0) == len(log.state)
    assert rows.get(f"/plots/position/z/{name}/flown", 0) == len(log.state)
    assert rows.get(f"/plots/position/z/{name}/desired", 0) == len(log.setpoint)
    assert rows.get(f"/modes/{name}", 0) == len(log.mode)
    assert rows.get(f"/plots/thrust/{name}/commanded", 0) == len(log.command) > 0


@pytest.mark.timeout(240)
def test_a_simulated_flight_goes_to_the_viewer_with_the_review_layout(lab, tmp_path):
    from flightops.flightlog import read_log

    server = RerunServer(tmp_path)
    try:
        process = _flightops("sim", str(lab.setpoints), "--uncertainty", "none", "--log", str(tmp_path / "logs"),
                             "--live", f"127.0.0.1:{server.port}", "--json")
        assert process.returncode == 0, process.stderr
        summary = json.loads(process.stdout)
        time.sleep(1.0)
    finally:
        server.stop()
    rows, log = server.rows(), read_log(summary["log"])
    name = Path(summary["log"]).stem
    from flightops.review.recording import entity_name

    assert rows.get(f"/flights/{entity_name(name)}/vehicle", 0) == len(log.state) > 100


def test_live_needs_what_it_shows(lab, tmp_path):
    process = _flightops("sim", str(lab.setpoints), "--log", "", "--live")
    assert process.returncode == 2 and "--live" in process.stderr
    process = _flightops("montecarlo", "robustness", "missions/paper_sil.yaml", "-o", str(tmp_path / "mc"), "--live")
    assert process.returncode == 2 and "--replay" in process.stderr
    assert not (tmp_path / "mc").exists()
