"""``flightops identify``: a vehicle profile fitted to its own flight logs (flightops.identify).

The true vehicle is set up deterministically so its figures are known: the paper vehicle made 20 %
heavier (Table I's mass range is +-30 %), with a realistic rotor drag (0.25, 0.20, 0.10 N/(m/s):
Table I's 0.01 is far below what rotors give, and the fit should see a drag that matters), a 25 %
larger roll/pitch inertia (Table I: +-30 %) and a 70 ms position-source latency (a slow vision
or GNSS pipeline). On top of it the simulator adds Table I's constant disturbance force and
torque (drawn from the flight's seed) and the sensor noise; one test adds the simulator's gusts.

It is flown by the PID outer loop, which tolerates the latency (the nominal NLH∞ design does not:
it oscillates and lands on the tracking failsafe), through the executor and the flight-log
recorder, exactly as ``flightops fly`` logs a flight. The identified profile is then what
the NLH∞ design is made on, and its worst flight must track the true vehicle much better than the
nominal design's worst.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.signal import StateSpace, lsim

from flightops.control.inner_model import horizontal_model
from flightops.control.mission_design import MissionDesignInputs, mission_design
from flightops.control.nlhinf import nlhinf_outer_loop
from flightops.control.pid import pid_outer_loop
from flightops.errors import InputError
from flightops.flightlog import read_log
from flightops.flightlog.writer import write_flight
from flightops.fly.executor import ExecutorConfig, FlightExecutor
from flightops.fly.links.sim_link import InProcessSimLink
from flightops.fly.phases import Outcome, Phase
from flightops.fly.preflight import FlightLimits
from flightops.fly.recording import FlightLogRecorder
from flightops.identify import identified_profile, identify
from flightops.identify.attitude_fit import attitude_model
from flightops.identify.delayed_response import delayed_response
from flightops.identify.flight_data import flight_segments
from flightops.setpoints import SetpointMeta, SetpointTable
from flightops.sim.uncertainty import UncertaintyModel
from flightops.vehicle.profiles import GRAVITY, get_profile

# every test here shares the flights of the module's fixtures: one worker
pytestmark = pytest.mark.xdist_group("identify")

NOMINAL = get_profile("paper")
TRUE_MASS = 0.90
TRUE_DRAG = np.array([0.25, 0.20, 0.10])
TRUE_INERTIA_SCALE = 1.25
TRUE_LATENCY = 0.07
TRUE = replace(NOMINAL, mass=TRUE_MASS, drag_translational=TRUE_DRAG,
               inertia=np.asarray(NOMINAL.inertia) * np.array([[1.25, 1.25, 1.0], [1.25, 1.25, 1.0], [1.0, 1.0, 1.0]]),
               sensor=replace(NOMINAL.sensor, latency=TRUE_LATENCY))
#: Table I's constant force and torque and the sensor noise, the parameters set above instead of drawn
TABLE1_DISTURBANCES = replace(UncertaintyModel.table1(), mass=0.0, inertia=0.0, drag=0.0, gust_force_sigma=0.0,
                              gust_torque_sigma=0.0)
TABLE1_WITH_GUSTS = replace(UncertaintyModel.table1(), mass=0.0, inertia=0.0, drag=0.0)


def excitation_table(seed: int, moves: int = 14, rate: float = 100.0) -> SetpointTable:
    """Rest-to-rest quintic moves between seeded random points of a 2 x 2 x 1 m box at 1.5 m (2-3 s each):
    accelerations up to about 2 m/s^2 and speeds up to 1.5 m/s on every axis."""
    rng = np.random.default_rng(seed)
    home = np.array([0.0, 0.0, 1.5])
    points = [home] + [home + rng.uniform([-1.0, -1.0, -0.5], [1.0, 1.0, 0.5]) for _ in range(moves)] + [home]
    t_all, p_all, v_all, a_all, t0 = [], [], [], [], 0.0
    for a, b, duration in zip(points[:-1], points[1:], rng.uniform(2.0, 3.0, size=len(points) - 1)):
        tt = np.arange(0.0, duration, 1.0 / rate)
        s = tt / duration
        t_all.append(t0 + tt)
        p_all.append(a + np.outer(10 * s**3 - 15 * s**4 + 6 * s**5, b - a))
        v_all.append(np.outer((30 * s**2 - 60 * s**3 + 30 * s**4) / duration, b - a))
        a_all.append(np.outer((60 * s - 180 * s**2 + 120 * s**3) / duration**2, b - a))
        t0 += duration
    t = np.append(np.concatenate(t_all), t0)
    position = np.vstack(p_all + [points[-1]])
    velocity = np.vstack(v_all + [np.zeros(3)])
    acceleration = np.vstack(a_all + [np.zeros(3)])
    # no max_acceleration line: the mission's NLH∞ design then takes the samples' largest (mission_design)
    meta = SetpointMeta("excitation", "paper", rate, workspace_center=(0.0, 0.0, 1.5),
                        workspace_half_extents=(2.0, 2.0, 1.4), max_speed=3.0)
    return SetpointTable(t, position, velocity, acceleration, np.zeros(len(t)), np.full(len(t), -1), meta)


def hover_table(duration: float = 16.0, rate: float = 100.0) -> SetpointTable:
    t = np.arange(0.0, duration + 1e-9, 1.0 / rate)
    position = np.tile([0.0, 0.0, 1.5], (len(t), 1))
    meta = SetpointMeta("hover", "paper", rate, workspace_center=(0.0, 0.0, 1.5), workspace_half_extents=(2.0, 2.0, 1.4),
                        max_speed=3.0, max_acceleration=4.0)
    return SetpointTable(t, position, 0 * position, 0 * position, np.zeros(len(t)), np.full(len(t), -1), meta)


class TruthTracking:
    """A recorder that keeps the TRUE tracking error (the simulated vehicle's own position against the
    setpoint) during the MISSION phase: the logged position is 70 ms late and noisy."""

    def __init__(self, link):
        self.link, self.errors, self.executor = link, [], None

    def setpoint(self, t, log_time_ns, setpoint):
        if self.executor is not None and self.executor.phase == Phase.MISSION:
            self.errors.append(float(np.linalg.norm(self.link.vehicle.state.position - setpoint.position)))

    def __getattr__(self, name):
        return lambda *args, **kwargs: None

    @property
    def rms(self) -> float:
        return float(np.sqrt(np.mean(np.square(self.errors))))


def nlhinf_for(profile, table: SetpointTable):
    """The NLH∞ loop ``flightops fly`` would fly ``table`` with on ``profile`` (the mission's design)."""
    return nlhinf_outer_loop(profile, 100.0, design=mission_design(profile, 100.0, MissionDesignInputs.of_table(table)))


def fly(table: SetpointTable, controller, seed: int, uncertainty, log: Path | None = None, vehicle=TRUE):
    """Fly ``table`` on the simulated ``vehicle`` with ``controller``; (report, recorder)."""
    link = InProcessSimLink(vehicle, seed=seed, uncertainty=uncertainty)
    if log is not None:
        recorder = FlightLogRecorder.open(log, mission={"name": table.meta.mission},
                                          vehicle={"profile": NOMINAL.name, "link": "sim"},
                                          controller={"name": "pid"}, plan_json=None, setpoints_csv=None)
    else:
        recorder = TruthTracking(link)
    config = ExecutorConfig(rate_hz=100.0, control="nlhinf", limits=FlightLimits(tracking_error_bound=1.5))
    executor = FlightExecutor(link, table, config, controller=controller, recorder=recorder)
    if log is None:
        recorder.executor = executor
    try:
        report = executor.run()
    finally:
        if log is not None:
            recorder.close()
    return report, recorder


@pytest.fixture(scope="module")
def flight_log(tmp_path_factory) -> Path:
    """The true vehicle flown by the PID loop on the nominal profile over a 45 s excitation flight."""
    path = tmp_path_factory.mktemp("identify") / "excitation.mcap"
    report, _ = fly(excitation_table(seed=0), pid_outer_loop(NOMINAL, 100.0), seed=1,
                    uncertainty=TABLE1_DISTURBANCES, log=path)
    assert report.outcome == Outcome.COMPLETED
    return path


@pytest.fixture(scope="module")
def identification(flight_log):
    return identify([read_log(flight_log)], NOMINAL, seed=0)


# ------------------------------------------------------------------------------------------------
# The pieces


def test_a_late_held_command_is_simulated_exactly():
    """The delayed zero-order hold (fractional delays included) against scipy's lsim on a 1000x finer grid."""
    model = horizontal_model(NOMINAL, 0.005)
    rng = np.random.default_rng(0)
    dt, u = 0.01, np.repeat(rng.normal(size=20), 5)
    fine = 1000
    tf = np.arange(len(u) * fine) * dt / fine
    for delay in (0.0, 0.004, 0.01, 0.037):
        held = np.floor((tf - delay) / dt + 1e-9).astype(int)
        uf = np.where(held >= 0, u[np.clip(held, 0, len(u) - 1)], 0.0)
        reference = lsim(StateSpace(model.A, model.B, model.C, 0.0), uf, tf)[1][::fine]
        ours = delayed_response(model.A, model.B, model.C, u, dt, delay)
        assert np.max(np.abs(ours - reference)) < 1e-4 * np.max(np.abs(reference))
    # a delay of 2.5 samples moves the response by 2.5 samples, not 2 or 3
    late = delayed_response(model.A, model.B, model.C, u, dt, 0.025)
    early = delayed_response(model.A, model.B, model.C, u, dt, 0.02)
    assert 0 < np.max(np.abs(late - early)) < np.max(np.abs(delayed_response(model.A, model.B, model.C, u, dt, 0.03)
                                                             - early))


def test_the_attitude_model_is_the_design_model_plus_the_products_of_inertia():
    """Without Ixy the fit's two-axis model is the design's per-axis model (hold removed), axes apart;
    with Table I's Ixy a roll command moves pitch, as the rigid body does."""
    inertia = np.array(NOMINAL.inertia)
    inertia[0, 1] = inertia[1, 0] = 0.0
    profile = replace(NOMINAL, inertia=inertia)
    A, B, C = attitude_model(profile, 1.0)
    design = horizontal_model(profile, 1e-4)  # a hold 10 000x faster than the loop: nearly none
    t = np.arange(0.0, 1.0, 1e-3)
    ours = delayed_response(A, B, C, np.column_stack([np.ones_like(t), np.zeros_like(t)]), 1e-3, 0.0)
    reference = design.step_response(t)
    assert np.max(np.abs(ours[:, 0] - reference)) < 0.01
    assert np.max(np.abs(ours[:, 1])) < 1e-12
    A, B, C = attitude_model(NOMINAL, 1.0)
    coupled = delayed_response(A, B, C, np.column_stack([np.ones_like(t), np.zeros_like(t)]), 1e-3, 0.0)
    assert np.max(np.abs(coupled[:, 1])) > 0.02


# ------------------------------------------------------------------------------------------------
# Recovering the true vehicle


def test_recovers_the_true_vehicle_from_its_own_log(identification):
    """Tolerances, from 10 seeded flights of this set-up (docs/identify.md): mass 2 % (largest error seen
    0.3 %), drag 0.04 N/(m/s) per axis (seen 0.013), roll/pitch inertia 5 % (the linear inner-loop
    model reads the 500 Hz nonlinear loop 0.7 % light, 1.7 % at most), latency 10 ms (seen 3.5 ms).
    The intervals of mass, drag and latency covered the truth in 9 or 10 of the 10. The simulated link
    delivers commands at once: the command delay is below 5 ms (a command grid one period off reads
    as a 7 % lighter inertia, and fails here)."""
    fit = identification
    assert fit["mass"].value == pytest.approx(TRUE_MASS, rel=0.02)
    assert fit["mass"].low <= TRUE_MASS <= fit["mass"].high
    for i, axis in enumerate("xyz"):
        drag = fit[f"drag_{axis}"]
        assert drag.value == pytest.approx(TRUE_DRAG[i], abs=0.04)
        assert drag.low <= TRUE_DRAG[i] <= drag.high
    inertia = float(NOMINAL.inertia[0, 0]) * TRUE_INERTIA_SCALE
    assert fit["inertia_xx"].value == pytest.approx(inertia, rel=0.05)
    assert fit["command_delay"].value < 0.005
    assert fit["latency"].value == pytest.approx(TRUE_LATENCY, abs=0.010)
    assert fit["latency"].low <= TRUE_LATENCY <= fit["latency"].high
    # the intervals say something: far narrower than the nominal-to-true differences
    assert fit["mass"].high - fit["mass"].low < 0.25 * (TRUE_MASS - NOMINAL.mass)
    assert fit["latency"].high - fit["latency"].low < 0.03
    # the profile takes them
    profile = identified_profile(fit)
    assert profile.mass == fit["mass"].value and profile.sensor.latency == pytest.approx(fit["latency"].value)
    assert profile.inertia[2, 2] == NOMINAL.inertia[2, 2]  # yaw is not fitted
    assert profile.inner is NOMINAL.inner and profile.thrust_map is NOMINAL.thrust_map


def test_the_instrumental_fit_agrees_with_an_independent_least_squares(tmp_path):
    """On a noise-free flight both must give the truth, by different roads: the fit low-passes and
    differentiates the velocity, solves two-stage least squares on a latency grid; here the raw
    velocity's increments over 60 ms are matched to the integrated eq. 3 by scipy's least_squares,
    latency a free continuous parameter, the rotors' lag a separate three-line recursion."""
    path = tmp_path / "clean.mcap"
    report, _ = fly(excitation_table(seed=3, moves=8), pid_outer_loop(NOMINAL, 100.0), seed=2,
                    uncertainty=UncertaintyModel.none(), log=path)
    assert report.outcome == Outcome.COMPLETED
    log = read_log(path)
    ours = identify([log], NOMINAL, seed=0)
    segments = flight_segments(log)
    tau = NOMINAL.rotors.time_constant_up
    pieces = []
    for s in segments:
        decay = np.exp(-s.dt / tau)
        thrust = np.empty(len(s))
        thrust[0] = s.thrust_cmd[0]
        for n in range(len(s) - 1):
            thrust[n + 1] = decay * thrust[n] + (1 - decay) * s.thrust_cmd[n]
        pieces.append((s, s.body_z * thrust[:, None]))

    def residual(x):
        m, K, d, L = x[0], x[1:4], x[4:7], x[7]
        out = []
        for s, force in pieces:
            t = s.t
            v = np.column_stack([np.interp(t + L, t, s.velocity[:, i]) for i in range(3)])
            f = force / m - v * K / m + d / m - [0.0, 0.0, GRAVITY]
            integral = np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (f[1:] + f[:-1]) * s.dt, axis=0)])
            a = np.arange(np.searchsorted(t, t[0] + 1.0), np.searchsorted(t, t[-1] - 0.5) - 6)
            out.append((v[a + 6] - v[a]) - (integral[a + 6] - integral[a]))
        return np.concatenate(out).ravel()

    theirs = least_squares(residual, np.array([NOMINAL.mass, 0, 0, 0, 0, 0, 0, 0.03]), diff_step=1e-3,
                           x_scale=np.array([0.1] * 7 + [0.01])).x
    assert ours["mass"].value == pytest.approx(theirs[0], rel=0.005)
    assert ours["mass"].value == pytest.approx(TRUE_MASS, rel=0.005)
    for i, axis in enumerate("xyz"):
        assert ours[f"drag_{axis}"].value == pytest.approx(theirs[1 + i], abs=0.01)
        assert ours[f"drag_{axis}"].value == pytest.approx(TRUE_DRAG[i], abs=0.01)
    assert ours["position_latency"].value == pytest.approx(theirs[7], abs=0.002)
    assert ours["latency"].value == pytest.approx(TRUE_LATENCY, abs=0.002)
    assert ours["inertia_xx"].value == pytest.approx(float(NOMINAL.inertia[0, 0]) * TRUE_INERTIA_SCALE, rel=0.02)


