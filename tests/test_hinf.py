"""The H∞ synthesis (eq. 26-29) checked by independent methods."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.linalg import expm

from flightops.control.hinf import (HinfWeights, SynthesisError, hinf_norm, hinf_norm_sweep, optimal_gamma,
                                    synthesise, GeneralisedPlant)

DESIGNS = [HinfWeights.for_bandwidth(1.0), HinfWeights.for_bandwidth(2.0, position_noise=0.001, velocity_noise=0.01),
           HinfWeights()]


@pytest.mark.parametrize("weights", DESIGNS)
def test_closed_loop_norm_agrees_with_the_synthesis(weights):
    c = synthesise(weights)
    A, B, C = c.closed_loop()
    assert np.max(np.linalg.eigvals(A).real) < 0
    ham = hinf_norm(A, B, C)
    sweep, _ = hinf_norm_sweep(A, B, C)
    assert ham == pytest.approx(sweep, rel=1e-3)  # two independent norm computations agree
    assert ham <= c.gamma * (1 + 1e-6)  # the guarantee of eq. 26
    # designed close to the optimum, the closed loop's norm is the optimum gamma the bisection reported
    near = synthesise(weights, gamma_factor=1.002)
    assert hinf_norm(*near.closed_loop()) == pytest.approx(near.gamma_opt, rel=5e-3)


def test_below_the_optimum_there_is_no_controller():
    w = HinfWeights.for_bandwidth(1.0)
    g = optimal_gamma(GeneralisedPlant.from_weights(w))
    with pytest.raises(SynthesisError):
        synthesise(w, gamma=0.9 * g)


def test_l2_gain_bound_of_eq26_on_random_signals():
    """Random finite-energy disturbance and noise through plant + controller (exactly discretised,
    signals held over 5 ms): the energy ratio ∫|z|^2 / ∫|(w, v)|^2 stays below gamma^2."""
    rng = np.random.default_rng(26)
    c = synthesise(HinfWeights.for_bandwidth(1.0))
    A, B, C = c.closed_loop()
    dt = 0.005
    n = A.shape[0]
    m = np.zeros((n + B.shape[1], n + B.shape[1]))
    m[:n, :n], m[:n, n:] = A, B
    e = expm(m * dt)
    Ad, Bd = e[:n, :n], e[:n, n:]
    worst = 0.0
    for trial in range(20):
        steps = 4000
        # smooth random signals of random bandwidth, active for the first half, then zero (L2)
        raw = rng.standard_normal((steps, B.shape[1]))
        alpha = rng.uniform(0.9, 0.999)
        sig = np.zeros_like(raw)
        for k in range(1, steps):
            sig[k] = alpha * sig[k - 1] + raw[k]
        sig[steps // 2:] = 0.0
        x = np.zeros(n)
        ez = 0.0
        for k in range(steps):
            z = C @ x
            ez += z @ z * dt
            x = Ad @ x + Bd @ sig[k]
        ew = float((sig ** 2).sum() * dt)
        worst = max(worst, ez / ew)
    assert worst < c.gamma ** 2
    assert worst > 1e-3 * c.gamma ** 2  # the signals did excite the loop


# ------------------------------------------------------------------------------------------------
# The inner-loop model and the default design (the cause of the old 1.3 s oscillation)

from flightops.control.inner_model import hold_delay, horizontal_model, vertical_model  # noqa: E402
from flightops.control.nlhinf import NLHinfDesign  # noqa: E402
from flightops.vehicle.profiles import PROFILES  # noqa: E402


@pytest.mark.parametrize("name", ["paper", "crazyflie21", "px4_x500"])
def test_inner_model_matches_the_simulated_attitude_loop(name):
    """The linearised attitude loop (from the profile's gains, nothing fitted) against the nonlinear
    simulator (quaternions, discrete 500 Hz inner loop, rotor speeds): a 1° pitch step."""
    from flightops.sim.randomness import vehicle_rngs
    from flightops.sim.vehicles import VehicleBatch
    from flightops.vehicle import dynamics as dyn

    p = PROFILES[name]
    batch = VehicleBatch(p, vehicle_rngs(0, 1), dyn.hover_state(p, [0, 0, 5.0]), 500.0, None)
    amplitude = np.radians(1.0)
    batch.set_attitude(0.0, amplitude, 0.0, 0.0, True, p.weight)
    pitch = []
    for _ in range(600):
        batch.step()
        pitch.append(dyn.euler_from_quaternion(batch.x[:, 6:10])[0, 1] / amplitude)
    t = np.arange(1, 601) * 0.002
    model = horizontal_model(p, 1e-3).step_response(t)  # a_cmd -> a has the gain of theta_d -> theta
    assert model[-1] == pytest.approx(1.0, abs=0.08) and pitch[-1] == pytest.approx(1.0, abs=0.08)
    assert np.abs(model - np.array(pitch)).max() < 0.06
    assert horizontal_model(p, hold_delay(100)).dc_gain() == pytest.approx(1.0)
    assert vertical_model(p, hold_delay(100)).dc_gain() == pytest.approx(1.0)


def test_deviation_coordinates_reproduce_the_absolute_inner_loop():
    """e_dd = a - a_d with the inner loop driven by a_d + u, against the plant's deviation form driven by
    u and the jerk of a_d (B3): the same tracking error (this pins B3's sign)."""
    p = PROFILES["paper"]
    inner = horizontal_model(p, hold_delay(100))
    plant = GeneralisedPlant.from_weights(HinfWeights(), inner=inner)
    rng = np.random.default_rng(3)
    dt, steps = 1e-3, 3000
    a_d = np.cumsum(rng.normal(0, 1.0, steps)) * 0.05 + np.where(np.arange(steps) > 1000, 1.5, 0.0)
    u = np.sin(np.arange(steps) * dt * 7.0) * 0.3
    s_abs = -np.linalg.solve(inner.A, inner.B)[:, 0] * a_d[0]  # at rest with the first a_d
    e_abs = np.zeros(3)
    x = np.zeros(plant.states)
    for k in range(1, steps):
        jerk = (a_d[k] - a_d[k - 1]) / dt
        e_abs = e_abs + dt * np.array([e_abs[1], e_abs[2], float((inner.C @ s_abs)[0]) - a_d[k - 1]])
        s_abs = s_abs + dt * (inner.A @ s_abs + inner.B[:, 0] * (a_d[k - 1] + u[k]))
        x = x + dt * (plant.A @ x + plant.B2[:, 0] * u[k] + plant.B3[:, 0] * jerk)
    assert np.allclose(x[:3], e_abs, atol=2e-3 * max(1.0, np.abs(e_abs).max()))
    assert np.abs(e_abs[1]) > 1e-3  # the lag did make an error


@pytest.mark.parametrize("name", ["paper", "crazyflie21", "px4_x500"])
def test_default_design_norm_bound_and_damping_with_the_inner_loop(name):
    """The default design (inner loop, shaped disturbance, torque disturbance, control-rate weight):
    two independent norm computations agree and respect gamma; closed with the linearised inner
    loop of the nominal and of a 30 % heavier-inertia vehicle, the loop is stable and its least
    damped mode keeps a damping ratio above 0.15 (the old design, without the inner loop, had a
    0.06-damped 5 rad/s mode: the 1.3 s oscillation - and went unstable at +30 % inertia)."""
    p = PROFILES[name]
    design = NLHinfDesign.for_profile(p, 100.0, max_acceleration=1.0 if name == "crazyflie21" else 2.0)
    c = design.controllers()[0]
    A, B, C = c.closed_loop()
    assert np.max(np.linalg.eigvals(A).real) < 0
    ham = hinf_norm(A, B, C)
    assert ham == pytest.approx(hinf_norm_sweep(A, B, C)[0], rel=2e-3)
    assert ham <= c.gamma * (1 + 1e-6)
    for factor in (1.0, 1.3):
        true = horizontal_model(p, hold_delay(100), inertia=np.asarray(p.inertia) * factor)
        assert _least_damping(c, true) > 0.15
    old = synthesise(HinfWeights.for_bandwidth(1.0, position_noise=0.02, velocity_noise=0.05, integral_noise=0.02))
    if name == "paper":
        assert _least_damping_static(old, horizontal_model(p, hold_delay(100))) < 0.1


def _closed_with(c, true, drive_rate: bool):
    """Plant [int, e, e_dot, true inner states (, u)] with the controller's estimator; the controller's own
    copy of u (a control-rate design) is the plant's."""
    plant = c.plant
    k = true.states
    n = 3 + k + (1 if drive_rate else 0)
    At = np.zeros((n, n))
    At[0, 1] = At[1, 2] = 1.0
    At[2, 3:3 + k] = true.C[0]
    At[3:3 + k, 3:3 + k] = true.A
    Bt = np.zeros((n, 1))
    if drive_rate:
        At[3:3 + k, n - 1] = true.B[:, 0]
        Bt[n - 1, 0] = 1.0
    else:
        Bt[3:3 + k, 0] = true.B[:, 0]
    C2 = np.eye(3, n)
    ak = c.estimator_matrix + plant.B2 @ c.F
    if not drive_rate:
        return np.block([[At, Bt @ c.F], [c.G @ C2, ak]])
    ku = plant.control_state
    keep = [i for i in range(plant.states) if i != ku]
    eu = np.eye(1, n, n - 1)
    return np.block([[At + Bt @ c.F[:, ku:ku + 1] @ eu, Bt @ c.F[:, keep]],
                     [c.G[keep] @ C2 + ak[np.ix_(keep, [ku])] @ eu, ak[np.ix_(keep, keep)]]])


def _damping(acl) -> float:
    ev = np.linalg.eigvals(acl)
    if ev.real.max() >= 0:
        return -1.0
    osc = ev[np.abs(ev.imag) > 0.1]
    return float(np.min(-osc.real / np.abs(osc))) if osc.size else 1.0


def _least_damping(c, true) -> float:
    return _damping(_closed_with(c, true, drive_rate=True))


def _least_damping_static(c, true) -> float:
    return _damping(_closed_with(c, true, drive_rate=False))


def test_reset_with_a_setpoint_starts_the_estimate_at_the_true_error():
    from flightops.control.nlhinf import nlhinf_outer_loop
    from flightops.setpoints import Setpoint
    from flightops.vehicle.profiles import get_profile

    loop = nlhinf_outer_loop(get_profile("paper"), 100.0)
    setpoint = Setpoint(0.0, np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.0]), np.zeros(3), 0.0, -1)
    loop.reset(0.0, np.array([0.0, 0.0, 1.5]), np.array([0.0, 0.0, -0.9]), setpoint)
    estimate = loop.batch.xhat[0]
    assert estimate[2, 1] == 0.5 and estimate[2, 2] == -0.9  # z error and its rate
    loop.reset(0.0, np.array([0.0, 0.0, 1.5]), np.array([0.0, 0.0, -0.9]))
    assert not loop.batch.xhat.any()  # without a setpoint: zero error


