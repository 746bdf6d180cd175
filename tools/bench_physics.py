"""Vehicle-steps per second of the physics core and of the whole closed loop, ours against RotorPy and crazyflow.

    python tools/bench_physics.py [--batch 500] [--seconds 2] [--repeats 3] [--threads 2] [--chunks 1,5,1000]
                                  [--no-rotorpy] [--no-crazyflow] [--json]

One run, one protocol for every peer (ours, RotorPy, crazyflow):

- the same batch, the same physics rate (500 Hz), the same warm-up (``WARMUP_STEPS`` steps, at least
  one call of the timed size, so that every JIT compile happens before the clock starts), the same
  number of steps per timing (``--seconds`` x 500) and the best of the same number of repeats (the
  machine is shared); results are waited for (JAX's ``block_until_ready``) inside the timing;
- **threads**: the issue's "2 cores" is a budget of ``--threads`` (default 2) threads for every peer:
  ours ``VehicleBatch(threads=)`` (numba's parallel loop over the vehicles), RotorPy ``torch.set_num_threads``, crazyflow a worker process pinned
  to that many cores (``os.sched_setaffinity``) with XLA's CPU threads limited to match. Each peer is
  timed at 1 thread and at the budget, and its best counts (RotorPy is faster with one torch thread);
- **chunks**: steps advanced per call. 1 is one physics step per call; 5 is one control period of a
  100 Hz outer loop at 500 Hz physics (the most a closed loop with the controller outside the physics
  can ask for); 1000 is the whole timing in one call (crazyflow's ``jax.lax.scan``, what it is
  fast at). Ours (``VehicleBatch.advance``) and crazyflow have a multi-step call; RotorPy has none (its
  step is timed per call).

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
  ``jax_enable_x64``): ``first_principles`` dynamics (thrust and torque curves, rotor dynamics,
  propeller gyroscopic torque, drag) with its ``rk4`` integrator at 500 Hz, and its Mellinger attitude
  controller, force/torque-to-rotor mixer and rotor clip at 500 Hz (``Control.attitude``,
  ``attitude_freq=500``), then a floor clip; no disturbance process, no crash checks, no battery.
  One world per vehicle (``n_worlds=N, n_drones=1``), its ``cf21B_500`` vehicle.

Besides the physics, **closed loop**: what a Monte Carlo flight costs, :func:`flightops.sim.closed_loop.fly_batch`
with the NLH∞ outer loop and its estimator at 100 Hz over the physics at 500 Hz, Table I uncertainty,
the batch flying a hand-made tour; and the outer loop's share of that time.

The figures that travel between machines are the ratios (ours / peer), measured in the same run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flightops.sim.randomness import vehicle_rngs  # noqa: E402
from flightops.sim.uncertainty import UncertaintyModel  # noqa: E402
from flightops.sim.vehicles import VehicleBatch  # noqa: E402
from flightops.vehicle import dynamics as dyn  # noqa: E402
from flightops.vehicle.profiles import PROFILES  # noqa: E402


WARMUP_STEPS = 20
#: physics rate of every peer, Hz
RATE = 500.0


def best_rate(n: int, steps: int, repeats: int, setup, advance, chunk: int = 1, block=lambda state: None) -> float:
    """Vehicle-steps per second, one protocol for every peer.

    ``setup()`` builds the state; ``advance(state, k)`` advances it ``k`` steps in one call and returns
    it; ``block(state)`` waits for the results (asynchronous peers). Warm-up: ``WARMUP_STEPS`` steps,
    rounded up to whole calls of ``chunk`` steps (at least one, so compiles of that size happen here);
    then the best of ``repeats`` timings of ``steps`` steps in calls of ``chunk``.
    """
    if steps % chunk:
        raise ValueError(f"{steps} steps per timing are not whole calls of {chunk}")
    state = setup()
    for _ in range(max(1, -(-WARMUP_STEPS // chunk))):
        state = advance(state, chunk)
    block(state)
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(steps // chunk):
            state = advance(state, chunk)
        block(state)
        best = min(best, time.perf_counter() - t)
    return n * steps / best


def ours(n: int, steps: int, profile, engine: str = "compiled", repeats: int = 3, chunk: int = 1,
         threads: int = 1) -> float:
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

    return best_rate(n, steps, repeats, setup, advance, chunk)


def closed_loop(n: int, seconds: float, profile, repeats: int = 3, threads: int = 1) -> tuple[float, float]:
    """The NLH∞ closed loop (fly_batch, Table I) on a hand-made tour: (vehicle-steps/s at the physics
    rate, the share of the time in the outer loop and its estimator)."""
    from flightops.control import nlhinf
    from flightops.sim.closed_loop import fly_batch
    from flightops.sim.trajectories import waypoint_tour

    scale = 0.4 if profile.name == "crazyflie21" else 1.0
    waypoints = np.array([[0, 0, 1.5], [1.5, 0, 1.5], [1.5, 1.5, 2.0], [0, 0, 1.5]]) * [scale, scale, 1.0]
    table = waypoint_tour(waypoints, max_speed=scale ** 0.5, max_acceleration=scale ** 0.5, hold=1.5,
                          vehicle=profile.name, mission="bench")
    seconds = min(seconds, table.duration)
    keep = int(seconds * table.meta.rate_hz) + 1
    table = dataclasses.replace(table, **{k: getattr(table, k)[:keep] for k in ("t", "position", "velocity",
                                                                                "acceleration", "yaw", "target")})
    spent = [0.0]
    update = nlhinf.NLHinfBatch.update

    def timed(self, *args, **kwargs):
        t = time.perf_counter()
        try:
            return update(self, *args, **kwargs)
        finally:
            spent[0] += time.perf_counter() - t

    fly_batch([table], profile, vehicle_rngs(1, 1), "nlhinf", UncertaintyModel.table1(), lead_in=0.0,
              threads=threads)  # warm-up
    best, share = float("inf"), 0.0
    nlhinf.NLHinfBatch.update = timed
    try:
        for _ in range(repeats):
            spent[0] = 0.0
            t = time.perf_counter()
            fly_batch([table] * n, profile, vehicle_rngs(1, n), "nlhinf", UncertaintyModel.table1(), lead_in=0.0,
                      threads=threads)
            wall = time.perf_counter() - t
            if wall < best:
                best, share = wall, spent[0] / wall
    finally:
        nlhinf.NLHinfBatch.update = update
    return n * (table.duration * 500.0) / best, share


def rotorpy(n: int, steps: int, profile, repeats: int = 3, threads: int = 1) -> float | None:
    """RotorPy's BatchedMultirotor under the same protocol, one step per call (it has no multi-step call);
    None without the bench extra."""
    try:
        import torch
        from rotorpy.vehicles.multirotor import BatchedMultirotor, BatchedMultirotorParams
    except Exception:
        return None
    torch.set_num_threads(threads)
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
    bp = BatchedMultirotorParams([params] * n, n, device)
    hover = float(np.sqrt(profile.weight / 4 / r.thrust_coefficient))
    state = {"x": torch.zeros(n, 3, dtype=torch.double), "v": torch.zeros(n, 3, dtype=torch.double),
             "q": torch.tensor([[0, 0, 0, 1.0]] * n, dtype=torch.double), "w": torch.zeros(n, 3, dtype=torch.double),
             "wind": torch.zeros(n, 3, dtype=torch.double),
             "rotor_speeds": torch.full((n, 4), hover, dtype=torch.double)}
    state["x"][:, 2] = 2.0
    vehicle = BatchedMultirotor(bp, n, state, device, control_abstraction="cmd_motor_speeds", aero=False,
                                integrator="rk4")
    cmd = {"cmd_motor_speeds": torch.full((n, 4), hover * 1.001, dtype=torch.double)}
    idxs = torch.arange(n)
    return best_rate(n, steps, repeats, lambda: state, lambda s, k: vehicle.step(s, cmd, 1.0 / RATE, idxs=idxs))


def crazyflow_worker(n: int, steps: int, repeats: int, threads: int, x64: bool, chunks: list[int]) -> dict:
    """crazyflow timed in this process, which must not have imported JAX yet: pinned to ``threads`` cores,
    XLA's CPU threads to match. {chunk: vehicle-steps/s}, or {"error": why}."""
    import os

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
    except Exception as error:  # not installed, or JAX cannot run here
        return {"error": f"{type(error).__name__}: {error}"}

    def setup():
        sim = Sim(n_worlds=n, n_drones=1, dynamics=Dynamics.first_principles, control=Control.attitude,
                  integrator=Integrator.rk4, freq=int(RATE), attitude_freq=int(RATE), device="cpu")
        p = sim.data.params
        weight = float(jnp.ravel(p.mass)[0]) * 9.81
        hover = motor_force2rotor_vel(jnp.full((n, 1, 4), weight / 4), p.rpm2thrust)
        states = sim.data.states.replace(pos=sim.data.states.pos.at[..., 2].set(20.0), rotor_vel=hover)
        sim.data = sim.data.replace(states=states)
        sim.attitude_control(jnp.zeros((n, 1, 4)).at[..., 3].set(weight))
        return sim

    def advance(sim, k):
        sim.step(k)
        return sim

    def block(sim):
        jax.block_until_ready(sim.data)

    out = {"threads": threads, "x64": bool(x64), "rates": {}}
    sim = setup()  # one simulation for every chunk size (it keeps hovering); each size compiles in its warm-up
    for chunk in chunks:
        out["rates"][str(chunk)] = best_rate(n, steps, repeats, lambda: sim, advance, chunk, block)
    out["dtype"] = str(sim.data.states.pos.dtype)
    out["altitude"] = [float(jnp.min(sim.data.states.pos[..., 2])), float(jnp.max(sim.data.states.pos[..., 2]))]
    return out