def test_recovers_mass_inertia_and_latency_through_the_gusts(tmp_path):
    """With the simulator's gusts too (0.24 N and 0.0125 N·m standard deviation, 2 s correlation: what
    the loop reacts to, and what biased an ordinary least squares by +12 % mass): wider tolerances,
    from 10 seeded flights (largest errors seen: mass 5.7 %, inertia 14.7 %, latency 24 ms), and the
    truth inside the intervals of mass and drag (covered in 9-10 of the 10; the gusts leave the drag
    +-0.2 N/(m/s)). Not the latency's: its intervals covered only 7 of 10, too narrow under gusts."""
    path = tmp_path / "gusts.mcap"
    report, _ = fly(excitation_table(seed=0), pid_outer_loop(NOMINAL, 100.0), seed=4, uncertainty=TABLE1_WITH_GUSTS,
                    log=path)
    assert report.outcome == Outcome.COMPLETED
    fit = identify([read_log(path)], NOMINAL, seed=0)
    assert fit["mass"].value == pytest.approx(TRUE_MASS, rel=0.07)
    assert fit["inertia_xx"].value == pytest.approx(float(NOMINAL.inertia[0, 0]) * TRUE_INERTIA_SCALE, rel=0.15)
    assert fit["latency"].value == pytest.approx(TRUE_LATENCY, abs=0.030)
    truths = {"mass": TRUE_MASS, **{f"drag_{a}": TRUE_DRAG[i] for i, a in enumerate("xyz")}}
    for name, truth in truths.items():
        assert fit[name].low <= truth <= fit[name].high, name


