"""The 6-DOF model (eq. 3) against independent methods, and the ground/crash/limit behaviour."""

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flightops.vehicle import PROFILE_NAMES
from flightops.vehicle import dynamics as dyn
from flightops.vehicle.attitude import InnerLoop
from flightops.vehicle.profiles import PROFILES, get_profile
from flightops.errors import InputError

ZERO = np.zeros((1, 3))


def test_profile_names_match_the_profiles():
    assert tuple(PROFILES) == PROFILE_NAMES
    with pytest.raises(InputError):
        get_profile("nope")


@pytest.mark.parametrize("name", PROFILE_NAMES)
def test_hover_is_an_equilibrium(name):
    profile = PROFILES[name]
    p = dyn.BatchParameters.from_profile(profile)
    x = dyn.hover_state(profile, [0.5, -1.0, 2.0])
    cmd = x[:, dyn.ROTORS].copy()
    for _ in range(1000):
        x = dyn.rk4_step(x, cmd, p, ZERO, ZERO, 0.002)
    assert np.allclose(x[0, :3], [0.5, -1.0, 2.0], atol=1e-9)
    assert np.allclose(x[0, 3:6], 0.0, atol=1e-9)


@pytest.mark.parametrize("name", PROFILE_NAMES)
def test_hover_thrust_and_command_maps(name):
    profile = PROFILES[name]
    # the thrust map's hover command holds the weight, and newtons -> command -> newtons round-trips
    m = profile.thrust_map
    for newtons in (0.3 * profile.weight, profile.weight, 1.2 * profile.weight):
        assert m.to_newtons(m.to_command(newtons)) == pytest.approx(newtons, rel=1e-9)
    if m.kind == "px4_normalised":
        assert m.to_command(profile.weight) == pytest.approx(m.hover_command)
        assert 0.35 <= m.hover_command <= 0.65
    assert profile.thrust_max > 1.5 * profile.weight


def _independent_derivative(profile, mass, inertia, drag_t, drag_r, force, torque, speed_cmd):
    """The quadrotor written again from its physics, not from ``dynamics.py``: the attitude as a rotation
    matrix (R_dot = R [w]x), the rotor torques as cross products of hub position and thrust plus the
    reaction torques (direction x (torque_ratio x thrust + rotor inertia x spin-up), the profile's
    documented convention), Euler's equation solved with the full inertia. For scipy to integrate."""
    r = profile.rotors
    azimuths = np.deg2rad([45.0, -45.0, -135.0, 135.0])
    hubs = r.arm_length * np.column_stack([np.cos(azimuths), np.sin(azimuths), np.zeros(4)])
    spin = np.array([1.0, -1.0, 1.0, -1.0])

    def f(_t, y):
        v, rot, w, speeds = y[3:6], y[6:15].reshape(3, 3), y[15:18], y[18:22]
        speeds_dot = (speed_cmd - speeds) / np.where(speed_cmd > speeds, r.time_constant_up, r.time_constant_down)
        thrusts = r.thrust_coefficient * speeds ** 2
        accel = (rot[:, 2] * thrusts.sum() - drag_t * v + force) / mass - np.array([0.0, 0.0, 9.81])
        moment = sum(np.cross(hubs[i], [0.0, 0.0, thrusts[i]]) for i in range(4))
        moment = moment + np.array([0.0, 0.0, float(spin @ (r.torque_ratio * thrusts + r.rotor_inertia * speeds_dot))])
        w_dot = np.linalg.solve(inertia, moment + torque - drag_r * w - np.cross(w, inertia @ w))
        skew = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
        return np.concatenate([v, accel, (rot @ skew).ravel(), w_dot, speeds_dot])

    return f


