"""Vehicle-steps per second of the physics core and of the whole closed loop, ours against RotorPy and crazyflow.

    python tools/bench_physics.py [--batch 500] [--seconds 2] [--repeats 3] [--threads 2] [--chunks 1,5,1000]
                                  [--mission-seconds S] [--no-rotorpy] [--no-crazyflow] [--no-closed-loop] [--json]

One run, one protocol for every peer (ours, RotorPy, crazyflow):

- the same batch, the same physics rate (500 Hz), the same warm-up (``WARMUP_STEPS`` steps, at least
  one call of the timed size, so that every JIT compile happens before the clock starts), the same
  number of steps per timing (``--seconds`` x 500) and the best of the same number of timings; results
  are waited for (JAX's ``block_until_ready``) inside the timing;
- **interleaved**: the timings go in rounds, every peer's configuration once per round, so a change of
  the machine's load (it is shared) falls on every peer alike; each keeps its best round;
- **threads**: the issue's "2 cores" is a budget of ``--threads`` (default 2) threads for every peer:
  ours ``VehicleBatch(threads=)`` (numba's parallel loop over the vehicles), RotorPy ``torch.set_num_threads``,
  crazyflow a worker process pinned to that many cores (``os.sched_setaffinity``) with XLA's CPU threads
  limited to match. Each peer is timed at 1 thread and at the budget, and its best counts;
- **chunks**: steps advanced per call. 1 is one physics step per call; 5 is one control period of a
  100 Hz outer loop at 500 Hz physics; 1000 is the whole timing in one call (crazyflow's
  ``jax.lax.scan``, what it is fast at). Ours (``VehicleBatch.advance``) and crazyflow have a multi-step
  call; RotorPy has none (its step is timed per call).

What one step of each peer contains (the fairness of the ratios):

- **ours** (:class:`~flightops.sim.vehicles.VehicleBatch`, float64): Table I gusts (a first-order
  Gauss-Markov force and torque per vehicle, from its own random stream), the inner attitude loop (PX4
  attitude P with tilt priority, rate PID, the mixer with its saturation and yaw priority), rotor
  speeds, eq. 3 integrated by RK4 with rotor lag (asymmetric up/down time constants) and per-vehicle
  mass, inertia and drag, ground contact, hard-landing / tip-over / tumble checks, battery charge, and
  the delay line the sensor reads;
- **RotorPy 3.0.0** ``BatchedMultirotor`` (torch, float64, ``rk4``, ``cmd_motor_speeds``, ``aero=False``):
  the rigid body and first-order rotor lag only: no inner loop, no disturbance, no ground, no checks;
- **crazyflow 0.4.0** ``Sim`` (JAX on the CPU; float32 by default, also timed in float64 with
  ``jax_enable_x64``: the fair comparison with our float64): ``first_principles`` dynamics (thrust and
  torque curves, rotor dynamics, propeller gyroscopic torque, drag) with its ``rk4`` integrator at 500
  Hz, and its Mellinger attitude controller, force/torque-to-rotor mixer and rotor clip at 500 Hz
  (``Control.attitude``, ``attitude_freq=500``), then a floor clip; no disturbance process, no crash
  checks, no battery. One world per vehicle (``n_worlds=N, n_drones=1``), its ``cf21B_500`` vehicle.

Besides the physics, **closed loop**: a Monte Carlo flight as the studies fly it,
:func:`flightops.sim.multi.fly_tables` of ``missions/paper_sil.yaml`` (planned here, seeded) by a batch
of ``--batch`` Table I vehicles, each with its own true obstacles (collisions checked), the NLH∞ outer
loop and its estimator at 100 Hz over the physics at 500 Hz, after the 5 s lead-in hover; its
vehicle-steps are the batch times (lead-in + mission) x 500 Hz, and its time includes drawing the
vehicles and their obstacles. Timed at 1 thread and at the budget (best of ``--repeats``, after a warm-up
flight that compiles and builds the spin filters), with the share of its time inside the compiled calls.

The figures that travel between machines are the ratios (ours / peer), measured in the same run; the
load average is printed beside them.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flightops.sim.randomness import vehicle_rngs  # noqa: E402
from flightops.sim.uncertainty import UncertaintyModel  # noqa: E402
from flightops.sim.vehicles import VehicleBatch  # noqa: E402
from flightops.vehicle import dynamics as dyn  # noqa: E402
from flightops.vehicle.profiles import PROFILES  # noqa: E402

WARMUP_STEPS = 20
#: physics rate of every peer, Hz
RATE = 500.0


class Timed:
    """One peer at one thread count and steps per call: ``prepare()`` (build, warm up), then ``time()``
    (seconds for the timing's steps) once per round."""

    def __init__(self, name: str, threads: int, chunk: int, steps: int, setup, advance, block=lambda s: None,
                 before=lambda: None):
        if steps % chunk:
            raise ValueError(f"{steps} steps per timing are not whole calls of {chunk}")
        self.name, self.threads, self.chunk, self.steps = name, threads, chunk, steps
        self._setup, self._advance, self._block, self._before = setup, advance, block, before
        self.state = None

    def prepare(self) -> None:
        """Build the state and warm up: ``WARMUP_STEPS`` steps rounded up to whole calls (at least one)."""
        self._before()
        self.state = self._setup()
        for _ in range(max(1, -(-WARMUP_STEPS // self.chunk))):
            self.state = self._advance(self.state, self.chunk)
        self._block(self.state)

    def time(self) -> float:
        self._before()
        start = time.perf_counter()
        for _ in range(self.steps // self.chunk):
            self.state = self._advance(self.state, self.chunk)
        self._block(self.state)
        return time.perf_counter() - start


def ours(n: int, steps: int, profile, chunk: int, threads: int, engine: str = "compiled") -> Timed:
    """Our physics step alone (``VehicleBatch.advance``: ``chunk`` steps in one compiled call), the
    vehicles hovering high up (nobody lands mid-run)."""
    def setup():
        batch = VehicleBatch(profile, vehicle_rngs(1, n), dyn.hover_state(profile, [0, 0, 20.0], n), RATE,
                             UncertaintyModel.table1(), engine=engine, threads=threads)
        batch.set_attitude(0.0, 0.0, 0.0, 0.0, True, profile.weight)
        return batch

    def advance(batch, k):
        batch.advance(k)
        return batch

    return Timed("ours" if engine == "compiled" else "ours_numpy", threads, chunk, steps, setup, advance)


def rotorpy(n: int, steps: int, profile, threads: int) -> Timed | None:
    """RotorPy's BatchedMultirotor, one step per call (it has no multi-step call); None without the bench extra."""
    try:
        import torch
        from rotorpy.vehicles.multirotor import BatchedMultirotor, BatchedMultirotorParams
    except Exception:
        return None
    r = profile.rotors
    pos = r.positions
    J = profile.inertia
    params = {"mass": profile.mass, "Ixx": J[0, 0], "Iyy": J[1, 1], "Izz": J[2, 2], "Ixy": J[0, 1], "Ixz": J[0, 2],
              "Iyz": J[1, 2], "num_rotors": 4, "rotor_pos": {f"r{i + 1}": pos[i] for i in range(4)},
              "rotor_directions": np.array([1, -1, 1, -1]), "rI": np.zeros(3), "c_Dx": 0.0, "c_Dy": 0.0, "c_Dz": 0.0,
              "k_eta": r.thrust_coefficient, "k_m": r.thrust_coefficient * r.torque_ratio, "k_d": 0.0, "k_z": 0.0,
              "k_h": 0.0, "k_flap": 0.0, "tau_m": r.time_constant_up, "rotor_speed_min": r.speed_min,
              "rotor_speed_max": r.speed_max, "motor_noise_std": 0.0, "k_w": 1, "k_v": 10, "kp_att": 3000.0,
              "kd_att": 360.0}
    device = torch.device("cpu")
    hover = float(np.sqrt(profile.weight / 4 / r.thrust_coefficient))
    idxs = torch.arange(n)

    def setup():
        bp = BatchedMultirotorParams([params] * n, n, device)
        state = {"x": torch.zeros(n, 3, dtype=torch.double), "v": torch.zeros(n, 3, dtype=torch.double),
                 "q": torch.tensor([[0, 0, 0, 1.0]] * n, dtype=torch.double),
                 "w": torch.zeros(n, 3, dtype=torch.double), "wind": torch.zeros(n, 3, dtype=torch.double),
                 "rotor_speeds": torch.full((n, 4), hover, dtype=torch.double)}
        state["x"][:, 2] = 2.0
        vehicle = BatchedMultirotor(bp, n, state, device, control_abstraction="cmd_motor_speeds", aero=False,
                                    integrator="rk4")
        cmd = {"cmd_motor_speeds": torch.full((n, 4), hover * 1.001, dtype=torch.double)}
        return vehicle, state, cmd

    def advance(s, k):
        vehicle, state, cmd = s
        return vehicle, vehicle.step(state, cmd, 1.0 / RATE, idxs=idxs), cmd

    return Timed("rotorpy", threads, 1, steps, setup, advance, before=lambda: torch.set_num_threads(threads))


class CrazyflowPeer:
    """crazyflow in a worker process of its own (XLA's threads are fixed when JAX starts), pinned to
    ``threads`` cores; it keeps its simulation between the rounds (``Timed``'s interface)."""

    def __init__(self, x64: bool, threads: int, chunk: int, steps: int, worker: "CrazyflowWorker"):
        self.name = f"crazyflow{'64' if x64 else '32'}"
        self.threads, self.chunk, self.steps, self.worker = threads, chunk, steps, worker

    def prepare(self) -> None:
        self.worker.ask({"prepare": self.chunk})

    def time(self) -> float:
        return self.worker.ask({"time": self.chunk})["seconds"]


class CrazyflowWorker:
    def __init__(self, n: int, steps: int, threads: int, x64: bool):
        # crazyflow needs scipy's array API mode, set before scipy is imported (flightops imports it first)
        self.process = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--crazyflow-worker",
                                         json.dumps([n, steps, threads, x64])], stdin=subprocess.PIPE,
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                        env={**os.environ, "SCIPY_ARRAY_API": "1"})
        self.started = self._read()

    def _read(self) -> dict:
        for line in self.process.stdout:
            if line.startswith("{"):
                return json.loads(line)
        raise RuntimeError(f"crazyflow worker exited: {self.process.stderr.read().strip().splitlines()[-1:]}")

    def ask(self, request: dict) -> dict:
        self.process.stdin.write(json.dumps(request) + "\n")
        self.process.stdin.flush()
        answer = self._read()
        if "error" in answer:
            raise RuntimeError(answer["error"])
        return answer

    def close(self) -> None:
        if self.process.poll() is None:
            self.process.stdin.close()
            self.process.wait(timeout=60)


def crazyflow_worker(n: int, steps: int, threads: int, x64: bool) -> None:
    """The worker's loop (this process must not have imported JAX yet): pinned to ``threads`` cores, XLA's
    CPU threads to match; one simulation for every chunk size (it keeps hovering), each size compiled in
    its warm-up. Requests on stdin, one JSON object a line: {"prepare": chunk}, {"time": chunk}."""
    cores = sorted(os.sched_getaffinity(0))[:threads]
    os.sched_setaffinity(0, cores)
    flags = os.environ.get("XLA_FLAGS", "")
    if threads == 1:
        flags += " --xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
    os.environ["XLA_FLAGS"] = flags.strip()
    try:
        import jax
        import jax.numpy as jnp

        jax.config.update("jax_enable_x64", bool(x64))
        from crazyflow.control import Control
        from crazyflow.control.transform import motor_force2rotor_vel
        from crazyflow.dynamics import Dynamics
        from crazyflow.sim import Sim
        from crazyflow.sim.integration import Integrator

        sim = Sim(n_worlds=n, n_drones=1, dynamics=Dynamics.first_principles, control=Control.attitude,
                  integrator=Integrator.rk4, freq=int(RATE), attitude_freq=int(RATE), device="cpu")
        p = sim.data.params
        weight = float(jnp.ravel(p.mass)[0]) * 9.81
        hover = motor_force2rotor_vel(jnp.full((n, 1, 4), weight / 4), p.rpm2thrust)
        states = sim.data.states.replace(pos=sim.data.states.pos.at[..., 2].set(20.0), rotor_vel=hover)
        sim.data = sim.data.replace(states=states)
        sim.attitude_control(jnp.zeros((n, 1, 4)).at[..., 3].set(weight))
    except Exception as error:  # not installed, or JAX cannot run here
        print(json.dumps({"error": f"{type(error).__name__}: {error}"}), flush=True)
        return

    def run(chunk, calls):
        for _ in range(calls):
            sim.step(chunk)
        jax.block_until_ready(sim.data)

    print(json.dumps({"dtype": str(sim.data.states.pos.dtype)}), flush=True)
    for line in sys.stdin:
        request = json.loads(line)
        if "prepare" in request:
            chunk = request["prepare"]
            run(chunk, max(1, -(-WARMUP_STEPS // chunk)))
            print(json.dumps({"ready": chunk}), flush=True)
        else:
            chunk = request["time"]
            start = time.perf_counter()
            run(chunk, steps // chunk)
            seconds = time.perf_counter() - start
            altitude = [float(jnp.min(sim.data.states.pos[..., 2])), float(jnp.max(sim.data.states.pos[..., 2]))]
            print(json.dumps({"seconds": seconds, "altitude": altitude}), flush=True)


def paper_sil_flight(n: int, mission_seconds: float | None, setpoints: str | None = None):
    """The closed-loop peer: (fly, vehicle-steps of a flight of the batch, the mission's duration s);
    ``fly(vehicles, threads)`` flies once and returns (wall time s, share of it in the compiled calls, the
    process's CPU time s)."""
    from flightops.planning.planner import plan
    from flightops.setpoints import read_setpoints
    from flightops.sim import fast_loop
    from flightops.sim.closed_loop import LEAD_IN
    from flightops.sim.multi import fly_tables
    from flightops.vehicle.profiles import get_profile
    from flightops.world import load_mission

    spec = load_mission(ROOT / "missions" / "paper_sil.yaml")
    table = plan(spec).setpoints if setpoints is None else read_setpoints(setpoints)
    if mission_seconds is not None:
        table = table.truncated(mission_seconds)
    profile = get_profile(spec.vehicle.profile)
    vehicle_steps = n * round((LEAD_IN + table.duration) * RATE)
    spent = [0.0]
    call = fast_loop.CompiledLoop._call

    def timed_call(self, *args, **kwargs):
        start = time.perf_counter()
        try:
            return call(self, *args, **kwargs)
        finally:
            spent[0] += time.perf_counter() - start

    def fly(vehicles: int, threads: int) -> tuple[float, float, float]:
        spent[0] = 0.0
        fast_loop.CompiledLoop._call = timed_call
        try:
            cpu = time.process_time()
            start = time.perf_counter()
            fly_tables([table] * vehicles, profile, vehicle_rngs(1, vehicles), uncertainty=UncertaintyModel.table1(),
                       obstacles=spec.obstacles, max_acceleration=spec.vehicle.max_acceleration,
                       arrival_distance=spec.arrival_distance, dwell=spec.dwell_time, max_tilt=spec.vehicle.max_tilt,
                       threads=threads)
            wall = time.perf_counter() - start
            cpu = time.process_time() - cpu
        finally:
            fast_loop.CompiledLoop._call = call
        return wall, spent[0] / wall, cpu

    return fly, vehicle_steps, table.duration


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=500)
    parser.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per physics timing")
    parser.add_argument("--repeats", type=int, default=3, help="timings per figure, in rounds (the best counts)")
    parser.add_argument("--threads", type=int, default=2, help="thread budget of every peer (the cores)")
    parser.add_argument("--chunks", default="1,5,1000", help="steps per call, comma-separated (divide the steps)")
    parser.add_argument("--mission-seconds", type=float, default=None,
                        help="fly only this much of paper_sil in the closed loop (default: all of it)")
    parser.add_argument("--setpoints", help="fly this setpoint file in paper_sil's scene (default: plan paper_sil)")
    parser.add_argument("--vehicle", default="paper")
    parser.add_argument("--no-rotorpy", action="store_true")
    parser.add_argument("--no-crazyflow", action="store_true")
    parser.add_argument("--no-closed-loop", action="store_true")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    parser.add_argument("--crazyflow-worker", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.crazyflow_worker:
        crazyflow_worker(*json.loads(args.crazyflow_worker))
        return
    say = (lambda *a: print(*a, file=sys.stderr)) if args.json else print
    profile = PROFILES[args.vehicle]
    steps, n, repeats = int(round(args.seconds * RATE)), args.batch, args.repeats
    chunks = [int(c) for c in args.chunks.split(",")]
    budgets = sorted({1, args.threads})
    figures = {"batch": n, "vehicle": args.vehicle, "steps_per_timing": steps, "repeats": repeats,
               "warmup_steps": WARMUP_STEPS, "thread_budget": args.threads, "chunks": chunks,
               "load_before": os.getloadavg()[0]}
    peers = [ours(n, steps, profile, chunk, threads) for threads in budgets for chunk in chunks]
    peers += [ours(1, steps, profile, chunks[0], 1), ours(n, steps, profile, chunks[0], 1, engine="numpy")]
    peers[-2].name = "ours_single"
    if not args.no_rotorpy:
        peers += [p for p in (rotorpy(n, steps, profile, t) for t in budgets) if p is not None]
    workers = []
    if not args.no_crazyflow:
        for x64 in (False, True):
            for threads in budgets:
                try:
                    worker = CrazyflowWorker(n, steps, threads, x64)
                except RuntimeError as error:
                    figures.setdefault("crazyflow_errors", []).append(str(error))
                    continue
                if "error" in worker.started:
                    figures.setdefault("crazyflow_errors", []).append(worker.started["error"])
                    worker.close()
                    continue
                workers.append(worker)
                peers += [CrazyflowPeer(x64, threads, chunk, steps, worker) for chunk in chunks]
    try:
        for peer in peers:
            peer.prepare()
        best = {id(peer): float("inf") for peer in peers}
        loads = []
        for _ in range(repeats):  # rounds: every peer once per round
            for peer in peers:
                best[id(peer)] = min(best[id(peer)], peer.time())
            loads.append(os.getloadavg()[0])
    finally:
        for worker in workers:
            worker.close()
    table = {f"{p.name}_t{p.threads}_c{p.chunk}": n * steps / best[id(p)] for p in peers
             if p.name not in ("ours_single", "ours_numpy")}
    single = next(p for p in peers if p.name == "ours_single")
    numpy_ref = next(p for p in peers if p.name == "ours_numpy")
    figures["ours_single"] = steps / best[id(single)]
    figures["ours_batch_numpy"] = n * steps / best[id(numpy_ref)]
    figures["table"] = table

    def best_of(prefix, chunk=None):
        rates = [v for k, v in table.items()
                 if k.startswith(prefix + "_") and (chunk is None or k.endswith(f"_c{chunk}"))]
        return max(rates) if rates else None

    ours_best = best_of("ours")
    figures["ours_batch"] = ours_best
    figures["ours_us_per_vehicle_step_1_thread"] = 1e6 / max(table[f"ours_t1_c{c}"] for c in chunks)
    for peer in ("rotorpy", "crazyflow32", "crazyflow64"):
        theirs = best_of(peer)
        figures[f"{peer}_batch"] = theirs
        figures[f"ratio_ours_to_{peer}"] = None if not theirs else ours_best / theirs
        for chunk in chunks:  # the same chunk on both sides
            o, t = best_of("ours", chunk), best_of(peer, chunk)
            figures[f"ratio_ours_to_{peer}_c{chunk}"] = None if not (o and t) else o / t
    figures["ratio_batch"] = figures["ratio_ours_to_rotorpy"]
    figures["loads"] = loads
    figures["load_after_physics"] = os.getloadavg()[0]
    if not args.no_closed_loop:
        fly, vehicle_steps, duration = paper_sil_flight(n, args.mission_seconds, args.setpoints)
        closed = {threads: [] for threads in budgets}
        for threads in budgets:
            fly(min(n, 8), threads)  # warm-up: compiles, builds the spin filters
        for _ in range(repeats):  # rounds, as the physics
            for threads in budgets:
                closed[threads].append(fly(n, threads))
        figures["closed_loop_mission_s"] = duration
        figures["closed_loop_vehicle_steps"] = vehicle_steps
        for threads, runs in closed.items():
            wall, share, cpu = min(runs)
            figures[f"closed_loop_t{threads}"] = vehicle_steps / wall
            figures[f"closed_loop_t{threads}_compiled_share"] = share
            figures[f"closed_loop_t{threads}_wall_s"] = wall
            figures[f"closed_loop_t{threads}_cpu_s"] = cpu  # what a shared machine's load does not inflate as much
        top = max(budgets, key=lambda t: figures[f"closed_loop_t{t}"])
        figures["closed_loop_batch"] = figures[f"closed_loop_t{top}"]
        figures["closed_loop_threads"] = top
        if figures["rotorpy_batch"]:
            figures["ratio_closed_loop_to_rotorpy"] = figures["closed_loop_batch"] / figures["rotorpy_batch"]
    figures["load_after"] = os.getloadavg()[0]
    if args.json:
        print(json.dumps(figures))
    say(f"protocol: {WARMUP_STEPS} warm-up steps (at least one call), best of {repeats} interleaved rounds of "
        f"{steps} steps at {RATE:.0f} Hz, batch of {n}, for every peer; thread budget {args.threads}; load "
        f"{figures['load_before']:.2f} before, {figures['load_after_physics']:.2f} after the physics")
    say(f"{'vehicle-steps/s':>34} " + " ".join(f"{f'{c} step/call':>14}" for c in chunks))
    for peer in ("ours", "rotorpy", "crazyflow32", "crazyflow64"):
        for threads in budgets:
            row = [table.get(f"{peer}_t{threads}_c{c}") for c in chunks]
            if any(row):
                say(f"{peer + f', {threads} thread(s)':>34} " + " ".join(
                    f"{v:14,.0f}" if v else f"{'-':>14}" for v in row))
    say(f"ours, 1 vehicle: {figures['ours_single']:,.0f}; ours, numpy reference step: "
        f"{figures['ours_batch_numpy']:,.0f} vehicle-steps/s; ours on one thread "
        f"{figures['ours_us_per_vehicle_step_1_thread']:.3f} µs per vehicle-step")
    for peer, name in (("rotorpy", "RotorPy BatchedMultirotor rk4"), ("crazyflow32", "crazyflow rk4 float32"),
                       ("crazyflow64", "crazyflow rk4 float64")):
        if figures[f"{peer}_batch"]:
            same = ", ".join(f"{c}/call {figures[f'ratio_ours_to_{peer}_c{c}']:.2f}" for c in chunks
                             if figures.get(f"ratio_ours_to_{peer}_c{c}"))
            say(f"physics, ours / {name}: {figures[f'ratio_ours_to_{peer}']:.2f} "
                f"(each at its best; same chunk: {same})")
    for error in figures.get("crazyflow_errors", []):
        say(f"crazyflow not measured: {error}")
    if "closed_loop_batch" in figures:
        loop = figures["closed_loop_batch"]

        def flown(t):
            return (f"{t} thread(s) {figures[f'closed_loop_t{t}']:,.0f} in {figures[f'closed_loop_t{t}_wall_s']:.1f} s "
                    f"({figures[f'closed_loop_t{t}_cpu_s']:.1f} s of CPU), "
                    f"{100 * figures[f'closed_loop_t{t}_compiled_share']:.0f} % in compiled calls")

        say(f"closed loop, paper_sil ({figures['closed_loop_mission_s']:.1f} s + 5 s lead-in), batch of {n}, Table I, "
            f"NLH∞ at 100 Hz: {loop:,.0f} vehicle-steps/s at its best (" + ", ".join(flown(t) for t in budgets)
            + f"); load {figures['load_after']:.2f} after")


if __name__ == "__main__":
    main()