def test_the_estimate_follows_the_error_while_the_integral_is_held():
    """A vehicle held 0.5 m off its setpoint for 10 s: the error integral reaches its limit (and is
    frozen while the command saturates). The estimator's copy of the integral is reset with it, so
    its estimate of the error stays the measured one; before, it explained the stalled integral
    by a smaller error (0.15 m too small in a Monte Carlo flight)."""
    from flightops.control.nlhinf import nlhinf_outer_loop
    from flightops.setpoints import Setpoint
    from flightops.vehicle.profiles import get_profile

    loop = nlhinf_outer_loop(get_profile("paper"), 100.0)
    setpoint = Setpoint(0.0, np.array([0.0, 0.0, 1.0]), np.zeros(3), np.zeros(3), 0.0, -1)
    held = np.array([0.5, 0.0, 1.0])
    loop.reset(0.0, held, np.zeros(3), setpoint)
    for k in range(1000):
        command = loop.update(k * 0.01, held, np.zeros(3), 0.0, setpoint)
    assert command.error[0] == pytest.approx(loop.batch.integral_limit)  # the integral is at its limit
    assert command.estimate[3] == pytest.approx(0.5, abs=0.02)  # x error estimated as measured
    assert command.estimate[0] == pytest.approx(command.error[0], abs=0.05)  # and its integral too