@pytest.mark.parametrize("name", PROFILE_NAMES)
def test_rk4_matches_an_independently_written_model(name):
    """Our RK4 at 500 Hz against a model written separately (:func:`_independent_derivative`) and
    integrated by scipy's DOP853 at tight tolerance: an asymmetric rotor command (torque about all three
    axes; the Crazyflie's inertia has products), rotors speeding up on two arms and down on the others,
    linear drag, rotational drag and disturbances, over 1.5 s."""
    profile = PROFILES[name]
    p = dyn.BatchParameters.from_profile(profile)
    x0 = dyn.hover_state(profile, [0.0, 0.0, 5.0])
    hover = x0[0, dyn.ROTORS]
    cmd = hover * np.array([1.02, 0.99, 1.01, 0.985])
    force = np.array([0.3, -0.2, 0.1]) * profile.mass  # N: 0.3 m/s^2 and less
    torque = np.array([0.2, -0.1, 0.3]) * profile.inertia[0, 0]  # N·m: 0.1-0.3 rad/s^2
    f = _independent_derivative(profile, profile.mass, profile.inertia, profile.drag_translational,
                                profile.drag_rotational, force, torque, cmd)
    y0 = np.concatenate([x0[0, :6], np.eye(3).ravel(), np.zeros(3), hover])
    ref = solve_ivp(f, (0.0, 1.5), y0, method="DOP853", rtol=1e-11, atol=1e-12).y[:, -1]
    x = x0.copy()
    for _ in range(750):
        x = dyn.rk4_step(x, cmd[None, :], p, force[None, :], torque[None, :], 0.002)
    ours = dyn.rotation_matrices(x[:, dyn.QUAT])[0]
    assert np.abs(x[0, :6] - ref[:6]).max() < 1e-6 * max(1.0, np.abs(ref[:6]).max())
    assert np.abs(ours - ref[6:15].reshape(3, 3)).max() < 1e-6
    assert np.abs(x[0, dyn.RATES] - ref[15:18]).max() < 1e-5 * max(1.0, np.abs(ref[15:18]).max())
    assert np.abs(x[0, dyn.ROTORS] - ref[18:22]).max() < 1e-6 * hover.max()
    assert np.abs(ref[15:18]).min() > 1e-3  # it turned about every axis


def test_torque_free_rotation_conserves_energy_and_angular_momentum():
    """Rotors stopped, no drag: kinetic energy 1/2 w'Jw and world angular momentum R J w are constant
    (the gyroscopic term w x Jw with the full inertia, Ixy included)."""
    profile = PROFILES["paper"]
    p = dyn.BatchParameters.from_profile(profile, drag_rotational=np.zeros((1, 3)))
    x = dyn.hover_state(profile, [0, 0, 100.0])
    x[:, dyn.ROTORS] = 0.0
    x[:, dyn.RATES] = [3.0, -2.0, 1.5]
    cmd = np.zeros((1, 4))
    J = profile.inertia

    def invariants(x):
        w = x[0, dyn.RATES]
        R = dyn.rotation_matrices(x[:, dyn.QUAT])[0]
        return 0.5 * w @ J @ w, R @ J @ w

    e0, h0 = invariants(x)
    for _ in range(1000):
        x = dyn.rk4_step(x, cmd, p, ZERO, ZERO, 0.002)
    e1, h1 = invariants(x)
    assert abs(e1 - e0) < 1e-7 * e0
    assert np.abs(h1 - h0).max() < 1e-7 * np.linalg.norm(h0)
    assert np.linalg.norm(x[0, dyn.RATES] - [3.0, -2.0, 1.5]) > 0.1  # it really tumbled (non-principal axes)


def test_rotor_saturation_limits_thrust_and_climb():
    profile = PROFILES["px4_x500"]
    p = dyn.BatchParameters.from_profile(profile)
    loop = InnerLoop(profile)
    thrusts = loop.mix_thrusts(np.array([10 * profile.weight]), np.array([[0.5, -0.3, 0.2]]))
    assert np.all(thrusts <= profile.rotors.thrust_max + 1e-12) and np.all(thrusts >= profile.rotors.thrust_min - 1e-12)
    speeds = dyn.speeds_for_thrusts(np.full((1, 4), 1e6), p)
    assert np.all(speeds == profile.rotors.speed_max)
    x = dyn.hover_state(profile, [0, 0, 1.0])
    for _ in range(500):
        x = dyn.rk4_step(x, speeds, p, ZERO, ZERO, 0.002)
    climb = x[0, 5]
    top = (profile.thrust_max - profile.weight) / profile.mass  # without drag, the fastest acceleration
    assert 0 < climb < top * 1.0 + 1e-9