# ------------------------------------------------------------------------------------------------
# The command, and what its profile is worth


def _identify_cli(capsys, *argv: str) -> tuple[int, str, str]:
    """``flightops identify ARGV`` through the CLI's own main."""
    from flightops import cli

    code = cli.main(["identify", *argv])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def cli_output(flight_log, tmp_path_factory):
    """``flightops identify LOG -o my_vehicle.yaml --plot fit.png --json`` (module scope: monkeypatch and capsys
    are per test, so the CLI is driven the same way by hand)."""
    from flightops import cli

    folder = tmp_path_factory.mktemp("identified")
    profile, plot = folder / "my_vehicle.yaml", folder / "fit.png"
    import contextlib
    import io

    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = cli.main(["identify", str(flight_log), "-o", str(profile), "--plot", str(plot), "--json"])
    return code, stdout.getvalue(), stderr.getvalue(), profile, plot


def test_the_command_writes_a_profile_file_and_a_plot(cli_output, identification):
    from flightops.vehicle.profile_files import load_profile

    code, stdout, stderr, profile_path, plot = cli_output
    assert code == 0, stderr
    report = json.loads(stdout)  # --json: one object on stdout, the table on stderr
    assert "parameter" in stderr and "95 % CI" in stderr and "mass" in stderr
    assert report["parameters"]["mass"]["identified"] == pytest.approx(identification["mass"].value)
    assert report["parameters"]["mass"]["nominal"] == NOMINAL.mass
    lo, hi = report["parameters"]["latency"]["ci95"]
    assert lo <= report["parameters"]["latency"]["identified"] <= hi
    profile = load_profile(profile_path)
    assert profile.name == "my_vehicle"
    assert profile.mass == pytest.approx(identification["mass"].value)
    assert np.allclose(profile.drag_translational, np.maximum(identification.translation.drag, 0.0))
    assert profile.sensor.latency == pytest.approx(identification["latency"].value)
    for gain in ("attitude_p", "rate_p", "rate_i", "rate_d"):  # the firmware's gains are the base profile's
        assert np.allclose(getattr(profile.inner, gain), getattr(NOMINAL.inner, gain))
    assert profile_path.read_text().startswith("# flightops identify:")
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in profile_path.parent.iterdir() if p.name.startswith(".")]  # no temporary left


