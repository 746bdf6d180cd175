"""The spin compensator (control/spin.py): a vehicle spinning beyond its yaw authority flies as a still one.

Run 63 of the robustness study on paper_sil (seed 0) is a Table I vehicle whose yaw torque (0.170 N·m)
exceeds the rotors' yaw authority at its hover (about 0.12 N·m): it spins at 5-6 rad/s. Without the
compensator its tilt loop, seen from the world, resonates inside the outer loop's crossover and it
crashes 7.4 s into the flight (true tilt 30-90° under commands of 15°).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flightops.control import spin
from flightops.control.mission_design import MissionDesignInputs, mission_design
from flightops.montecarlo import missions
from flightops.montecarlo.studies import StudyOptions, make_context
from flightops.vehicle.profiles import PROFILES
from flightops.world import load_mission

ROOT = Path(__file__).resolve().parents[1]
SPUN_RUN = 63  # robustness, paper_sil, seed 0: d_eta,z = -0.170 N·m, beyond the yaw authority


@pytest.fixture(scope="module")
def design():
    return mission_design(PROFILES["paper"], 100.0, MissionDesignInputs(2.0, 0.3))


def _least_damping(design, spin_rate, gyroscopic, compensated, compensator_gyroscopic=spin.GYROSCOPIC_DESIGN):
    """Least damping ratio of the linearised x-y loop (complex form) of a vehicle spinning at spin_rate."""
    h = design.controllers()[0]
    pl, inner = h.plant, design.inner_horizontal
    n, k, ni = pl.states, pl.control_state, inner.states
    ap = pl.A.astype(complex)
    ap[3:3 + ni, 3:3 + ni] = spin.rotating_model(inner, spin_rate, gyroscopic)
    b_in = ap[3:3 + ni, k].copy()
    ap[3:3 + ni, k] = 0.0
    if compensated:
        ak, bk, ck, dk = spin.compensator(inner, spin_rate, compensator_gyroscopic)
    else:
        ak, bk, ck, dk = np.zeros((0, 0)), np.zeros(0), np.zeros(0), 1.0
    nk = ak.shape[0]
    keep = [i for i in range(n) if i != k]
    size = n + nk + len(keep)
    m = np.zeros((size, size), dtype=complex)
    m[:n, :n] = ap
    m[n:n + nk, n:n + nk] = ak
    m[n:n + nk, k] += bk
    m[3:3 + ni, n:n + nk] += np.outer(b_in, ck)
    m[3:3 + ni, k] += b_in * dk
    ae = h.estimator_matrix + pl.B2 @ h.F
    m[k, k] += h.F[0, k]
    m[k, n + nk:] = h.F[0, keep]
    m[n + nk:, :n] = h.G[keep] @ pl.C2
    m[n + nk:, k] += ae[keep, k]
    m[n + nk:, n + nk:] = ae[np.ix_(keep, keep)]
    ev = np.linalg.eigvals(m)
    return float((-ev.real / np.abs(ev)).min())


def test_rotating_model_is_the_still_one_at_rest_and_keeps_dc_gain(design):
    inner = design.inner_horizontal
    assert np.array_equal(spin.rotating_model(inner, 0.0, 1.0), inner.A.astype(complex))
    for r in (-6.0, 4.0):
        a = spin.rotating_model(inner, r, 1.0)
        dc = (inner.C @ np.linalg.solve(-a, inner.B))[0, 0]
        assert abs(dc - 1.0) < 1e-9  # a held world-frame tilt command is still met (the rate integrator)


@pytest.mark.parametrize("r", [-6.0, -3.0, 2.5, 8.0])
def test_compensator_makes_the_spinning_loop_the_still_one(design, r):
    """G_r K_r = G_0 at every frequency, and K_r is stable (G_r is minimum phase)."""
    inner = design.inner_horizontal
    ak, bk, ck, dk = spin.compensator(inner, r, 2.0)
    assert np.linalg.eigvals(ak).real.max() < 0.0
    ar = spin.rotating_model(inner, r, 2.0)
    eye = np.eye(inner.states)
    for w in (-9.0, -3.0, 0.0, 0.5, 2.0, 4.0, 12.0):
        g0 = (inner.C @ np.linalg.solve(1j * w * eye - inner.A, inner.B))[0, 0]
        gr = (inner.C @ np.linalg.solve(1j * w * eye - ar, inner.B))[0, 0]
        kr = ck @ np.linalg.solve(1j * w * np.eye(ak.shape[0]) - ak, bk) + dk
        assert abs(gr * kr - g0) < 1e-6 * max(1.0, abs(g0))


def test_the_still_design_is_unstable_spinning_and_the_compensated_one_is_not(design):
    """The mechanism, linearised: the 5 rad/s circular mode of the spinning vehicle's loop."""
    assert _least_damping(design, 0.0, 1.0, False) > 0.4
    assert _least_damping(design, -6.0, 1.0, False) < -0.2  # the crashes of the robustness study
    assert _least_damping(design, 6.0, 1.0, False) < -0.2  # either way round
    for r in (-6.0, -4.0, 3.0):
        for k in (0.1, 1.0, 2.0):  # Table I's inertia ratios but the (J_xx -30 %, J_zz +30 %) corner
            assert _least_damping(design, r, k, True) > 0.01  # 0.015 at the least (r = -6, k = 0.1)


