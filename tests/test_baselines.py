"""The field's non-learned references (`se3`, `indi`, `se3_l1`): each one's defining
property, checked against a hand computation or a second run, and flight everywhere."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mjpid.apps.controllers import CONTROLLER_NAMES, make_controller
from mjpid.control.indi import INDIController
from mjpid.control.l1 import SE3L1Controller
from mjpid.control.se3 import (
    GeometricDesign,
    SE3Controller,
    attitude_error,
    desired_rotation,
    limit_acceleration,
    rotation_from_euler,
    vee,
)
from mjpid.eval.rollout import run_episode
from mjpid.paths import MODELS_DIR, PACKAGE_DIR
from mjpid.sim.physics import BACKENDS
from mjpid.sim.state import QuadState, euler_to_quat, quat_to_matrix
from mjpid.sim.vehicle import allocation_inverse
from mjpid.tasks import load
from mjpid.tasks import scenarios as sc

BASELINES = ("se3", "indi", "se3_l1")
VEHICLES = {
    "+": None,
    "x": MODELS_DIR / "quadrotor_x.xml",
    "hexarotor": MODELS_DIR / "hexarotor.xml",
}


def _obs(**over):
    obs = {
        "position": np.array([0.0, 0.0, 1.0]),
        "velocity": np.zeros(3),
        "euler": np.zeros(3),
        "euler_rates": np.zeros(3),
        "body_rates": np.zeros(3),
        "reference_position": np.array([0.0, 0.0, 1.0]),
        "reference_velocity": np.zeros(3),
        "reference_yaw": np.array([0.0]),
    }
    obs.update({k: np.asarray(v, float) for k, v in over.items()})
    return obs


# ------------------------------------------------------------------------------------
# SO(3) by hand
def test_rotation_from_euler_is_the_quaternions_matrix():
    euler = np.array([0.3, -0.7, 2.1])
    np.testing.assert_allclose(
        rotation_from_euler(euler), quat_to_matrix(euler_to_quat(euler)), atol=1e-14
    )


def test_attitude_error_vee_map_by_hand():
    # R = Rx(a), R_d = I: R_d^T R - R^T R_d = Rx - Rx^T = [[0,0,0],[0,0,-2s],[0,2s,0]],
    # so e_R = (sin a, 0, 0).
    a = math.radians(150.0)
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    skew = rx - rx.T
    np.testing.assert_allclose(skew, [[0, 0, 0], [0, 0, -2 * math.sin(a)], [0, 2 * math.sin(a), 0]])
    np.testing.assert_allclose(vee(skew), [2 * math.sin(a), 0, 0])
    np.testing.assert_allclose(attitude_error(rx, np.eye(3)), [math.sin(a), 0, 0], atol=1e-15)
    # Heading out of the way: R = Rz(psi) Ry(b), R_d = Rz(psi) -> e_R = (0, sin b, 0).
    b, psi = 0.4, 1.1
    r = rotation_from_euler([0.0, b, psi])
    rd = rotation_from_euler([0.0, 0.0, psi])
    np.testing.assert_allclose(attitude_error(r, rd), [0, math.sin(b), 0], atol=1e-15)


def test_desired_rotation_points_the_thrust_and_keeps_the_heading():
    # Specific thrust (a, 0, g): a pitch of atan(a / g) about the heading's y axis.
    g, a, psi = 9.81, 3.0, 0.0
    rd = desired_rotation(np.array([a, 0.0, g]), psi)
    np.testing.assert_allclose(rd, rotation_from_euler([0.0, math.atan2(a, g), 0.0]), atol=1e-15)
    np.testing.assert_allclose(rd.T @ rd, np.eye(3), atol=1e-15)


def test_tilt_and_vertical_limits_are_the_cascades():
    d = GeometricDesign.from_dict(json.loads((PACKAGE_DIR / "configs" / "se3.json").read_text()))
    assert d.max_tilt_deg == 25.0 and d.max_vertical_accel == 10.0  # static_pid.json's
    s, limited = limit_acceleration(np.array([100.0, -100.0, 0.0]), 9.81, d.max_tilt, 10.0)
    assert limited
    assert math.degrees(math.atan2(math.hypot(s[0], s[1]), s[2])) == pytest.approx(25.0)
    assert s[0] == pytest.approx(-s[1])  # the direction is kept
    s, limited = limit_acceleration(np.array([0.0, 0.0, -50.0]), 9.81, d.max_tilt, 10.0)
    assert limited and s[2] == pytest.approx(0.1 * 9.81)  # b3d never points down


@pytest.mark.parametrize("name", BASELINES)
def test_at_the_setpoint_the_thrust_is_m_g_and_no_torque(reference, name):
    p = reference[1]
    ctrl = make_controller(name, p, 0.01)
    for _ in range(3):  # INDI's and L1's filters start on the first steps: nothing moves
        out = ctrl.act(_obs())
    assert out.inputs[0] == pytest.approx(p.mass * p.gravity, rel=1e-12)
    np.testing.assert_allclose(out.inputs[1:], 0.0, atol=1e-15)
    np.testing.assert_allclose(out.thrusts, p.hover_thrust, rtol=1e-12)


def test_se3_thrust_is_the_desired_force_projected_on_the_body_axis(reference):
    # Level vehicle 0.1 m below its setpoint at rest, integral empty: F_d = m (Kx 0.1 + g) e3.
    p = reference[1]
    ctrl = SE3Controller(p, dt=0.01)
    out = ctrl.act(_obs(position=[0.0, 0.0, 0.9]))
    kx, ki, _ = ctrl.position_gains[2]
    assert ctrl.integral[2] == pytest.approx(-0.1 * 0.01)  # one step of e_x = -0.1 m
    expected = p.mass * (kx * 0.1 - ki * ctrl.integral[2] + p.gravity)
    assert out.inputs[0] == pytest.approx(expected, rel=1e-12)
    # Tilted 20 deg in roll with the same request: f = F_d . R e3 = |F_d| cos 20 deg.
    ctrl.reset()
    out = ctrl.act(_obs(euler=[math.radians(20.0), 0.0, 0.0]))
    assert out.inputs[0] == pytest.approx(p.mass * p.gravity * math.cos(math.radians(20)))


# ------------------------------------------------------------------------------------
# SE(3): large-angle recovery
def _upended(name: str, roll_deg: float, seconds: float = 8.0):
    env = load("hover", point=(0.0, 0.0, 10.0), seed=0, time_limit=seconds, max_tilt_deg=180.0)
    ctrl = make_controller(name, env.physics.params, env.control_timestep())
    ctrl.reset()
    env.reset()
    start = QuadState.from_euler([0, 0, 10.0], [0, 0, 0], [math.radians(roll_deg), 0, 0], [0, 0, 0])
    env.physics.set_vehicle_state(start)
    ts = env.step(env.physics.params.hover_thrust)
    t, tilts, heights = [], [], []
    while not ts.last():
        ts = env.step(ctrl.act(ts.observation).thrusts)
        k = env.physics.kinematics()
        t.append(env.physics.time())
        tilts.append(math.degrees(k.tilt))
        heights.append(float(k.position[2]))
    return env, np.array(t), np.array(tilts), np.array(heights)


@pytest.mark.parametrize("name", BASELINES)
def test_geometric_controllers_right_an_upended_vehicle(name):
    # 160 deg of roll (|e_R| = sin 160 deg = 0.34): measured upright (tilt < 10 deg) after
    # 0.50 s (indi 0.62 s), 2.5 m of height lost (indi 3.7 m), back on the point (10 m up)
    # within 8 s.
    env, t, tilt, z = _upended(name, 160.0)
    assert env.task.termination is None
    upright = t[np.argmax(tilt < 10.0)]
    assert tilt[0] > 150.0 and upright < 1.0
    assert z.min() > 5.0
    k = env.physics.kinematics()
    assert np.linalg.norm(k.position - [0.0, 0.0, 10.0]) < 0.05 and tilt[-1] < 1.0


def test_the_cascade_pid_does_not_right_it():
    # The contrast: Euler-angle loops with T / cos(phi) cos(theta) cannot (it falls).
    env, _, _, _ = _upended("pid", 160.0, seconds=4.0)
    assert env.task.termination == "crash"


# ------------------------------------------------------------------------------------
# Disturbances injected at the rotors: the controller is told nothing
def _fly_with_wrench(controller, wrench, seconds, scenario=None, at=0.0):
    """Hover with a constant extra body wrench (T N, tau N m) added from `at` s on to
    whatever the controller commands (through B^+: exactly that wrench on the body)."""
    env = load("hover", seed=0, time_limit=seconds, scenario=scenario)
    p = env.physics.params
    ctrl = controller(p, env.control_timestep())
    extra = allocation_inverse(p.allocation) @ np.asarray(wrench, dtype=float)
    ctrl.reset()
    ts = env.reset()
    errors = []
    while not ts.last():
        on = env.physics.time() >= at - 1e-9
        ts = env.step(ctrl.act(ts.observation).thrusts + (extra if on else 0.0))
        k = env.physics.kinematics()
        errors.append((env.physics.time(), np.linalg.norm(k.position - [0, 0, 1]), k.euler[2]))
    return ctrl, np.array(errors), env.task.termination


TORQUE = np.array([0.0, 0.05, 0.0, 0.01])  # 0.05 N m roll, 0.01 N m yaw


def test_indi_rejects_a_constant_torque_without_an_integrator():
    # A 0.05 N m roll and 0.01 N m yaw torque switched on at 1 s. The loops have no
    # integral (indi.json: integral ratios 0). Measured with INDI: peak 1.4 cm, from
    # 2 s after the step on within 0.9 mm and 0.0003 deg, 1e-5 m at 5 s; with the
    # increment off (plain dynamic inversion, the same loops): a standing 5.05 cm and
    # 1.23 deg.
    def indi(p, dt, increment=True):
        return INDIController(p, dt=dt, increment=increment)

    ctrl, err, term = _fly_with_wrench(indi, TORQUE, 6.0, at=1.0)
    assert term is None
    design = ctrl.design
    assert design.xy.integral_ratio == 0 and design.z.integral_ratio == 0
    assert design.roll_pitch.integral_ratio == 0 and design.yaw.integral_ratio == 0
    after = err[err[:, 0] >= 3.0]
    assert after[:, 1].max() < 1.5e-3 and np.degrees(np.abs(after[:, 2])).max() < 0.01
    assert err[-1, 1] < 1e-4
    # ... because its residual is the torque per unit inertia, J^-1 tau (at rest).
    p = ctrl.params
    np.testing.assert_allclose(
        ctrl.torque_estimate, np.linalg.solve(p.inertia_tensor, TORQUE[1:]), rtol=1e-3, atol=1e-9
    )
    _, off, term = _fly_with_wrench(lambda p, dt: indi(p, dt, increment=False), TORQUE, 6.0, at=1.0)
    assert term is None
    assert off[-1, 1] > 0.04 and np.degrees(abs(off[-1, 2])) > 1.0
    assert off[-1, 1] > 30 * after[:, 1].max()


# ------------------------------------------------------------------------------------
# L1: the estimate converges to an injected force and torque
def test_l1_estimate_converges_to_an_injected_force_and_torque():
    # 0.5 N along the thrust axis and (0.05, -0.03, 0.01) N m: per unit mass and inertia
    # d = (0.5 / m, J^-1 tau). The piecewise-constant law's fixed point is
    # sigma_hat = e^{a_s T_s} d (one adaptation period late: d sampled a period ago
    # through the predictor's pole), 0.951 d at a_s = -5 /s, T_s = 0.01 s.
    wrench = np.array([0.5, 0.05, -0.03, 0.01])
    ctrl, _, term = _fly_with_wrench(lambda p, dt: SE3L1Controller(p, dt), wrench, 3.0)
    assert term is None
    a, p = ctrl.adaptation, ctrl.params
    fixed_point = math.exp(a.pole * ctrl.dt)
    assert 0.9 < fixed_point < 1.0
    np.testing.assert_allclose(a.sigma_v, [0.0, 0.0, fixed_point * 0.5 / p.mass], atol=1e-3)
    expected = fixed_point * np.linalg.solve(p.inertia_tensor, wrench[1:])
    np.testing.assert_allclose(a.sigma_w, expected, rtol=1e-3)
    # The matched part is compensated (low-passed): the baseline's integral is left
    # with only what L1 leaves over, (1 - e^{a_s T_s}) of the thrust.
    assert a.thrust_compensation == pytest.approx(fixed_point * 0.5 / p.mass, rel=1e-3)
    assert abs(ctrl.baseline.integral[2]) * ctrl.baseline.position_gains[2, 1] < 0.1 * 0.5 / p.mass


def test_l1_estimate_sees_a_steady_wind_push_as_unmatched():
    # Hovering in a steady 4.2 m/s wind along x: drag k |w| w / m per unit mass along x,
    # the body's x axis (unmatched: left to the baseline, not compensated).
    ctrl, err, term = _fly_with_wrench(
        lambda p, dt: SE3L1Controller(p, dt), np.zeros(4), 8.0, scenario="nf_wind_4p2"
    )
    assert term is None
    a, p = ctrl.adaptation, ctrl.params
    push = 0.03 * 4.2**2 / p.mass
    assert a.sigma_v[0] == pytest.approx(math.exp(a.pole * ctrl.dt) * push, rel=0.02)
    # At rest the thrust balances weight and drag, so b3 leans into the wind,
    # b3 = (-push, 0, g) / |.|: the matched part is the push's projection on it.
    along_b3 = -push * push / math.hypot(push, p.gravity)
    fixed_point = math.exp(a.pole * ctrl.dt)
    assert a.thrust_compensation == pytest.approx(fixed_point * along_b3, rel=0.02)
    assert err[-1, 1] < 0.02


# ------------------------------------------------------------------------------------
# Same flight on every backend; every vehicle
def _trajectory(name, backend, task="figure_eight_nf", seconds=2.5, scenario=None):
    env = load(task, backend=backend, seed=0, time_limit=seconds, scenario=scenario)
    if backend == "mujoco":  # the analytic models have no air: compare without it
        opt = env.physics.model.opt
        opt.density, opt.viscosity = 0.0, 0.0
        opt.wind[:] = 0.0
    ctrl = make_controller(name, env.physics.params, env.control_timestep())
    return run_episode(env, ctrl)


@pytest.mark.parametrize("name", BASELINES)
def test_mujoco_and_rigid_body_fly_them_identically(name):
    mj = _trajectory(name, "mujoco", scenario="nf_wind_8p5_sin")
    rb = _trajectory(name, "rigid_body", scenario="nf_wind_8p5_sin")
    assert mj.termination == rb.termination == "time_limit"
    diff = np.linalg.norm(mj.trajectory.position - rb.trajectory.position, axis=1)
    assert diff.max() <= 1e-9
    assert np.ptp(mj.trajectory.position[:, 0]) > 0.8  # it did fly the eight


@pytest.mark.parametrize("vehicle", VEHICLES)
@pytest.mark.parametrize("name", BASELINES)
def test_they_fly_every_bundled_vehicle(name, vehicle):
    kwargs = {} if VEHICLES[vehicle] is None else {"model_path": VEHICLES[vehicle]}
    env = load("step", seed=0, time_limit=4.0, **kwargs)
    episode = run_episode(env, make_controller(name, env.physics.params, env.control_timestep()))
    assert episode.termination == "time_limit"
    traj = episode.trajectory
    np.testing.assert_allclose(traj.position[-1], traj.reference_position[-1], atol=0.03)


def test_they_are_registered_by_name():
    assert set(BASELINES) <= set(CONTROLLER_NAMES)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", BASELINES)
def test_they_fly_a_composed_scenario_on_every_backend(name, backend):
    episode = _trajectory(name, backend, "circle", 1.5, "payload_30+wind_dryden+sensor_noise")
    assert episode.termination == "time_limit"


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", BASELINES)
def test_they_fly_every_task_and_scenario(name, backend):
    # Every evaluation preset on every task, 3 s each (a smoke test: the full episodes,
    # with the events at 30 s, are the matrix's, docs/matrix/baselines.md, on MuJoCo).
    from mjpid.tasks import task_names

    failed = []
    for task in task_names():
        for scenario in sc.EVALUATION_PRESETS:
            env = load(task, backend=backend, seed=0, time_limit=3.0, scenario=scenario)
            ctrl = make_controller(name, env.physics.params, env.control_timestep())
            episode = run_episode(env, ctrl)
            if episode.termination != "time_limit":
                failed.append((task, scenario, episode.termination))
    assert not failed


# ------------------------------------------------------------------------------------
# Neural-Fly's winds on this vehicle
def test_largest_sustainable_wind_by_hand(reference):
    # Holding still in a steady horizontal wind w takes a horizontal thrust equal to the
    # drag k w^2, and the tilt limit allows at most m g tan(25 deg) of it.
    p = reference[1]
    k = sc.Wind().drag_coefficient
    w_max = math.sqrt(p.mass * p.gravity * math.tan(math.radians(25.0)) / k)
    largest, scale = sc.LARGEST_SUSTAINABLE_WIND, sc.NEURAL_FLY_SCALE
    assert largest == pytest.approx(w_max, rel=1e-12)
    assert w_max == pytest.approx(9.955, abs=1e-3)
    assert w_max < 12.1  # Neural-Fly's strongest wind is beyond it
    assert scale == pytest.approx(w_max / 12.1)
    scaled = sc.get_scenario("nf_scaled_8p5_sin").effects[0]
    assert scaled.mean[0] == pytest.approx(8.5 * w_max / 12.1)
    assert scaled.oscillation[0] == pytest.approx(2.4 * w_max / 12.1)
    assert "nf_wind_4p2" not in sc.EVALUATION_PRESETS  # a study of their own


@pytest.mark.parametrize(("fraction", "holds"), [(0.97, True), (1.04, False)])
def test_the_vehicle_holds_still_up_to_the_largest_sustainable_wind(fraction, holds):
    # Hovering in a steady wind just below w_max the static PID comes to rest near the
    # point (measured after 12 s: 0.15 m downwind, where its x/y integral clamp leaves
    # it, at rest); just above it the tilt limit binds and the vehicle is blown away
    # (measured: 4.7 m downwind and still going at 0.40 m/s).
    wind = sc.Scenario("w", (sc.Wind((fraction * sc.LARGEST_SUSTAINABLE_WIND, 0.0, 0.0)),))
    env = load("hover", seed=0, time_limit=12.0, scenario=wind)
    episode = run_episode(env, make_controller("pid", env.physics.params, 0.01))
    drift = np.linalg.norm(episode.trajectory.position[-1] - [0.0, 0.0, 1.0])
    speed = episode.trajectory.velocity[-1, 0]
    if holds:
        assert drift < 0.3 and abs(speed) < 0.01
    else:
        assert drift > 2.0 and speed > 0.3


def test_the_sinusoidal_wind_drags_as_written(reference):
    # w(t) = (8.5 + 2.4 sin t, 0, 0); F = -k |v - w| (v - w), by hand at t = 1.3 s.
    class Still:
        def time(self):
            return 1.3

        def vehicle_velocity(self):
            return np.array([0.5, -0.2, 0.1])

    p = reference[1]
    plant = sc.PlantRuntime(sc.get_scenario("nf_wind_8p5_sin"), p, np.random.default_rng(0))
    _, force = plant.inputs(Still(), p.hover_thrust)
    rel = np.array([0.5 - (8.5 + 2.4 * math.sin(1.3)), -0.2, 0.1])
    np.testing.assert_allclose(force, -0.03 * np.linalg.norm(rel) * rel, rtol=1e-12)