def test_nlhinf_designed_on_the_identified_profile_tracks_the_true_vehicle_better(cli_output):
    """Same true vehicle, same seeds, same (unseen) trajectory: the NLH∞ loop designed on the nominal
    profile, against the one designed on the profile file ``flightops identify`` wrote, each the
    mission's design as ``flightops fly`` makes it, judged by the worst of seeds 21-25 (true tracking
    RMS). Measured: nominal 0.34-0.76 m (two of five land on the tracking failsafe), identified
    0.070-0.091 m, all flown. The 70 ms latency is what the nominal design misses most: designed for
    none (the paper profile's), its loop rings; designed for 12 ms it copes on four seeds of five and
    lands on seed 21 (0.50 m): the worst flight is what the test compares."""
    from flightops.vehicle.profiles import get_profile as load

    code, _, stderr, profile_path, _ = cli_output
    assert code == 0, stderr
    identified = load(str(profile_path))  # a profile file, as --vehicle takes it
    table = excitation_table(seed=7, moves=8)
    nominal_rms, identified_rms = [], []
    for seed in (21, 22, 23, 24, 25):
        _, nominal = fly(table, nlhinf_for(NOMINAL, table), seed=seed, uncertainty=TABLE1_DISTURBANCES)
        report, ours = fly(table, nlhinf_for(identified, table), seed=seed, uncertainty=TABLE1_DISTURBANCES)
        assert report.outcome == Outcome.COMPLETED, (seed, report.outcome)
        nominal_rms.append(nominal.rms)
        identified_rms.append(ours.rms)
    assert max(identified_rms) < 0.12, identified_rms
    assert max(identified_rms) < 0.5 * max(nominal_rms), (identified_rms, nominal_rms)