def test_a_heading_that_swings_without_turning_passes_the_force_through(design):
    """Spinning (|yaw rate| low-passed above 1 rad/s) with a signed rate near 0 (a heading swinging back
    and forth): the grid point r = 0, where every root cancels and K_0 = 1 (it raised a TypeError)."""
    comp = spin.SpinCompensator(design.inner_horizontal, 1, 0.01)
    rows = np.array([0])
    f = np.array([0.3 - 0.2j])
    for r in (0.0, 0.02, -0.01):
        assert comp.step(rows, np.array([r]), f)[0] == f[0]  # K_0 = 1, its padded states unread
    at_step = comp.step(rows, np.array([spin.RATE_STEP]), f)[0]
    assert abs(at_step - f[0]) < 0.05 * abs(f[0])  # the next grid point is nearly 1 too: no jump
    assert comp.filter(0.0)[0].shape == comp.filter(1.0)[0].shape


@pytest.fixture(scope="module")
def robustness():
    spec = load_mission(ROOT / "missions" / "paper_sil.yaml")
    return make_context("robustness", spec, StudyOptions())


def test_spinning_table1_vehicle_flies_paper_sil(robustness):
    """Run 63 flown as the study flies it: no crash, no collision, within 0.5 m of the plan (was a crash)."""
    (run,) = missions.run_missions(robustness, 0, [SPUN_RUN])
    torque = run.flight.sample.torque
    assert abs(torque[2]) > 0.16  # beyond the rotors' yaw authority (about 0.12 N·m at this mass)
    row = run.row
    assert not row["crashed"] and not row["collided"]
    assert row["max_error_m"] < 0.5
    assert row["rms_error_m"] < 0.2


def test_without_the_compensator_the_same_vehicle_crashes(robustness, monkeypatch):
    """The check the fix is measured against: the same run with the compensator off."""
    still = mission_design

    def uncompensated(*args, **kwargs):
        return replace(still(*args, **kwargs), spin_compensation=False)

    monkeypatch.setattr(missions, "mission_design", uncompensated)
    (run,) = missions.run_missions(robustness, 0, [SPUN_RUN])
    assert run.row["crashed"]


def test_a_spinning_vehicle_in_a_batch_flies_as_alone(robustness):
    """Bit for bit: the compensator works vehicle by vehicle (run 62 does not spin, 63 does)."""
    alone = missions.run_missions(robustness, 0, [SPUN_RUN])[0].row
    batch = missions.run_missions(robustness, 0, [62, SPUN_RUN])[1].row
    assert alone == batch
