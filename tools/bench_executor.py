"""Benchmark the flight executor flying a simulated Crazyflie: loop timing, CPU and command latency.

For each rate asked for (100 and 500 Hz by default) this flies ``missions/crazyflie_lab.yaml``
(planned into a temporary folder; ``--duration`` seconds of it, ``--full`` for the whole mission)
with ``--control nlhinf`` over ``crazyflie:udp://127.0.0.1:PORT``. The simulated Crazyflie runs in
a separate process (this file, re-run with ``--serve-peer``), so the two do not share an
interpreter and the CPU shares are honest. Reported per rate:

- the executor's loop: achieved rate (Hz), p50 / p99 / max cycle start lateness (the jitter, ms),
  late cycles (started more than half a period late), p99 time inside one cycle (ms);
- CPU share of one core of the executor's process (its control loop, cflib's threads and the log
  writer) and of the peer's process, over the flight;
- the latency from a command leaving the executor (cflib's ``send_setpoint``, with what goes on the
  wire) to the peer's commander decoding it (its ``decode_observer``), on the host's monotonic clock, which both
  processes share (CLOCK_MONOTONIC): p50 / p99 / max (ms), and how many were matched. A command is
  matched to its decode by what it carries (roll as the float32 degrees on the wire, and the 16-bit
  thrust), in order;
- baselines measured in the same run: the jitter of a bare fixed-rate loop on the same clock with
  an empty body (the machine's own scheduling noise), and half the round trip of cflib's link pings
  on the same connection (what the loopback, cflib and the peer's receive thread cost without the
  executor). The ratios to them are the figures that travel between machines.

With ``--firmware PATH`` each rate is flown twice, against the imitation and against the real
firmware on our physics (:mod:`flightops.sim.crazyflie_firmware`, also in its own process); the
latency is then from ``send_setpoint`` to the datagram leaving the bridge for the firmware's socket
(what the firmware does with it next is its own). ``--load N`` runs N CPU-bound processes beside
the flights (a busy ground station); the bare-loop baseline is measured under the same load.
``--live`` flies each rate once more with ``flightops fly --live`` streaming to rerun's own
receiver (``python -m rerun --save``, in its own process, on this machine), so the loop's jitter
with and without the live view is measured in the same run.

Usage: ``python tools/bench_executor.py [--rates 100,500] [--duration 10 | --full] [--firmware PATH]
[--load N] [--live] [--json]``. Run it with ``nice`` on a shared machine; it flies in real time.
"""

from __future__ import annotations

import argparse
import bisect
import json
import math
import resource
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from flightops.console import Console  # noqa: E402


# --- the peer process ----------------------------------------------------------------------------------
_RPYT = struct.Struct("<fffH")


def serve_peer(start_x: float, start_y: float, firmware: str | None = None) -> int:
    """Serve a simulated Crazyflie (the imitation, or the real firmware on our physics); print ``PORT n``; on
    a line on stdin, print the decodes (the commands reaching the vehicle) as JSON and stop."""
    decodes: list[tuple[float, float, int]] = []
    lock = threading.Lock()

    if firmware:
        from flightops.sim.crazyflie_firmware.bridge import FirmwareCrazyflie

        def forwarded(when: float, datagram: bytes) -> None:  # a legacy RPYT setpoint on its way to the firmware
            if datagram[0] >> 4 == 3 and datagram[0] & 3 == 0 and len(datagram) == 1 + _RPYT.size:
                roll, _pitch, _yaw_rate, thrust = _RPYT.unpack_from(datagram, 1)
                with lock:
                    decodes.append((when, float(np.float32(roll)), int(thrust)))

        peer = FirmwareCrazyflie(firmware, port=0, start=(start_x, start_y), client_observer=forwarded).start()
    else:
        from flightops.sim.crazyflie import SimulatedCrazyflie
        from flightops.sim.crazyflie.setpoint import SetpointKind

        def observe(when: float, setpoint) -> None:
            if setpoint.kind == SetpointKind.ATTITUDE:
                with lock:
                    decodes.append((when, float(np.float32(math.degrees(setpoint.roll))), int(setpoint.thrust_command)))

        peer = SimulatedCrazyflie(port=0, start=(start_x, start_y), decode_observer=observe).start()
    cpu0, wall0 = time.process_time(), time.monotonic()
    print(f"PORT {peer.port}", flush=True)
    sys.stdin.readline()
    cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
    peer.stop()
    with lock:
        print(json.dumps({"decodes": decodes, "cpu_s": cpu, "wall_s": wall, "overruns": peer.overruns,
                          "errors": peer.errors()}), flush=True)
    return 0