def _fall_caught_low(profile_name: str, height: float, speed: float, seconds: float = 5.0):
    """A vehicle 'height' m below its hover setpoint and falling at 'speed' m/s, flown as a point mass
    with the commanded force (an instant inner loop) and the profile's drag. (highest z, time at full thrust)."""
    from flightops.control.nlhinf import NLHinfBatch
    from flightops.vehicle.profiles import GRAVITY

    profile = PROFILES[profile_name]
    loop = NLHinfBatch(profile, 1, 100.0)
    position, velocity = np.array([[0.0, 0.0, -height]]), np.array([[0.0, 0.0, -speed]])
    zero = np.zeros((1, 3))
    loop.reset(0.0, position, velocity, zero, zero)
    highest, at_full = -np.inf, 0
    for _ in range(int(seconds * 100)):
        command, _, _ = loop.update(position, velocity, zero, zero, zero, np.zeros(1))
        at_full += command.thrust[0] >= loop.limits.thrust_max - 1e-9
        acceleration = (command.force[0] - np.asarray(profile.drag_translational) * velocity[0]) / profile.mass
        acceleration[2] -= GRAVITY
        for _ in range(10):  # 1 ms steps
            velocity = velocity + acceleration * 1e-3
            position = position + velocity * 1e-3
        highest = max(highest, float(position[0, 2]))
    return highest, at_full / 100.0