# ------------------------------------------------------------------------------------------------
# Bad input: one clear error naming the file, exit code 2, nothing written


@pytest.fixture(scope="module")
def bad_logs(flight_log, tmp_path_factory):
    """Logs that cannot be identified from: not a log, no commands, too short, a hover."""
    folder = tmp_path_factory.mktemp("bad")
    text = folder / "notes.mcap"
    text.write_text("not a flight log\n")
    log = read_log(flight_log)
    common = dict(mission=log.mission, vehicle=log.vehicle, controller=log.controller, state=log.state,
                  setpoint=log.setpoint, mode=log.mode, start_time_ns=log.start_time_ns)
    no_commands = write_flight(folder / "onboard.mcap", **common)
    short = read_log(flight_log, t_range=(0.0, 9.0))
    too_short = write_flight(folder / "short.mcap", mission=short.mission, vehicle=short.vehicle,
                             controller=short.controller, state=short.state, setpoint=short.setpoint,
                             command=short.command, start_time_ns=short.start_time_ns)
    hover = folder / "hover.mcap"
    report, _ = fly(hover_table(), pid_outer_loop(NOMINAL, 100.0), seed=1, uncertainty=TABLE1_DISTURBANCES, log=hover)
    assert report.outcome == Outcome.COMPLETED
    return {"text": text, "no_commands": Path(no_commands), "short": Path(too_short), "hover": hover}