class PeerProcess:
    """The simulated Crazyflie (or the real firmware on our physics) in its own process."""

    def __init__(self, start_xy, firmware: str | None = None):
        command = [sys.executable, __file__, f"--serve-peer={start_xy[0]},{start_xy[1]}"]
        if firmware:
            command.append(f"--firmware={firmware}")
        self.process = subprocess.Popen(command, cwd=REPO, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        line = self.process.stdout.readline()
        if not line.startswith("PORT "):
            self.process.kill()
            raise RuntimeError(f"the peer did not start: {line!r}")
        self.port = int(line.split()[1])

    def finish(self) -> dict:
        self.process.stdin.write("stop\n")
        self.process.stdin.flush()
        out = self.process.stdout.readline()
        self.process.wait(timeout=30)
        return json.loads(out)


# --- measurements --------------------------------------------------------------------------------------
def bare_loop_jitter(rate_hz: float, seconds: float) -> dict:
    """The lateness of a fixed-rate loop with an empty body, on the executor's clock."""
    from flightops.fly.clock import MonotonicClock
    from flightops.fly.rate import RateMonitor

    clock, monitor, period = MonotonicClock(), RateMonitor(rate_hz), 1.0 / rate_hz
    deadline = clock.now()
    end = deadline + seconds
    while deadline < end:
        start = clock.now()
        monitor.record(start, deadline, clock.now() - start)
        deadline += period
        clock.sleep_until(deadline)
    timing = monitor.timing()
    return {"jitter_p50_ms": timing.jitter_p50_s * 1e3, "jitter_p99_ms": timing.jitter_p99_s * 1e3,
            "late_cycles": timing.late_cycles, "cycles": timing.cycles}


def match_latencies(sent: list[tuple[float, float, int]], decoded: list[tuple[float, float, int]],
                    window: float = 0.5) -> np.ndarray:
    """Send -> decode delays (s): each decode is paired with the latest send before it that carries the
    same values, after the send paired last (pairs keep their order) and at most ``window`` s earlier.

    Commands repeat exactly (on the ground, in a steady hover), so a dropped one must not shift the
    pairing of the identical ones after it: pairing each decode with the *earliest* matching send
    (a forward scan from the sends) would give every later duplicate one period too much. Sends
    left unpaired were lost on the way. Where the values repeat and the delays exceed one period,
    the pairing is ambiguous; this one gives the smallest delays consistent with the order.
    """
    delays, last = [], -1  # index of the send paired last
    times = [s[0] for s in sent]
    for t_decode, roll_d, thrust_d in decoded:
        k = bisect.bisect_right(times, t_decode) - 1  # the latest send at or before the decode
        while k > last and times[k] >= t_decode - window:
            _, roll, thrust = sent[k]
            if thrust == thrust_d and abs(roll - roll_d) < 1e-4:
                delays.append(t_decode - times[k])
                last = k
                break
            k -= 1
    return np.array(delays)


def cpu_load(processes: int) -> list[subprocess.Popen]:
    """``processes`` CPU-bound processes (busy loops), to stop with :func:`stop_load`."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(processes)]


def stop_load(load: list[subprocess.Popen]) -> None:
    for process in load:
        process.kill()
        process.wait()


def fly_once(setpoints: Path, first, rate: float, duration: float | None, log_dir: Path,
             firmware: str | None = None, live: str | None = None) -> dict:
    from flightops.fly.session import FlightRequest, prepare_flight, run_flight

    peer = PeerProcess(first[:2], firmware)
    try:
        # the shipped bounds: what is measured is what a user flies
        request = FlightRequest(setpoints=str(setpoints), link=f"crazyflie:udp://127.0.0.1:{peer.port}",
                                control="nlhinf", rate_hz=rate, log_dir=str(log_dir), duration=duration, live=live)
        session = prepare_flight(request)
        from cflib.crazyflie.commander import Commander

        original = Commander.send_setpoint
        sent: list[tuple[float, float, int]] = []

        def send_setpoint(commander, roll, pitch, yawrate, thrust):  # stamp what goes on the wire
            sent.append((time.monotonic(), float(np.float32(roll)), int(thrust)))
            original(commander, roll, pitch, yawrate, thrust)

        Commander.send_setpoint = send_setpoint
        usage0, wall0 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
        try:
            report = run_flight(session)
        finally:
            Commander.send_setpoint = original
        usage1, wall = resource.getrusage(resource.RUSAGE_SELF), time.monotonic() - wall0
    finally:
        peer_result = peer.finish()
    cpu = (usage1.ru_utime - usage0.ru_utime) + (usage1.ru_stime - usage0.ru_stime)
    delays = match_latencies(sent, [tuple(d) for d in peer_result["decodes"]])
    timing = report.timing
    ping_half = report.link_stats.get("latency_s", math.nan)
    latency_p50 = float(np.percentile(delays, 50)) if delays.size else math.nan
    return {
        "peer": "firmware" if firmware else "imitation", "live": live is not None,
        "rate_hz": rate, "outcome": report.outcome.name.lower(), "failsafes": [e.failsafe.name for e in report.failsafes],
        "mission_s": report.mission_time_flown, "tracking_rms_m": report.tracking_rms,
        "achieved_rate_hz": timing.achieved_rate_hz, "cycles": timing.cycles, "late_cycles": timing.late_cycles,
        "jitter_p50_ms": timing.jitter_p50_s * 1e3, "jitter_p99_ms": timing.jitter_p99_s * 1e3,
        "jitter_max_ms": timing.jitter_max_s * 1e3, "busy_p99_ms": timing.busy_p99_s * 1e3,
        "executor_cpu_share": cpu / wall, "peer_cpu_share": peer_result["cpu_s"] / peer_result["wall_s"],
        "peer_physics_overruns": peer_result["overruns"],
        "commands_sent": len(sent), "commands_matched": int(delays.size),
        "latency_p50_ms": latency_p50 * 1e3,
        "latency_p99_ms": float(np.percentile(delays, 99)) * 1e3 if delays.size else math.nan,
        "latency_max_ms": float(delays.max()) * 1e3 if delays.size else math.nan,
        "ping_half_rtt_ms": ping_half * 1e3, "state_rate_hz": report.link_stats.get("state_rate_hz", math.nan),
        "latency_vs_half_ping": latency_p50 / ping_half if ping_half and math.isfinite(ping_half) else math.nan,
        "flight_wall_s": wall, "log": report.log_path,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rates", default="100,500", help="outer-loop rates in Hz (default 100,500)")
    parser.add_argument("--duration", type=float, default=10.0, help="seconds of the mission to fly (default 10)")
    parser.add_argument("--full", action="store_true", help="fly the whole mission")
    parser.add_argument("--baseline-seconds", type=float, default=3.0, help="length of the bare-loop baseline")
    parser.add_argument("--firmware", default=None, metavar="PATH",
                        help="also fly against the real Crazyflie firmware (its SITL cf2 binary or folder)")
    parser.add_argument("--load", type=int, default=0, metavar="N", help="CPU-bound processes beside the flights")
    parser.add_argument("--live", action="store_true", help="also fly each rate streaming to a rerun receiver")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--serve-peer", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.serve_peer is not None:
        x, y = (float(v) for v in args.serve_peer.split(","))
        return serve_peer(x, y, args.firmware)

    from flightops.planning.outputs import plan_to_files
    from flightops.setpoints import read_setpoints

    console = Console(args.json)
    rates = [float(r) for r in args.rates.split(",")]
    results = []
    with tempfile.TemporaryDirectory(prefix="bench-executor-") as tmp:
        summary = plan_to_files(str(REPO / "missions" / "crazyflie_lab.yaml"), tmp, console=Console(True))
        setpoints = Path(summary["files"]["setpoints"])
        first = read_setpoints(setpoints).position[0]
        load = cpu_load(args.load)
        receiver = RerunReceiver(Path(tmp)) if args.live else None
        try:
            flights = [(rate, peer, live) for rate in rates
                       for peer in ([None, args.firmware] if args.firmware else [None])
                       for live in ([None, receiver.address] if receiver else [None])]
            for rate, firmware, live in flights:
                flight = _measure(console, setpoints, first, rate, args, Path(tmp) / "logs", firmware, live)
                results.append(flight)
        finally:
            stop_load(load)
            if receiver is not None:
                receiver.stop()
    console.result({"mission": "crazyflie_lab", "duration_s": None if args.full else args.duration,
                    "control": "nlhinf", "load_processes": args.load, "results": results})
    return 0


class RerunReceiver:
    """rerun's own gRPC receiver in a process of its own, saving what it gets into ``folder``."""

    def __init__(self, folder: Path):
        import socket

        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        self.address = f"127.0.0.1:{port}"
        self.process = subprocess.Popen([sys.executable, "-m", "rerun", "--port", str(port), "--save",
                                         str(folder / "live.rrd")], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    return
            time.sleep(0.2)
        raise RuntimeError("rerun's receiver did not start")

    def stop(self) -> None:
        self.process.terminate()
        self.process.wait(timeout=20)


def _measure(console, setpoints, first, rate, args, log_dir, firmware, live=None) -> dict:
    console.say(f"{rate:g} Hz against the {'firmware' if firmware else 'imitation'}"
                f"{', live view on' if live else ''}: bare loop baseline "
                f"({args.baseline_seconds:g} s), then the flight ...")
    baseline = bare_loop_jitter(rate, args.baseline_seconds)
    from flightops.fly.link import LinkError
    from flightops.fly.preflight import PreflightRefused

    try:
        flight = fly_once(setpoints, first, rate, None if args.full else args.duration, log_dir, firmware, live)
    except (LinkError, PreflightRefused) as exc:  # the vehicle never took off: say so, go on with the next
        console.say(f"  refused before take-off: {exc}")
        return {"peer": "firmware" if firmware else "imitation", "rate_hz": rate, "outcome": "refused",
                "error": str(exc), "baseline": baseline}
    flight["baseline"] = baseline
    flight["jitter_p99_vs_bare_loop"] = (flight["jitter_p99_ms"] / baseline["jitter_p99_ms"]
                                         if baseline["jitter_p99_ms"] > 0 else math.nan)
    flight.pop("log")
    console.say(
        f"  {flight['outcome']}{' (' + ', '.join(flight['failsafes']) + ')' if flight['failsafes'] else ''}, mission {flight['mission_s']:.1f} s, rms {flight['tracking_rms_m']:.3f} m; "
        f"loop {flight['achieved_rate_hz']:.1f} Hz, jitter p50 {flight['jitter_p50_ms']:.2f} ms p99 "
        f"{flight['jitter_p99_ms']:.2f} ms (bare loop p99 {baseline['jitter_p99_ms']:.2f} ms), "
        f"{flight['late_cycles']} late of {flight['cycles']}, busy p99 {flight['busy_p99_ms']:.2f} ms")
    console.say(
        f"  CPU: executor process {flight['executor_cpu_share'] * 100:.0f} % of a core, peer "
        f"{flight['peer_cpu_share'] * 100:.0f} %; command -> peer decode p50 {flight['latency_p50_ms']:.2f} ms "
        f"p99 {flight['latency_p99_ms']:.2f} ms max {flight['latency_max_ms']:.2f} ms "
        f"({flight['commands_matched']} of {flight['commands_sent']} matched; half ping RTT "
        f"{flight['ping_half_rtt_ms']:.2f} ms)")
    return flight


if __name__ == "__main__":
    sys.exit(main())
