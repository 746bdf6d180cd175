"""Vehicle-steps per second of the physics core and of the whole closed loop, ours against RotorPy.

    python tools/bench_physics.py [--batch 500] [--seconds 2] [--repeats 3] [--no-rotorpy] [--json]

Measures, in one run and under one protocol (every peer gets the same warm-up, the same number of
steps per timing and the same repeats; the best repeat counts, the machine being shared):

- **physics**: our VehicleBatch step (gusts, inner attitude loop, RK4 at 500 Hz, ground, crash checks,
  battery) for 1 vehicle and for the batch with the compiled (numba) step, and the batch with the
  numpy reference step; RotorPy's BatchedMultirotor (torch, one thread, rk4, cmd_motor_speeds) on
  the same batch;
- **closed loop**: what a Monte Carlo flight costs, :func:`flightops.sim.closed_loop.fly_batch` with
  the NLH∞ outer loop and its estimator at 100 Hz over the physics at 500 Hz, Table I uncertainty,
  the batch flying a hand-made tour; and the outer loop's share of that time.

The figures that travel between machines are the ratios (closed loop / physics, ours / RotorPy).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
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


def best_rate(n: int, steps: int, repeats: int, setup, step) -> float:
    """Vehicle-steps per second: ``setup()`` builds the state, ``WARMUP_STEPS`` calls of ``step(state)``
    warm it up (compilation, caches), then the best of ``repeats`` timings of ``steps`` calls."""
    state = setup()
    for _ in range(WARMUP_STEPS):
        state = step(state)
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(steps):
            state = step(state)
        best = min(best, time.perf_counter() - t)
    return n * steps / best


def ours(n: int, steps: int, profile, engine: str = "compiled", repeats: int = 3) -> float:
    """Our physics step alone, the vehicles hovering high up (nobody lands mid-run)."""
    def setup():
        batch = VehicleBatch(profile, vehicle_rngs(1, n), dyn.hover_state(profile, [0, 0, 20.0], n), 500.0,
                             UncertaintyModel.table1(), engine=engine)
        batch.set_attitude(0.0, 0.0, 0.0, 0.0, True, profile.weight)
        return batch

    def step(batch):
        batch.step()
        return batch

    return best_rate(n, steps, repeats, setup, step)


def closed_loop(n: int, seconds: float, profile, repeats: int = 3) -> tuple[float, float]:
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

    fly_batch([table], profile, vehicle_rngs(1, 1), "nlhinf", UncertaintyModel.table1(), lead_in=0.0)  # warm-up
    best, share = float("inf"), 0.0
    nlhinf.NLHinfBatch.update = timed
    try:
        for _ in range(repeats):
            spent[0] = 0.0
            t = time.perf_counter()
            fly_batch([table] * n, profile, vehicle_rngs(1, n), "nlhinf", UncertaintyModel.table1(), lead_in=0.0)
            wall = time.perf_counter() - t
            if wall < best:
                best, share = wall, spent[0] / wall
    finally:
        nlhinf.NLHinfBatch.update = update
    return n * (table.duration * 500.0) / best, share


def rotorpy(n: int, steps: int, profile, repeats: int = 3) -> float | None:
    """RotorPy's BatchedMultirotor under the same protocol (None without the bench extra)."""
    try:
        import torch
        from rotorpy.vehicles.multirotor import BatchedMultirotor, BatchedMultirotorParams
    except Exception:
        return None
    torch.set_num_threads(1)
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
    return best_rate(n, steps, repeats, lambda: state, lambda s: vehicle.step(s, cmd, 0.002, idxs=idxs))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=500)
    parser.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per timing")
    parser.add_argument("--repeats", type=int, default=3, help="timings per figure (the best counts)")
    parser.add_argument("--vehicle", default="paper")
    parser.add_argument("--no-rotorpy", action="store_true")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = parser.parse_args()
    profile = PROFILES[args.vehicle]
    steps, n, repeats = int(args.seconds * 500), args.batch, args.repeats
    figures = {"batch": n, "vehicle": args.vehicle, "steps_per_timing": steps, "repeats": repeats,
               "ours_single": ours(1, steps, profile, repeats=repeats),
               "ours_batch": ours(n, steps, profile, repeats=repeats),
               "ours_batch_numpy": ours(n, steps, profile, engine="numpy", repeats=repeats)}
    loop, share = closed_loop(n, args.seconds * 5, profile, repeats=repeats)
    figures.update(closed_loop_batch=loop, closed_loop_outer_share=share)
    rp_one = None if args.no_rotorpy else rotorpy(1, steps, profile, repeats)
    rp_many = None if args.no_rotorpy else rotorpy(n, steps, profile, repeats)
    figures.update(rotorpy_single=rp_one, rotorpy_batch=rp_many,
                   ratio_batch=None if not rp_many else figures["ours_batch"] / rp_many,
                   ratio_closed_loop_to_rotorpy=None if not rp_many else loop / rp_many)
    if args.json:
        print(json.dumps(figures))
        return
    many = figures["ours_batch"]
    print(f"protocol: {WARMUP_STEPS} warm-up steps, best of {repeats} timings of {steps} steps, for every peer")
    print(f"ours, physics, 1 vehicle:        {figures['ours_single']:12,.0f} vehicle-steps/s")
    print(f"ours, physics, batch of {n}:      {many:12,.0f} vehicle-steps/s")
    print(f"ours, physics, numpy reference:  {figures['ours_batch_numpy']:12,.0f} vehicle-steps/s  "
          f"(compiled / numpy = {many / figures['ours_batch_numpy']:.1f})")
    print(f"ours, NLH∞ closed loop, batch of {n}: {loop:12,.0f} vehicle-steps/s  (physics / closed loop = "
          f"{many / loop:.1f}; outer loop and estimator {100 * share:.0f} % of its time; a 120 s mission at "
          f"500 Hz: {n * 60000 / loop:.1f} s)")
    if rp_one is None:
        if not args.no_rotorpy:
            print("RotorPy not installed (bench extra): no comparison")
        return
    print(f"RotorPy BatchedMultirotor rk4, 1:   {rp_one:12,.0f} vehicle-steps/s  "
          f"(ours / RotorPy = {figures['ours_single'] / rp_one:.1f})")
    print(f"RotorPy BatchedMultirotor rk4, {n}: {rp_many:12,.0f} vehicle-steps/s  (physics: ours / RotorPy = "
          f"{many / rp_many:.1f}; our closed loop / RotorPy's physics = {loop / rp_many:.1f})")
    print("(RotorPy's step is the rigid body + rotor lag only; ours adds the inner attitude loop, gusts, "
          "ground contact, crash checks and battery)")


if __name__ == "__main__":
    main()