def test_ground_contact_rest_soft_and_hard_landings_and_tipping():
    profile = PROFILES["crazyflie21"]
    p = dyn.BatchParameters.from_profile(profile, n=3)
    x = dyn.ground_state(profile, np.zeros(3), n=3)
    x[1, 2] = 0.02  # 2 cm above ground: a soft landing
    x[2, 2] = 3.0  # 3 m: hits at ~7.7 m/s, a crash
    on_ground = x[:, 2] <= 0
    hard = np.zeros(3, dtype=bool)
    for _ in range(1000):
        x = dyn.rk4_step(x, np.zeros((3, 4)), p, np.zeros((3, 3)), np.zeros((3, 3)), 0.002)
        c = dyn.ground_contact(x, on_ground, profile.crash_speed, profile.tip_angle)
        hard |= c.hard_landing
        on_ground = c.on_ground
    assert np.all(x[:, 2] == 0.0) and np.all(on_ground)  # nobody falls through
    assert list(hard) == [False, False, True]
    assert np.all(x[:, 3:6] == 0.0)
    tilted = dyn.ground_state(profile, np.zeros(3))
    tilted[:, dyn.QUAT] = dyn.quaternion_from_euler(np.radians([70.0]), [0.0], [0.0])
    c = dyn.ground_contact(tilted, np.array([True]), profile.crash_speed, profile.tip_angle)
    assert c.tipped[0]


try:
    import rotorpy  # noqa: F401
    from rotorpy.vehicles.multirotor import Multirotor
    HAVE_ROTORPY = True
except Exception:  # pragma: no cover - bench extra
    HAVE_ROTORPY = False


def _rotorpy_params(profile):
    r = profile.rotors
    pos = r.positions
    J = profile.inertia
    return {"mass": profile.mass, "Ixx": J[0, 0], "Iyy": J[1, 1], "Izz": J[2, 2], "Ixy": J[0, 1], "Ixz": J[0, 2],
            "Iyz": J[1, 2], "num_rotors": 4, "rotor_pos": {f"r{i + 1}": pos[i] for i in range(4)},
            "rotor_directions": dyn.ROTOR_DIRECTIONS.astype(int), "rI": np.zeros(3), "c_Dx": 0.0, "c_Dy": 0.0,
            "c_Dz": 0.0, "k_eta": r.thrust_coefficient, "k_m": r.thrust_coefficient * r.torque_ratio, "k_d": 0.0,
            "k_z": 0.0, "k_h": 0.0, "k_flap": 0.0, "tau_m": r.time_constant_up, "rotor_speed_min": 0.0,
            "rotor_speed_max": 1e5, "motor_noise_std": 0.0}


