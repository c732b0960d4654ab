"""The disturbance observer (`pid_dob`): estimates on a hand-integrated plant and on
MuJoCo with a payload whose deficit is known, and what it buys on payload_60_step."""

from __future__ import annotations

import numpy as np
import pytest

from mjpid.apps.controllers import CONTROLLER_NAMES, make_controller
from mjpid.control.dob import DOBPID, FEEDFORWARD_LIMITS, DisturbanceObserver
from mjpid.errors import ConfigError
from mjpid.eval.metrics import episode_metrics
from mjpid.eval.rollout import run_episode
from mjpid.tasks import load


def test_estimate_converges_to_a_constant_disturbance_as_the_low_pass_says():
    # Unit double integrators v' = a + d, a known and varying, d constant: the rate
    # increment over a step is exactly (a + d) dt, so d_hat follows the first-order
    # low-pass of a constant from 0: d (1 - (1 - alpha)^n) after n updates.
    dt, tau = 0.01, 0.1
    obs = DisturbanceObserver(dt, tau)
    d = np.array([3.0, -2.0, 0.5, -5.886])
    v = np.zeros(4)
    applied = None
    rng = np.random.default_rng(1)
    alpha = 1 - np.exp(-dt / tau)
    for k in range(60):
        est = obs.update(v, applied)
        np.testing.assert_allclose(est, d * (1 - (1 - alpha) ** max(k, 0)), rtol=1e-9, atol=1e-12)
        applied = rng.uniform(-10, 10, 4)
        v = v + (applied + d) * dt
    assert np.all(np.abs(obs.estimate - d) < 0.01 * np.abs(d))


def test_estimate_is_clamped_and_bad_settings_are_refused():
    obs = DisturbanceObserver(0.01, 0.1)
    v = np.zeros(4)
    a = np.zeros(4)
    obs.update(v, None)
    for _ in range(200):
        v = v + 1000.0 * 0.01  # a disturbance of 1000 per axis
        est = obs.update(v, a)
    np.testing.assert_allclose(est, FEEDFORWARD_LIMITS)
    with pytest.raises(ConfigError, match="time constant"):
        DisturbanceObserver(0.01, 0.0)
    with pytest.raises(ConfigError, match="limits"):
        DisturbanceObserver(0.01, 0.1, (1.0, 2.0))


def test_on_mujoco_it_finds_the_payload_deficit():
    # 60 % extra mass, carried from the start: once the vehicle hovers, the nominal model
    # is short of g (1 - m_true / m_nom) = -0.6 g of vertical acceleration; the
    # feed-forward supplies it and the torques need none.
    assert "pid_dob" in CONTROLLER_NAMES
    env = load("hover", seed=0, scenario="payload_60", time_limit=8.0)
    ctrl = make_controller("pid_dob", env.physics.params, env.control_timestep())
    ep = run_episode(env, ctrl)
    g = env.physics.params.gravity
    ff = ep.trajectory.feedforward
    assert ff[-1, 3] == pytest.approx(0.6 * g, rel=0.01)
    np.testing.assert_array_equal(ff[:, :2], 0.0)  # roll and pitch are not fed forward
    np.testing.assert_allclose(ff[-1, 2], 0.0, atol=0.05)
    np.testing.assert_allclose(ctrl.observer.estimate[:3], 0.0, atol=0.05)
    assert ctrl.observer.estimate[3] == pytest.approx(-ff[-1, 3])
    # The PID integral is left with (almost) nothing to carry.
    assert abs(ctrl.cascade._axis_integral[3]) < 0.02
    assert abs(ep.trajectory.position[-1, 2] - 1.0) < 1e-3


def _event(controller: str, scenario: str) -> dict:
    env = load("square", seed=0, scenario=scenario, time_limit=50.0)
    ctrl = make_controller(controller, env.physics.params, env.control_timestep())
    m = episode_metrics(
        run_episode(env, ctrl),
        env.task.reference,
        env.physics.params.hover_thrust,
        env.task.scenario.events,
    )
    assert not m["terminated"]
    return m["events"][0]


def test_pid_dob_cuts_the_payload_step_peak_deviation():
    # Measured (one 50 s lap, seed 0): pid 0.148 m, back within 5 cm after 1.57 s;
    # pid_dob 0.038 m, never outside the 5 cm band.
    pid, dob = _event("pid", "payload_60_step"), _event("pid_dob", "payload_60_step")
    assert dob["peak_deviation_m"] < 0.4 * pid["peak_deviation_m"]
    assert dob["recovery_s"] == 0.0 < pid["recovery_s"]


def test_pid_dob_keeps_the_margin_under_motor_lag_and_latency():
    # Feeding the roll and pitch estimates forward (tau 0.1 s) hit the attitude limit
    # within 7 s here; yaw and z alone fly it like pid (measured 0.0037 vs 0.0036 m).
    costs = {}
    for controller in ("pid", "pid_dob"):
        env = load("square", seed=0, scenario="motor_lag+sensor_noise", time_limit=50.0)
        ctrl = make_controller(controller, env.physics.params, env.control_timestep())
        m = episode_metrics(run_episode(env, ctrl), env.task.reference, 0.0)
        assert not m["terminated"], controller
        costs[controller] = m["headline_cost_m"]
    assert costs["pid_dob"] < 1.1 * costs["pid"]
    # ... and the four-axis observer does not (what FEEDFORWARD_AXES is for).
    env = load("square", seed=0, scenario="motor_lag+sensor_noise", time_limit=50.0)
    four = DOBPID(env.physics.params, dt=env.control_timestep(), axes=(True,) * 4)
    assert run_episode(env, four).terminated


def test_pid_dob4_flies_the_static_gains_and_carries_a_known_payload_deficit():
    # "pid_dob4": the identifier feed-forward with an untrained nominal-prior identifier.
    # Its gains must be exactly K^s at every step, and at a hover with a +30 % payload
    # the nominal-model residual makes the z feed-forward carry the whole load: at rest,
    # m_nom (g + a_z) = m_true g, so a_z = 0.3 g, and the PID's own share goes to zero.
    env = load("hover", backend="mujoco", seed=0, scenario="payload_30", time_limit=12.0)
    params, dt = env.physics.params, env.control_timestep()
    controller = make_controller("pid_dob4", params, dt)
    static = make_controller("pid", params, dt).static_gains
    episode = run_episode(env, controller)
    traj = episode.trajectory
    assert np.array_equal(traj.gains, np.broadcast_to(static, traj.gains.shape))
    g = params.gravity
    np.testing.assert_allclose(traj.feedforward[-1, 3], 0.3 * g, rtol=0.02)
    # The commanded vertical acceleration (from the rotors' total thrust) is the
    # feed-forward's alone: the PID's share has gone to zero.
    phi, theta = traj.euler[-1, :2]
    a_z = traj.thrusts[-1].sum() * np.cos(phi) * np.cos(theta) / params.mass - g
    assert abs(a_z - traj.feedforward[-1, 3]) < 0.02 * 0.3 * g
