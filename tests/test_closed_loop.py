"""The closed loop: tracking, batch == single, the simulated vehicle API, the sim command."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flightops.setpoints import write_setpoints
from flightops.setpoints import Setpoint
from flightops.sim.closed_loop import fly
from flightops.sim.obstacles import collisions, true_obstacles
from flightops.sim.quadrotor import SimulatedQuadrotor
from flightops.sim.randomness import vehicle_rng
from flightops.sim.trajectories import waypoint_tour
from flightops.sim.uncertainty import UncertaintyModel
from flightops.vehicle.profiles import PROFILES
from flightops.world import load_mission

ROOT = Path(__file__).resolve().parents[1]


def short_tour(vehicle="paper", scale=1.0):
    wp = np.array([[0, 0, 1.5], [1.5, 0, 1.5], [1.5, 1.5, 2.0], [0, 0, 1.5]]) * [scale, scale, 1.0]
    return waypoint_tour(wp, max_speed=1.0 * scale ** 0.5, max_acceleration=1.0 * scale ** 0.5, hold=1.5,
                         vehicle=vehicle, mission="paper_sil")


@pytest.mark.parametrize("controller", ["nlhinf", "pid"])
@pytest.mark.parametrize("name", ["paper", "crazyflie21", "px4_x500"])
def test_tracks_a_handmade_tour_without_uncertainty(controller, name):
    scale = 0.4 if name == "crazyflie21" else 1.0
    table = short_tour(name, scale)
    r = fly(table, PROFILES[name], controller, uncertainty=None, record=False, arrival_distance=0.1 * scale + 0.05,
            dwell=1.0)
    m = r.metrics
    assert not m.crashed[0]
    assert m.max_error[0] < 0.25 * scale
    assert m.targets_reached[0].all()
    assert np.degrees(m.peak_tilt[0]) < 25


def test_nlhinf_flies_table1_uncertainty_without_crashing():
    r = fly(short_tour(), PROFILES["paper"], "nlhinf", n=4, seed=11, uncertainty=UncertaintyModel.table1(),
            record=False)
    assert not r.metrics.crashed.any()
    assert np.all(r.metrics.max_error < 1.0)
    assert r.gamma > r.gamma_opt > 0


def test_batch_and_single_runs_agree_exactly():
    table = short_tour().truncated(4.0)
    batch = fly(table, PROFILES["paper"], "nlhinf", n=3, seed=5, uncertainty=UncertaintyModel.table1())
    for i in range(3):
        single = fly(table, PROFILES["paper"], "nlhinf", rngs=[vehicle_rng(5, i)], uncertainty=UncertaintyModel.table1())
        assert np.array_equal(single.position[0], batch.position[i])
        assert np.array_equal(single.command_thrust[0], batch.command_thrust[i])
        assert np.array_equal(single.metrics.ise[0], batch.metrics.ise[i])
    assert not np.array_equal(batch.position[0], batch.position[1])  # the vehicles differ


def test_table1_sampling_ranges_and_reproducibility():
    model = UncertaintyModel.table1()
    p = PROFILES["paper"]
    samples = [model.sample(p, np.random.default_rng(s)) for s in range(300)]
    masses = np.array([s.mass for s in samples])
    assert masses.min() >= 0.75 * 0.7 - 1e-12 and masses.max() <= 0.75 * 1.3 + 1e-12
    assert masses.std() > 0.1  # a ±30 % uniform factor: std 0.75 * 0.3 / sqrt(3) = 0.13
    forces = np.array([np.linalg.norm(s.force) for s in samples])
    assert abs(forces.mean() - 0.5) < 0.08
    assert all(np.linalg.eigvalsh(s.inertia).min() > 0 for s in samples)
    again = model.sample(p, np.random.default_rng(3))
    assert again.mass == samples[3].mass and np.array_equal(again.force, samples[3].force)


def test_true_obstacles_are_perturbed_priors_and_collisions_are_found():
    mission = load_mission(ROOT / "missions" / "paper_sil.yaml")
    truth = true_obstacles(mission.obstacles, np.random.default_rng(1))
    column = truth[0]
    centre = mission.obstacles[0].points.mean(axis=0)
    assert collisions(truth, np.array([[*centre, 1.0]]), 0.0)[0]
    assert not collisions(truth, np.array([[*centre, 4.5]]), 0.0)[0]  # above the column's top (4 m)
    assert not collisions(truth, np.array([[4.5, -4.5, 1.0]]), 0.3)[0]
    radius = np.linalg.norm(column.polygon - centre, axis=1).mean()
    assert 0.6 < radius < 1.4  # the column's radius is ~1 m, sigma 0.2 m


def test_simulated_quadrotor_takes_off_holds_and_crashes_when_cut():
    q = SimulatedQuadrotor(PROFILES["crazyflie21"], np.random.default_rng(4), start=(0.5, -0.5, 0.0))
    assert q.state.landed and not q.state.armed
    q.advance(0.5)
    assert q.state.position[2] == 0.0  # motors off: it rests on the ground
    q.command_position(Setpoint(0.0, np.array([0.5, -0.5, 1.0]), np.zeros(3), np.zeros(3), 0.0, -1))
    steps = q.advance(0.0031) + q.advance(0.0031)  # a remainder is carried: 3.1 + 3.1 ms = 3 steps of 2 ms
    assert steps == 3
    q.advance(5.0)
    s = q.state
    assert abs(s.position[2] - 1.0) < 0.05 and not s.landed and s.armed
    assert s.motor_thrusts.sum() == pytest.approx(PROFILES["crazyflie21"].weight, rel=0.1)
    p, v = q.measure()
    assert np.linalg.norm(p - s.position) < 0.01
    q.set_disturbance([0.05, 0.0, 0.0])
    q.command_attitude(0.0, 0.0, PROFILES["crazyflie21"].weight)
    q.advance(1.0)
    assert q.state.position[0] > 0.6  # pushed east
    q.command_motors_off()
    q.advance(2.0)
    s = q.state
    assert s.position[2] == 0.0 and s.crashed and s.crash_reason.name == "HARD_LANDING"


def test_sim_command_json_and_errors(tmp_path):
    table = short_tour().truncated(3.0)
    path = tmp_path / "tour.setpoints.csv"
    write_setpoints(path, table)
    env = {"PYTHONPATH": str(ROOT), "HOME": str(tmp_path), "MPLCONFIGDIR": str(tmp_path)}
    run = subprocess.run([sys.executable, "-m", "flightops", "sim", str(path), "--json", "--uncertainty", "none",
                          "--controller", "pid", "--mission", str(ROOT / "missions" / "paper_sil.yaml"), "--plot",
                          str(tmp_path / "p.png"), "--log", str(tmp_path / "logs")],
                         capture_output=True, text=True, cwd=ROOT, env=env, timeout=120)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert out["controller"] == "pid" and out["collisions_checked"] and out["ise"]["x"] >= 0
    assert (tmp_path / "p.png").stat().st_size > 1000
    from flightops.flightlog import read_log

    log = read_log(out["log"])  # the flight went through the flight-log writer
    assert log.recovery.complete and len(log.state) == len(log.command) > 250
    assert abs(log.state.t[-1] - 3.0) < 0.05
    bad = subprocess.run([sys.executable, "-m", "flightops", "sim", str(tmp_path / "missing.csv")],
                         capture_output=True, text=True, cwd=ROOT, env=env, timeout=60)
    assert bad.returncode == 2 and "missing.csv" in bad.stderr and "Traceback" not in bad.stderr
    rate = subprocess.run([sys.executable, "-m", "flightops", "sim", str(path), "--rate", "70"],
                          capture_output=True, text=True, cwd=ROOT, env=env, timeout=60)
    assert rate.returncode == 2 and "--physics-rate" in rate.stderr


def test_nlhinf_does_not_oscillate_and_beats_pid_nominally():
    """The old design's failure: a 1.3 s period oscillation (distance flown 43 % over the plan on
    paper_sil) and peaks of ~25° commanded. Nominal paper vehicle on a hand-made tour: the flown
    distance stays within 5 % of the plan, the error has no dominant period near 1.3 s, NLH∞'s
    ISE is below the PID's, and the commands stay in the design's 15° envelope."""
    table = short_tour()
    plan = np.linalg.norm(np.diff(table.position, axis=0), axis=1).sum()
    res = {c: fly(table, PROFILES["paper"], c, uncertainty=None, arrival_distance=0.3) for c in ("nlhinf", "pid")}
    m = res["nlhinf"].metrics
    assert m.distance[0] < 1.05 * plan
    assert m.ise[0].sum() < res["pid"].metrics.ise[0].sum()
    assert np.degrees(max(m.peak_roll_command[0], m.peak_pitch_command[0])) <= 15.0 + 1e-6
    # Fig. 13 on the vehicle: the attitude flown, not only the clipped commands, is recorded (its peaks
    # from the recorded quaternions, independently of the accumulator)
    q = res["nlhinf"].quaternion[0]
    flown_roll = np.arctan2(2 * (q[:, 0] * q[:, 1] + q[:, 2] * q[:, 3]), 1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2))
    flown_pitch = np.arcsin(np.clip(2 * (q[:, 0] * q[:, 2] - q[:, 3] * q[:, 1]), -1, 1))
    assert m.peak_roll[0] == pytest.approx(np.abs(flown_roll).max(), rel=1e-9)
    assert m.peak_pitch[0] == pytest.approx(np.abs(flown_pitch).max(), rel=1e-9)
    assert 0.0 < m.peak_pitch[0] < np.radians(20.0)
    error = res["nlhinf"].position[0, :, 0] - res["nlhinf"].setpoint_position[:, 0]
    spectrum = np.abs(np.fft.rfft(error - error.mean()))
    freq = np.fft.rfftfreq(error.size, 1.0 / res["nlhinf"].control_rate_hz)
    band = (freq > 0.5) & (freq < 1.2)  # periods 0.8-2 s
    assert spectrum[band].max() < 0.5 * spectrum[freq > 0].max()


def test_lead_in_hover_settles_the_integrators_before_the_mission_clock():
    """Holding a hover setpoint with the Table I disturbances present from the start: without the
    lead-in the disturbances hit integrators at zero at mission time 0 (the worst of four vehicles
    drifts 0.21 m; 0.4 m before the anti-windup let the robust term off its limits); with it the
    worst hover error is 0.13 m, the gust-and-noise level. Events stay on the mission clock. (The
    design is a hover mission's, with no acceleration for the feed-forward to spend: the lead-in is
    what is tested, not the design.)"""
    from flightops.control.mission_design import MissionDesignInputs, mission_design

    table = waypoint_tour([[0, 0, 1.5], [0, 0, 1.5]], hold=2.0)
    kw = dict(n=4, seed=21, uncertainty=UncertaintyModel.table1(), arrival_distance=0.3,
              design=mission_design(PROFILES["paper"], 100.0, MissionDesignInputs(0.0, 0.3)))
    cold = fly(table, PROFILES["paper"], "nlhinf", lead_in=0.0, **kw)
    warm = fly(table, PROFILES["paper"], "nlhinf", **kw)
    e_cold = np.linalg.norm(cold.position - cold.setpoint_position[None], axis=2).max()
    e_warm = np.linalg.norm(warm.position - warm.setpoint_position[None], axis=2).max()
    assert e_cold > 0.15 and e_warm < 0.75 * e_cold
    assert warm.time[0] == 0.0 and all(e.t <= table.duration + 1e-9 for e in warm.events)
