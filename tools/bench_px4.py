"""Benchmark the flight executor flying PX4: loop rate, state rate, latency, jitter and tracking, per link.

Flies ``missions/paper_sil.yaml`` for the x500 (planned into a temporary folder; ``--duration`` seconds
of it, ``--full`` for the whole mission) with ``flightops fly --control CONTROL --json`` over each link
(pymavlink ``mavlink:``, MAVSDK ``px4:``) against each peer, every peer in its own process
(``flightops sim px4``):

- ``imitation``: our simulated PX4 (:mod:`flightops.sim.px4`);
- ``firmware``: real PX4 SITL on our physics (``flightops sim px4 --firmware BUILD``, with ``--firmware``
  or ``FLIGHTOPS_PX4_SITL``), in lockstep with its simulator link.

Reported per flight, from the flight's own report: the outcome, the executor's achieved loop rate and its
p99 cycle-start jitter, the state rate the link received, the link's latency (pymavlink: half the
TIMESYNC round trip; MAVSDK has no such figure), and the tracking RMS and maximum over the flight. The
imitation's row beside the firmware's is the comparison the figures travel with. ``--load N`` runs N
CPU-bound processes beside the flights (a busy ground station).

Usage: ``python tools/bench_px4.py [--firmware BUILD] [--links mavlink,px4] [--control nlhinf]
[--duration 30 | --full] [--load N] [--json]``. It flies in real time.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def start_peer(spec: Path, port: int, firmware: str | None, log: Path) -> subprocess.Popen:
    """``flightops sim px4`` (the imitation, or ``--firmware``) on ``port``; returns once it serves."""
    command = [sys.executable, "-m", "flightops", "sim", "px4", "--mission", str(spec), "--port", str(port)]
    if firmware:
        command += ["--firmware", firmware]
    out = open(log, "w")
    process = subprocess.Popen(command, cwd=REPO, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    ready = "ready for take-off" if firmware else "simulated PX4"
    deadline = time.monotonic() + (180.0 if firmware else 30.0)
    while ready not in log.read_text(errors="replace"):
        if process.poll() is not None or time.monotonic() > deadline:
            process.kill()
            raise RuntimeError(f"the peer did not start: {log.read_text(errors='replace')[-2000:]}")
        time.sleep(0.2)
    return process


def stop_peer(process: subprocess.Popen) -> None:
    process.terminate()
    try:
        process.wait(timeout=20)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def fly(setpoints: Path, link: str, control: str, duration: float | None, log_dir: Path) -> dict:
    command = [sys.executable, "-m", "flightops", "fly", str(setpoints), "--link", link, "--control", control,
               "--log", str(log_dir), "--json", "--px4-param", "COM_OBL_RC_ACT=4"]
    if duration is not None:
        command += ["--duration", f"{duration:g}"]
    process = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=900)
    if not process.stdout.strip().startswith("{"):
        return {"outcome": f"exit {process.returncode}: {process.stderr.strip().splitlines()[-1:]}"}
    return json.loads(process.stdout)


def figures(report: dict) -> dict:
    loop, link = report.get("loop", {}), report.get("link", {})
    return {"outcome": report.get("outcome"), "loop_hz": loop.get("achieved_rate_hz"),
            "jitter_p99_ms": None if loop.get("jitter_p99_s") is None else loop["jitter_p99_s"] * 1e3,
            "state_hz": link.get("state_rate_hz"),
            "latency_ms": None if link.get("latency_s") is None else link["latency_s"] * 1e3,
            "rms_m": report.get("tracking_rms_m"), "max_m": report.get("tracking_max_m"),
            "flown_s": report.get("mission_time_flown_s")}


def _cell(value, digits=3) -> str:
    if value is None:
        return "-"
    return f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--firmware", default=os.environ.get("FLIGHTOPS_PX4_SITL"), metavar="BUILD",
                        help="a PX4 SITL build folder (default $FLIGHTOPS_PX4_SITL); without it, the imitation only")
    parser.add_argument("--links", default="mavlink,px4", help="links to fly (default mavlink,px4)")
    parser.add_argument("--control", default="nlhinf", help="--control of the flights (default nlhinf)")
    parser.add_argument("--duration", type=float, default=30.0, help="seconds of the mission (default 30)")
    parser.add_argument("--full", action="store_true", help="fly the whole mission")
    parser.add_argument("--load", type=int, default=0, metavar="N", help="CPU-bound processes beside the flights")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    folder = Path(tempfile.mkdtemp(prefix="bench-px4-"))
    spec = folder / "paper_sil_x500.yaml"
    spec.write_text((REPO / "missions" / "paper_sil.yaml").read_text().replace("profile: paper\n",
                                                                              "profile: px4_x500\n"))
    subprocess.run([sys.executable, "-m", "flightops", "plan", str(spec), "-o", str(folder)], cwd=REPO, check=True,
                   capture_output=True)
    setpoints = folder / "paper_sil.setpoints.csv"
    peers = [("imitation", None)] + ([("firmware", args.firmware)] if args.firmware else [])
    load = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.load)]
    rows = []
    try:
        for link_kind in args.links.split(","):
            for name, firmware in peers:
                port = _free_port()
                peer = start_peer(spec, port, firmware, folder / f"{name}-{link_kind}.peer.log")
                try:
                    link = f"px4:udpin://0.0.0.0:{port}" if link_kind == "px4" else f"mavlink:udpin:0.0.0.0:{port}"
                    report = fly(setpoints, link, args.control, None if args.full else args.duration,
                                 folder / f"{name}-{link_kind}")
                finally:
                    stop_peer(peer)
                rows.append({"link": link_kind, "peer": name, **figures(report)})
                print(f"  {link_kind} / {name}: {rows[-1]['outcome']}", file=sys.stderr, flush=True)
    finally:
        for process in load:
            process.kill()
    if args.json:
        print(json.dumps({"control": args.control, "load": args.load, "rows": rows}))
        return 0
    print("| link | peer | result | loop Hz | jitter p99 ms | state Hz | latency ms | RMS m | max m | flown s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['link']} | {r['peer']} | {r['outcome']} | {_cell(r['loop_hz'], 1)} | {_cell(r['jitter_p99_ms'], 2)} | "
              f"{_cell(r['state_hz'], 1)} | {_cell(r['latency_ms'], 2)} | {_cell(r['rms_m'])} | {_cell(r['max_m'])} | "
              f"{_cell(r['flown_s'], 1)} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