@pytest.mark.skipif(not HAVE_ROTORPY, reason="RotorPy (bench extra) is not installed")
@pytest.mark.parametrize("case", ["hover", "thrust_step", "torque_step"])
def test_dynamics_agree_with_rotorpy(case):
    """Same profile (crazyflie21: full inertia with products), same rotor-speed commands, 2 s.

    RotorPy's drag is quadratic parasitic plus rotor H-force drag, ours the paper's linear K_xi and
    K_eta: both are switched off (aero=False, K = 0) so the compared models are the same rigid body,
    rotor-speed lag, thrust and drag torque. RotorPy integrates each 2 ms step with scipy's
    RK45; tolerance 1 mm and 1e-4 in the quaternion."""
    profile = PROFILES["crazyflie21"]
    p = dyn.BatchParameters.from_profile(profile, drag_translational=np.zeros((1, 3)), drag_rotational=np.zeros((1, 3)))
    # RotorPy has no reaction torque of a rotor spinning up (its yaw torque is k_m omega^2 only):
    # switched off here too, as the drag is (the profile's rotor_inertia is tested on its own).
    p = dataclasses.replace(p, spin_reaction=np.zeros(4))
    x = dyn.hover_state(profile, [0.0, 0.0, 10.0])
    hover = x[0, dyn.ROTORS].copy()
    factor = {"hover": [1, 1, 1, 1], "thrust_step": [1.05] * 4, "torque_step": [1.004, 0.998, 1.001, 0.997]}[case]
    cmd = hover * np.array(factor)
    quad = Multirotor(_rotorpy_params(profile), control_abstraction="cmd_motor_speeds", aero=False,
                      integrator_kwargs={"method": "RK45", "rtol": 1e-9, "atol": 1e-11})
    state = {"x": np.array([0.0, 0.0, 10.0]), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3),
             "wind": np.zeros(3), "rotor_speeds": hover.copy()}
    import rotorpy.vehicles.multirotor as mr
    g_rotorpy = 9.81
    assert g_rotorpy == dyn.GRAVITY
    for _ in range(1000):
        state = quad.step(state, {"cmd_motor_speeds": cmd}, 0.002)
        x = dyn.rk4_step(x, cmd[None, :], p, ZERO, ZERO, 0.002)
    q_ours = x[0, dyn.QUAT]
    q_theirs = np.array([state["q"][3], *state["q"][:3]])  # RotorPy is x, y, z, w
    assert np.abs(x[0, :3] - state["x"]).max() < 1e-3
    assert np.abs(x[0, 3:6] - state["v"]).max() < 1e-3
    assert min(np.abs(q_ours - q_theirs).max(), np.abs(q_ours + q_theirs).max()) < 1e-4
    assert np.abs(x[0, dyn.ROTORS] - state["rotor_speeds"]).max() < 1e-3 * hover.max()
    del mr


@pytest.mark.parametrize("name", PROFILE_NAMES)
def test_compiled_step_matches_the_numpy_reference(name):
    """The numba step (flightops.vehicle.fast_step) against the numpy reference (attitude.py, dynamics.py):
    six Table I vehicles, random attitude, yaw and thrust commands held 10 ms each, starting near the
    ground (contact, landing) - the same states to rounding, the same ground contacts and charge."""
    from flightops.sim.randomness import vehicle_rngs
    from flightops.sim.uncertainty import UncertaintyModel
    from flightops.sim.vehicles import VehicleBatch

    profile = PROFILES[name]
    batches = [VehicleBatch(profile, vehicle_rngs(3, 6), dyn.hover_state(profile, [0, 0, 0.3], 6), 500.0,
                            UncertaintyModel.table1(), engine=engine) for engine in ("numpy", "compiled")]
    rng = np.random.default_rng(7)
    worst = 0.0
    for k in range(600):
        if k % 5 == 0:
            roll, pitch, yaw = rng.normal(0, 0.15, 6), rng.normal(0, 0.15, 6), rng.normal(0, 1.0, 6)
            thrust = profile.weight * rng.uniform(0.3, 1.6, 6)
            absolute = rng.random(6) < 0.5
            for b in batches:
                b.set_attitude(roll, pitch, yaw, yaw, absolute, thrust)
        for b in batches:
            b.step()
        scale = 1.0 + np.abs(batches[0].x)  # rotor speeds are ~1e3 rad/s: compare relative to size
        worst = max(worst, float((np.abs(batches[0].x - batches[1].x) / scale).max()))
        assert np.array_equal(batches[0].on_ground, batches[1].on_ground)
    assert worst < 1e-8
    assert np.allclose(batches[0].charge_used, batches[1].charge_used, rtol=1e-10)
    assert np.array_equal(batches[0].crashed, batches[1].crashed)
    assert np.abs(batches[0].x[:, 3:6]).max() > 0.1  # they did move


