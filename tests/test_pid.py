"""The static cascaded PID: design by hand, loop mechanics, and flight on every backend."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mjpid.apps.controllers import make_controller
from mjpid.control import CascadeDesign, CascadePID, LoopDesign
from mjpid.control.gains import BAND_PID_CONFIG
from mjpid.eval.metrics import episode_metrics
from mjpid.eval.rollout import run_episode
from mjpid.sim.physics import BACKENDS
from mjpid.tasks import load


def test_pole_placement_puts_the_poles_where_designed():
    d = LoopDesign(bandwidth=4.0, damping=0.7, integral_ratio=0.3)
    kp, ki, kd = d.gains()
    # Hand expansion of (s + 1.2)(s^2 + 5.6 s + 16) = s^3 + 6.8 s^2 + 22.72 s + 19.2
    assert (kd, kp, ki) == pytest.approx((6.8, 22.72, 19.2))
    poles = np.sort_complex(d.closed_loop_poles())
    expected = np.sort_complex(
        np.array([-1.2, -2.8 + 4 * np.sqrt(1 - 0.49) * 1j, -2.8 - 4 * np.sqrt(1 - 0.49) * 1j])
    )
    np.testing.assert_allclose(poles, expected, atol=1e-9)


def test_committed_design_loads_and_records_its_source():
    design = CascadeDesign.load()
    assert design.integral_mode == "back_calculation" and "tune_static_pid.py" in design.source
    assert "tune_static_pid.py" in CascadeDesign.load(BAND_PID_CONFIG).source
    assert design.axis_gains().shape == (4, 3)
    assert np.all(design.axis_gains() > 0)


def _obs(**over):
    obs = {
        "position": np.array([0.0, 0.0, 1.0]),
        "velocity": np.zeros(3),
        "euler": np.zeros(3),
        "euler_rates": np.zeros(3),
        "reference_position": np.array([0.0, 0.0, 1.0]),
        "reference_velocity": np.zeros(3),
        "reference_yaw": np.array([0.0]),
    }
    obs.update({k: np.asarray(v, float) for k, v in over.items()})
    return obs


@pytest.fixture()
def pid(reference):
    return CascadePID(reference[1], dt=0.01)


@pytest.fixture()
def band_pid(reference):
    return CascadePID(reference[1], CascadeDesign.load(BAND_PID_CONFIG), dt=0.01)


def test_at_the_setpoint_it_commands_hover(pid, reference):
    p = reference[1]
    out = pid.act(_obs())
    np.testing.assert_allclose(out.thrusts, p.hover_thrust, rtol=1e-12)
    assert not out.saturated
    np.testing.assert_allclose(out.errors, 0.0)


def test_position_error_tilts_toward_the_target_with_yaw_compensation(pid):
    # Target 1 m ahead in world x: pitch forward (theta > 0), no roll.
    out = pid.act(_obs(reference_position=[1.0, 0.0, 1.0]))
    assert out.references[1] > 0 and abs(out.references[0]) < 1e-12
    # Same world target with the vehicle yawed +90 deg: world x is now body -y: roll right (phi > 0).
    pid.reset()
    out = pid.act(_obs(reference_position=[1.0, 0.0, 1.0], euler=[0, 0, np.pi / 2]))
    assert out.references[0] > 0 and abs(out.references[1]) < 1e-9


def test_tilt_setpoint_is_limited(pid):
    out = pid.act(_obs(reference_position=[100.0, -100.0, 1.0]))
    limit = np.radians(pid.design.max_tilt_deg)
    assert abs(out.references[0]) <= limit + 1e-12 and abs(out.references[1]) <= limit + 1e-12
    assert max(abs(out.references[0]), abs(out.references[1])) == pytest.approx(limit)


def test_altitude_thrust_compensates_gravity_and_tilt(pid, reference):
    p = reference[1]
    tilt = np.radians(20)
    out = pid.act(_obs(euler=[tilt, 0.0, 0.0]))
    assert out.inputs[0] == pytest.approx(p.mass * p.gravity / np.cos(tilt))


def test_yaw_error_wraps_around_pi(pid):
    out = pid.act(_obs(euler=[0, 0, -np.pi + 0.01], reference_yaw=[np.pi - 0.01]))
    assert out.errors[2, 0] == pytest.approx(-0.02)


def test_derivative_is_on_measurement_so_a_step_does_not_kick(pid):
    out = pid.act(_obs(reference_position=[0.0, 0.0, 2.0]))
    assert out.errors[3, 2] == 0.0  # e_d = z_ref' - z' = 0 despite the 1 m jump
    out = pid.act(_obs(velocity=[0, 0, 0.5]))
    assert out.errors[3, 2] == -0.5


def test_band_integral_is_clamped_separated_and_frozen_while_saturated(band_pid):
    pid = band_pid
    z_loop = pid.design.z
    # Inside the band it integrates, up to the clamp.
    for _ in range(5000):
        out = pid.act(_obs(position=[0.0, 0.0, 1.0 - 0.5 * z_loop.integral_band]))
    assert out.errors[3, 1] == pytest.approx(z_loop.integral_limit)
    # Outside the band it does not.
    pid.reset()
    out = pid.act(_obs(position=[0.0, 0.0, 1.0 - 2 * z_loop.integral_band]))
    assert out.errors[3, 1] == 0.0
    # After a saturated step the integral holds still.
    pid.reset()
    out = pid.act(_obs(reference_position=[0.0, 0.0, 1.0], euler=[0.0, 0.0, 3.0]))  # big yaw error
    pid._saturated = True
    held = pid.act(_obs(position=[0.0, 0.0, 1.0 - 0.5 * z_loop.integral_band])).errors[:, 1]
    np.testing.assert_array_equal(held, out.errors[:, 1])


def test_hover_recovers_from_a_random_initial_state():
    env = load("hover", seed=5, random_init=True, time_limit=8.0)
    ep = run_episode(env, CascadePID(env.physics.params))
    assert ep.termination == "time_limit"
    assert np.linalg.norm(ep.trajectory.position[-1] - [0, 0, 1]) < 0.01
    assert np.all(np.abs(ep.trajectory.euler[-1]) < 1e-3)


# Measured (mjpid eval --task square --backend B): RMSE x / y / z / xyz, m. The three
# models agree closely in closed loop, so one set of figures serves all backends.
SQUARE_RMSE = {"x": 0.3119, "y": 0.2701, "z": 0.0245, "xyz": 0.4133}
# The original static PID (controller "pid_band"), as measured before the redesign.
BAND_SQUARE_RMSE = {"x": 0.3162, "y": 0.2739, "z": 0.0345, "xyz": 0.4197}


def _fly_square(backend, controller="pid", **kwargs):
    env = load("square", backend=backend, seed=0, **kwargs)
    ctrl = make_controller(controller, env.physics.params, env.control_timestep())
    episode = run_episode(env, ctrl)
    return episode_metrics(episode, env.task.reference, env.physics.params.hover_thrust)


@pytest.mark.parametrize(
    "backend",
    # The analytic backends integrate in Python: about 25 s of CPU for the 100 s square
    # each (MuJoCo: 4.5 s), so they fly in the slow suite (CI runs it).
    [b if b == "mujoco" else pytest.param(b, marks=pytest.mark.slow) for b in BACKENDS],
)
def test_static_pid_flies_the_square_on_every_backend(backend):
    m = _fly_square(backend)
    assert not m["crashed"] and m["termination"] == "time_limit"
    assert m["seconds"] == pytest.approx(100.0)
    for axis, value in SQUARE_RMSE.items():
        assert m["rmse_m"][axis] == pytest.approx(value, rel=0.005), axis
    assert m["step_response"]["max_overshoot_pct"] < 0.5  # measured 0.28%
    assert m["step_response"]["unsettled"] == 0
    assert m["saturation_frac"] < 0.01  # measured 0


def test_band_pid_keeps_its_square_figures():
    m = _fly_square("mujoco", "pid_band")
    for axis, value in BAND_SQUARE_RMSE.items():
        assert m["rmse_m"][axis] == pytest.approx(value, rel=0.005), axis
    assert 2.0 < m["step_response"]["max_overshoot_pct"] < 3.0  # measured 2.3%


def _point_mass_z(pid, params, seconds, *, z0=1.0, z_ref=1.0, extra_accel=0.0):
    """Fly the altitude loop on an ideal level point mass z'' = u1 / m - g + extra (exact
    integration over each control step); returns times and heights."""
    dt, z, v = pid.dt, z0, 0.0
    out = []
    for k in range(round(seconds / dt)):
        obs = _obs(position=[0.0, 0.0, z], velocity=[0.0, 0.0, v], reference_position=[0, 0, z_ref])
        u1 = pid.act(obs).inputs[0]
        a = min(u1, params.thrust_max.sum()) / params.mass - params.gravity + extra_accel
        z, v = z + v * dt + 0.5 * a * dt * dt, v + a * dt
        out.append((k * dt, z))
    return np.array(out)


def test_two_dof_step_follows_the_second_order_pole_pair(pid, reference):
    # b and the prefilter cancel the integral pole and the PI zero: a small z step reaches
    # y through w^2 / (s^2 + 2 zeta w s + w^2), whose response is written out here.
    loop = pid.design.z
    assert loop.setpoint_weight() == pytest.approx(1 / (1 + 2 * 0.9 * 0.25))
    traj = _point_mass_z(pid, reference[1], 6.0, z0=1.0, z_ref=1.1)
    w, zeta = loop.bandwidth, loop.damping
    wd = w * math.sqrt(1 - zeta**2)
    t = traj[:, 0] + pid.dt  # height after step k
    ideal = 1.0 + 0.1 * (
        1
        - np.exp(-zeta * w * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    )
    assert np.max(np.abs(traj[:, 1] - ideal)) < 0.1 * 0.03  # within 3 % of the step (discrete)
    overshoot = (traj[:, 1].max() - 1.1) / 0.1
    assert overshoot < 0.005  # the second-order pair alone: 0.15 %
    # The band PID's integral zero is not cancelled: its step overshoots more.
    band = CascadePID(reference[1], CascadeDesign.load(BAND_PID_CONFIG), dt=0.01)
    band_traj = _point_mass_z(band, reference[1], 6.0, z0=1.0, z_ref=1.05)
    assert (band_traj[:, 1].max() - 1.05) / 0.05 > 0.05


def test_two_dof_pid_removes_a_constant_load(pid, band_pid, reference):
    # A 30 % payload the controller does not know about: -0.3 g / 1.3 of acceleration.
    load_accel = -0.3 * reference[1].gravity / 1.3
    new = _point_mass_z(pid, reference[1], 15.0, extra_accel=load_accel)
    assert abs(new[-1, 1] - 1.0) < 1e-4
    # The band PID leaves it as a proportional offset (its integral never starts).
    old = _point_mass_z(band_pid, reference[1], 15.0, extra_accel=load_accel)
    assert 1.0 - old[-1, 1] > 0.2


def test_back_calculation_holds_the_integral_at_its_equilibrium(pid, reference):
    # 5 m below the setpoint the vertical command saturates at the clamp a_max; the
    # integral settles where e + (v - u) / (Ki Tt) = 0 with u = Kp e + Ki e_i, v = a_max
    # (the prefilter has converged to r by then, so e = r - y), far inside its clamp.
    loop, a_max = pid.design.z, pid.design.max_vertical_accel
    kp, ki, _ = loop.gains()
    tt = loop.tracking_time()
    assert tt == pytest.approx(2 * math.sqrt(kp / ki * loop.gains()[2] / kp))
    e = 5.0
    for _ in range(3000):
        out = pid.act(_obs(position=[0.0, 0.0, 1.0 - e], reference_position=[0, 0, 1.0]))
    expected = (a_max - kp * e + ki * tt * e) / ki
    assert out.errors[3, 1] == pytest.approx(expected, rel=1e-6)
    assert abs(expected) < loop.integral_limit
    assert out.commands[3] > a_max  # it did saturate


def test_near_full_thrust_the_attitude_keeps_its_torque(pid, band_pid, reference):
    # 3 m below the setpoint and 0.3 rad off in roll: the altitude loop asks for more
    # thrust than the rotors have. The 2-DOF PID lowers u1 so the roll torque fits; the
    # band PID lets the mixer squeeze the torque.
    p = reference[1]
    obs = _obs(position=[0.0, 0.0, -2.0], euler=[0.3, 0.0, 0.0])
    out = pid.act(obs)
    assert out.thrusts.max() <= p.thrust_max.max() + 1e-12
    achieved = pid.mixer.inputs(out.thrusts)
    assert achieved[1] == pytest.approx(out.inputs[1], rel=1e-9)  # the roll torque in full
    # Eq. 2: f = T/4 -+ tau_x / 2l on rotors 2, 4 (l = 0.23 m): T = 4 (f_max - |tau_x| / 2l)
    assert out.inputs[0] == pytest.approx(4 * (p.thrust_max[0] - abs(out.inputs[1]) / 0.46))
    band = band_pid.act(obs)
    assert band_pid.mixer.inputs(band.thrusts)[1] < 0.9 * band.inputs[1]


def test_the_prefilter_follows_a_smooth_reference_without_lag(pid):
    # A vehicle exactly on a reference climbing at 0.5 m/s: fed the reference's rate, the
    # prefilter stays on it and the weighted error is zero; a filter that did not know
    # the rate would lag by (1 - b) v Kp/Ki.
    v, dt = 0.5, pid.dt
    for k in range(200):
        z = 1.0 + v * k * dt
        out = pid.act(
            _obs(
                position=[0, 0, z],
                velocity=[0, 0, v],
                reference_position=[0, 0, z],
                reference_velocity=[0, 0, v],
            )
        )
        assert abs(out.errors[3, 0]) < 1e-9
    loop = pid.design.z
    pid.reset()
    for k in range(200):
        z = 1.0 + v * k * dt
        out = pid.act(_obs(position=[0, 0, z], reference_position=[0, 0, z]))
    # First-order low-pass of gain g per step on a ramp from rest on it: after k steps it
    # lags by v dt (1 - g) / g (1 - (1 - g)^k)  (-> v Kp/Ki for small dt, large k).
    g, k = 1 - math.exp(-dt / loop.prefilter_time()), 199
    lag = v * dt * (1 - g) / g * (1 - (1 - g) ** k)
    assert out.errors[3, 0] == pytest.approx(-(1 - loop.setpoint_weight()) * lag, rel=1e-9)


def _hand_errors(z_row):
    errors = np.zeros((4, 3))
    errors[3] = z_row
    return errors


@pytest.mark.parametrize("mode", ["pid", "pid_band"])
def test_a_step_change_of_ki_leaves_the_command_continuous(mode, pid, band_pid):
    # Held z error e_p = 0.1 m, integral 0.2 m s; z gains (Kp, Ki, Kd) = (4, 2, 3):
    # command 4 * 0.1 + 2 * 0.2 = 0.8 m/s^2. Ki doubled: the integral is rescaled to 0.1,
    # 4 * 0.1 + 4 * 0.1 = 0.8 again (without the rescaling it would jump to 1.2).
    ctrl = pid if mode == "pid" else band_pid
    obs = _obs()
    refs, meas = np.array([0.0, 0.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.0, 1.0])
    gains = np.ones((4, 3))
    gains[3] = (4.0, 2.0, 3.0)
    before = ctrl.apply_gains(obs, gains, refs, meas, _hand_errors((0.1, 0.2, 0.0)))
    assert before.commands[3] == pytest.approx(0.8, abs=1e-12)
    doubled = gains.copy()
    doubled[3, 1] = 4.0
    errors = _hand_errors((0.1, 0.2, 0.0))
    after = ctrl.apply_gains(obs, doubled, refs, meas, errors)
    assert errors[3, 1] == pytest.approx(0.1, abs=1e-15)  # rescaled in place
    assert after.commands[3] == pytest.approx(0.8, abs=1e-12)
    # Constant gains afterwards: nothing is rescaled.
    errors = _hand_errors((0.1, 0.2, 0.0))
    held = ctrl.apply_gains(obs, doubled, refs, meas, errors)
    assert errors[3, 1] == 0.2 and held.commands[3] == pytest.approx(1.2, abs=1e-12)


# Measured with the controller code before feed-forward and bumpless gain changes
# (commit d2c874b): sum of all positions (m) and all thrusts (N) over 40 s of the square.
UNCHANGED_TRAJECTORIES = {
    ("pid", "nominal"): (11806.55050504429, 25733.65982985987),
    ("pid", "payload_60_step"): (11787.720503496475, 29639.27863259471),
    ("pid_band", "nominal"): (11813.275451206136, 25715.894933941894),
}


@pytest.mark.parametrize(("controller", "scenario"), sorted(UNCHANGED_TRAJECTORIES))
def test_static_pid_trajectories_are_unchanged(controller, scenario):
    env = load("square", seed=0, scenario=scenario, time_limit=40.0)
    ep = run_episode(env, make_controller(controller, env.physics.params, env.control_timestep()))
    position, thrust = UNCHANGED_TRAJECTORIES[(controller, scenario)]
    assert float(ep.trajectory.position.sum()) == pytest.approx(position, rel=1e-12)
    assert float(ep.trajectory.thrusts.sum()) == pytest.approx(thrust, rel=1e-12)
    np.testing.assert_array_equal(ep.trajectory.feedforward, 0.0)
    assert ep.trajectory.feedforward.shape == (len(ep.trajectory), 4)


def test_feedforward_is_added_and_back_calculation_sees_the_total(pid, reference):
    # At the setpoint (all PID errors zero) a z feed-forward of 12 m/s^2 is the whole
    # command; the 10 m/s^2 clamp lets 10 through, so back-calculation steps the z
    # integral by dt (e_p + (10 - 12) / (Ki Tt)) = -0.02 / (Ki Tt). Had it seen the PID
    # part alone (0), the step would have been +0.1 / (Ki Tt).
    p = reference[1]
    obs = _obs()
    refs, meas, errors = pid.axis_errors(obs)
    np.testing.assert_allclose(errors, 0.0)
    ff = np.array([1.0, 0.0, 0.0, 12.0])
    out = pid.apply_gains(obs, pid.static_gains, refs, meas, errors, feedforward=ff)
    np.testing.assert_allclose(out.commands, ff, atol=1e-12)
    assert out.feedforward is ff
    assert out.inputs[0] == pytest.approx(p.mass * (p.gravity + 10.0))
    assert out.inputs[1] == pytest.approx(p.inertia[0] * 1.0)  # tau_x = Jx alpha, N m
    assert not out.saturated
    ki, tt = pid.static_gains[3, 1], pid._axis_tt[3]
    assert pid._axis_integral[3] == pytest.approx(0.01 * (-2.0) / (ki * tt), rel=1e-9)
    # roll: delivered in full, no back-calculation term
    assert pid._axis_integral[0] == pytest.approx(0.0, abs=1e-12)