@pytest.mark.parametrize("case, expected", [
    ("text", "an MCAP file"),
    ("no_commands", "command: expected a flight flown by the ground outer loop"),
    ("short", "at least 10 s of flight"),
    ("hover", "flights that manoeuvre"),
])
def test_a_log_that_cannot_be_identified_from_is_one_error_and_writes_nothing(bad_logs, case, expected, tmp_path,
                                                                                 capsys):
    out = tmp_path / "out"
    code, stdout, stderr = _identify_cli(capsys, str(bad_logs[case]), "-o", str(out / "v.yaml"),
                                         "--plot", str(out / "fit.png"))
    assert code == 2
    assert stderr.count("\n") == 1 and "Traceback" not in stderr
    assert str(bad_logs[case]) in stderr and expected in stderr, stderr
    assert not out.exists() or not list(out.iterdir())


def test_bad_options_are_refused_before_any_fit(flight_log, tmp_path, capsys):
    code, _, stderr = _identify_cli(capsys, str(flight_log), "-o", str(tmp_path / "v.json"))
    assert code == 2 and "-o" in stderr and ".yaml" in stderr
    code, _, stderr = _identify_cli(capsys, str(flight_log), "-o", str(tmp_path / "v.yaml"),
                                    "--vehicle", "no_such_vehicle")
    assert code == 2 and "--vehicle" in stderr and "no_such_vehicle" in stderr
    assert not list(tmp_path.iterdir())
    with pytest.raises(InputError, match="flights of one vehicle profile"):
        from flightops.commands.identify import base_profile

        other = replace(read_log(flight_log, channels=("state",)), vehicle={"profile": "crazyflie21"})
        base_profile([read_log(flight_log, channels=("state",)), other], None)