def _tilt_error_history(yaw_error: float, yaw_weight: float | None = None) -> np.ndarray:
    """Angle (deg) between the body z axis and the one the setpoint asks for, every 2 ms over 2 s."""
    profile = PROFILES["paper"]
    loop = InnerLoop(profile)
    if yaw_weight is not None:
        loop.yaw_weight = yaw_weight
    p = dyn.BatchParameters.from_profile(profile)
    x = dyn.hover_state(profile, [0.0, 0.0, 10.0])
    z_target = dyn.rotation_matrices(dyn.quaternion_from_euler([0.15], [-0.1], [yaw_error]))[0][:, 2]
    angles = []
    for _ in range(1000):
        thrusts = loop.update(x[:, dyn.QUAT], x[:, dyn.RATES], np.array([0.15]), np.array([-0.1]), np.array([yaw_error]),
                              np.array([0.0]), np.array([True]), np.array([profile.weight]), 0.002)
        x = dyn.rk4_step(x, dyn.speeds_for_thrusts(thrusts, p), p, ZERO, ZERO, 0.002)
        z_now = dyn.rotation_matrices(x[:, dyn.QUAT])[0][:, 2]
        angles.append(np.degrees(np.arccos(np.clip(z_now @ z_target, -1, 1))))
    return np.array(angles)


def test_px4_tilt_priority_keeps_the_thrust_direction_under_a_large_yaw_error():
    """A 150° yaw error (a yaw disturbance beyond the rotors' authority leaves one) must not slow the
    thrust axis: with PX4's tilt priority the body z axis reaches the setpoint's almost as fast as
    with no yaw error; the full-attitude error (yaw weight 1) takes several times longer."""
    none, large = _tilt_error_history(0.0), _tilt_error_history(np.radians(150.0))
    full = _tilt_error_history(np.radians(150.0), yaw_weight=1.0)
    assert none[-1] < 0.5 and large[-1] < 0.5
    assert large[200] < 2.5 and none[200] < 1.0  # 0.4 s after the step
    assert full[200] > 5.0  # what the priority buys


def test_spinning_rotors_up_turns_the_body_the_other_way_at_once():
    """The rotors' spin-up reacts on the body's yaw (RotorSet.rotor_inertia): at the instant two rotors of one
    direction are commanded faster, before their drag torque has changed, the yaw acceleration is
    sum(direction * I_r * omega_dot) / J, with the sign of the drag torque those rotors will add; a profile
    without rotor inertia gets none."""
    profile = PROFILES["crazyflie21"]
    assert profile.rotors.rotor_inertia > 0
    p = dyn.BatchParameters.from_profile(profile)
    x = dyn.hover_state(profile, [0.0, 0.0, 1.0])
    hover_speeds = x[:, dyn.ROTORS].copy()
    command = hover_speeds.copy()
    directions = profile.rotors.spin_reaction() / profile.rotors.rotor_inertia
    faster = directions > 0
    command[:, faster] += 200.0  # rad/s
    zero = np.zeros((1, 3))
    dx = dyn.derivative(x, command, p, zero, zero)
    omega_dot = 200.0 / profile.rotors.time_constant_up
    expected_torque = 2 * profile.rotors.rotor_inertia * omega_dot  # two rotors, direction +1
    expected = np.linalg.solve(profile.inertia, [0.0, 0.0, expected_torque])
    assert dx[0, dyn.RATES] == pytest.approx(expected, rel=1e-9, abs=1e-12)
    assert dx[0, 12] > 0  # the way the drag torque of those rotors pushes: the two agree in sign
    later = dyn.hover_state(profile, [0.0, 0.0, 1.0])
    later[:, dyn.ROTORS] = command  # once they spin faster, their drag torque turns the body the same way
    assert dyn.derivative(later, command, p, zero, zero)[0, 12] > 0
    paper = PROFILES["paper"]
    assert paper.rotors.rotor_inertia == 0.0
    pp = dyn.BatchParameters.from_profile(paper)
    xp = dyn.hover_state(paper, [0.0, 0.0, 1.0])
    assert dyn.derivative(xp, xp[:, dyn.ROTORS] * 1.1, pp, zero, zero)[0, dyn.RATES] == pytest.approx([0, 0, 0], abs=1e-9)


def test_world_to_body_is_the_transposed_rotation_matrix_of_the_batch_path():
    from flightops.vehicle.dynamics import rotation_matrices, world_to_body

    rng = np.random.default_rng(11)
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        v = rng.normal(size=3) * 10.0
        assert np.allclose(world_to_body(q, v), rotation_matrices(q.reshape(1, 4))[0].T @ v, atol=1e-12)