@pytest.mark.parametrize("name", ["paper", "crazyflie21", "px4_x500"])
@pytest.mark.parametrize("speed", [1.5, 3.0])
def test_a_fall_caught_at_full_thrust_does_not_fly_away(name, speed):
    """Full thrust catches the fall; the anti-windup must let the robust term come off the limit once
    the vehicle rises. Stopping its rate both ways held full thrust while the drag feed-forward grew
    with the climb: every profile flew 45-140 m up in 5 s (the e2e tracking-error flight once went to
    14 m). Now the overshoot stays under 0.3 m and full thrust lasts the catch only."""
    highest, at_full = _fall_caught_low(name, 0.3, speed)
    assert highest < 0.3, highest
    assert at_full < 1.5, at_full


def _hover_against_a_push(design, push_tilt_deg: float, seconds: float = 20.0, spin: float = 0.0):
    """The paper vehicle as a point mass (instant inner loop) hovering at the origin while a steady
    horizontal push needs ``push_tilt_deg`` of tilt, its heading turning at ``spin`` rad/s:
    (largest horizontal error m, largest command tilt deg)."""
    from flightops.control.nlhinf import NLHinfBatch, default_limits
    from flightops.vehicle.profiles import GRAVITY

    profile = PROFILES["paper"]
    loop = NLHinfBatch(profile, 1, 100.0, design, default_limits(profile, np.radians(25.0)))
    push = np.array([profile.mass * GRAVITY * np.tan(np.radians(push_tilt_deg)), 0.0, 0.0])
    position, velocity, zero = np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3))
    loop.reset(0.0, position, velocity, zero, zero)
    worst, steepest = 0.0, 0.0
    for k in range(int(seconds * 100)):
        command, _, _ = loop.update(position, velocity, zero, zero, zero, np.zeros(1), np.array([spin * k * 0.01]))
        f = command.force[0]
        steepest = max(steepest, float(np.degrees(np.arctan2(np.hypot(f[0], f[1]), f[2]))))
        acceleration = (f + push - np.asarray(profile.drag_translational) * velocity[0]) / profile.mass
        acceleration[2] -= GRAVITY
        for _ in range(10):
            velocity = velocity + acceleration * 1e-3
            position = position + velocity * 1e-3
        worst = max(worst, float(np.hypot(*position[0, :2])))
    return worst, steepest


def test_the_envelope_is_released_for_a_vehicle_pushed_beyond_it():
    """A push that needs 17° cannot be held within the 15° envelope: without the release the vehicle is
    blown away (as one Table I vehicle drifted 48 m). Released 0.5 m off, it holds, never past the
    mission's 25°, and the envelope closes again once the push is gone (here: never, so it stays open)."""
    from flightops.control.nlhinf import NLHinfDesign

    design = NLHinfDesign.for_profile(PROFILES["paper"])
    assert design.envelope_release == 5.0
    pinned, pinned_tilt = _hover_against_a_push(replace(design, envelope_release=None), 17.0)
    released, released_tilt = _hover_against_a_push(design, 17.0)
    assert pinned > 5.0 and pinned_tilt <= 15.0 + 1e-6
    assert released < 1.0 and 17.0 < released_tilt <= 25.0 + 1e-6
    # a push the envelope can hold never opens it
    inside, inside_tilt = _hover_against_a_push(design, 10.0)
    assert inside < 0.5 and inside_tilt <= 15.0 + 1e-6  # the push arrives at once: 0.27 m


def test_the_envelope_stays_closed_for_a_spinning_vehicle():
    """A vehicle whose yaw torque beats the rotors spins, and its tilt loop resonates near this loop's
    crossover; released, one such Table I vehicle of 500 crashed. Its envelope stays closed.

    The point mass here has no attitude loop, so the spin compensator (control/spin.py, which makes up
    for a spinning attitude loop and may lead the command past 15° for a moment) is left out: this
    test is about the release gate only."""
    from dataclasses import replace

    from flightops.control.nlhinf import SPIN_RATE, NLHinfDesign

    design = replace(NLHinfDesign.for_profile(PROFILES["paper"]), spin_compensation=False)
    _, spinning_tilt = _hover_against_a_push(design, 17.0, spin=3.0 * SPIN_RATE)
    _, slow_turn_tilt = _hover_against_a_push(design, 17.0, spin=0.5 * SPIN_RATE)
    assert spinning_tilt <= 15.0 + 1e-6
    assert slow_turn_tilt > 17.0  # a heading that turns slowly is no spin