def crazyflow(n: int, steps: int, repeats: int, threads: int, x64: bool, chunks: list[int]) -> dict:
    """:func:`crazyflow_worker` in a fresh process (XLA's threads are fixed when JAX starts)."""
    import subprocess

    cmd = [sys.executable, str(Path(__file__).resolve()), "--crazyflow-worker",
           json.dumps([n, steps, repeats, threads, x64, chunks])]
    # crazyflow needs scipy's array API mode, set before scipy is imported (flightops imports it first)
    done = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "SCIPY_ARRAY_API": "1"})
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if done.returncode or not lines:
        return {"error": f"worker exited {done.returncode}: {done.stderr.strip().splitlines()[-1:]}"}
    return json.loads(lines[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=500)
    parser.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per timing")
    parser.add_argument("--repeats", type=int, default=3, help="timings per figure (the best counts)")
    parser.add_argument("--threads", type=int, default=2, help="thread budget of every peer (the cores)")
    parser.add_argument("--chunks", default="1,5,1000", help="steps per call, comma-separated (divide the steps)")
    parser.add_argument("--vehicle", default="paper")
    parser.add_argument("--no-rotorpy", action="store_true")
    parser.add_argument("--no-crazyflow", action="store_true")
    parser.add_argument("--no-closed-loop", action="store_true")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    parser.add_argument("--crazyflow-worker", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.crazyflow_worker:
        print(json.dumps(crazyflow_worker(*json.loads(args.crazyflow_worker))))
        return
    say = (lambda *a: print(*a, file=sys.stderr)) if args.json else print
    profile = PROFILES[args.vehicle]
    steps, n, repeats = int(args.seconds * RATE), args.batch, args.repeats
    chunks = [int(c) for c in args.chunks.split(",")]
    budgets = sorted({1, args.threads})
    load = os.getloadavg()
    figures = {"batch": n, "vehicle": args.vehicle, "steps_per_timing": steps, "repeats": repeats,
               "warmup_steps": WARMUP_STEPS, "thread_budget": args.threads, "chunks": chunks,
               "load_before": load[0]}
    # ours: 1 vehicle and the batch, at each thread count and chunk; the numpy reference once
    table = {}
    for threads in budgets:
        for chunk in chunks:
            table[f"ours_t{threads}_c{chunk}"] = ours(n, steps, profile, repeats=repeats, chunk=chunk, threads=threads)
    figures["ours_single"] = ours(1, steps, profile, repeats=repeats, chunk=chunks[0])
    figures["ours_batch_numpy"] = ours(n, steps, profile, engine="numpy", repeats=repeats, chunk=chunks[0])
    if not args.no_closed_loop:
        for threads in budgets:
            loop, share = closed_loop(n, args.seconds * 5, profile, repeats=repeats, threads=threads)
            figures[f"closed_loop_t{threads}"] = loop
            if loop >= figures.get("closed_loop_batch", 0.0):
                figures.update(closed_loop_batch=loop, closed_loop_outer_share=share, closed_loop_threads=threads)
    if not args.no_rotorpy:
        for threads in budgets:
            rate = rotorpy(n, steps, profile, repeats, threads)
            if rate is not None:
                table[f"rotorpy_t{threads}_c1"] = rate
        figures["rotorpy_single"] = rotorpy(1, steps, profile, repeats, 1)
    if not args.no_crazyflow:
        for x64 in (False, True):
            for threads in budgets:
                got = crazyflow(n, steps, repeats, threads, x64, chunks)
                if "error" in got:
                    figures.setdefault("crazyflow_errors", []).append(got["error"])
                    continue
                for chunk, rate in got["rates"].items():
                    table[f"crazyflow{'64' if x64 else '32'}_t{threads}_c{chunk}"] = rate
    figures["table"] = table
    figures["load_after"] = os.getloadavg()[0]

    def best(prefix, chunk=None):
        rates = [v for k, v in table.items()
                 if k.startswith(prefix + "_") and (chunk is None or k.endswith(f"_c{chunk}"))]
        return max(rates) if rates else None

    ours_best = best("ours")
    figures["ours_batch"] = ours_best
    for peer in ("rotorpy", "crazyflow32", "crazyflow64"):
        theirs = best(peer)
        figures[f"{peer}_batch"] = theirs
        figures[f"ratio_ours_to_{peer}"] = None if not theirs else ours_best / theirs
        for chunk in chunks:  # the same chunk on both sides
            o, t = best("ours", chunk), best(peer, chunk)
            figures[f"ratio_ours_to_{peer}_c{chunk}"] = None if not (o and t) else o / t
    figures["rotorpy_batch"] = best("rotorpy")
    figures["ratio_batch"] = figures["ratio_ours_to_rotorpy"]
    if "closed_loop_batch" in figures and figures["rotorpy_batch"]:
        figures["ratio_closed_loop_to_rotorpy"] = figures["closed_loop_batch"] / figures["rotorpy_batch"]
    if args.json:
        print(json.dumps(figures))
    say(f"protocol: {WARMUP_STEPS} warm-up steps (at least one call), best of {repeats} timings of {steps} steps "
        f"at {RATE:.0f} Hz, batch of {n}, for every peer; thread budget {args.threads}; load {load[0]:.2f} before, "
        f"{figures['load_after']:.2f} after")
    say(f"{'vehicle-steps/s':>34} " + " ".join(f"{f'{c} step/call':>14}" for c in chunks))
    for peer in ("ours", "rotorpy", "crazyflow32", "crazyflow64"):
        for threads in budgets:
            row = [table.get(f"{peer}_t{threads}_c{c}") for c in chunks]
            if any(row):
                say(f"{peer + f', {threads} thread(s)':>34} " + " ".join(
                    f"{v:14,.0f}" if v else f"{'-':>14}" for v in row))
    say(f"ours, 1 vehicle: {figures['ours_single']:,.0f}; ours, numpy reference step: "
        f"{figures['ours_batch_numpy']:,.0f} vehicle-steps/s")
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
        loop, share = figures["closed_loop_batch"], figures["closed_loop_outer_share"]
        say(f"ours, NLH∞ closed loop, batch of {n}: {loop:,.0f} vehicle-steps/s at its best ("
            + ", ".join(f"{t} thread(s) {figures[f'closed_loop_t{t}']:,.0f}" for t in budgets)
            + f"; outer loop and estimator {100 * share:.0f} % of its time; a 120 s mission at 500 Hz: "
            f"{n * 60000 / loop:.1f} s)")


if __name__ == "__main__":
    main()
