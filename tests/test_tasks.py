"""Suite-wide task tests in the dm_control style: specs, finiteness, determinism,
initial-state randomisation and termination reasons, over every task and backend."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from dm_env import specs

from mjpid.errors import ConfigError
from mjpid.sim.physics import BACKENDS
from mjpid.tasks import load, task_names

ALL = list(itertools.product(task_names(), BACKENDS))
IDS = [f"{t}-{b}" for t, b in ALL]


@pytest.mark.parametrize(("task", "backend"), ALL, ids=IDS)
def test_observations_match_specs_and_are_finite(task, backend):
    env = load(task, backend=backend, seed=0)
    obs_spec = env.observation_spec()
    action_spec = env.action_spec()
    assert isinstance(action_spec, specs.BoundedArray) and action_spec.shape == (4,)
    p = env.physics.params
    np.testing.assert_array_equal(action_spec.minimum, p.thrust_min)
    np.testing.assert_array_equal(action_spec.maximum, p.thrust_max)
    ts = env.reset()
    for _ in range(20):
        assert set(ts.observation) == set(obs_spec)
        for name, spec in obs_spec.items():
            value = ts.observation[name]
            spec.validate(value)
            assert np.all(np.isfinite(value)), name
        ts = env.step(np.full(4, p.hover_thrust))
        assert 0.0 <= ts.reward <= 1.0


@pytest.mark.parametrize("backend", BACKENDS)
def test_seeded_random_init_is_deterministic_and_varies_with_seed(backend):
    def first_obs(seed):
        return load("hover", backend=backend, seed=seed, random_init=True).reset().observation

    a, b, c = first_obs(7), first_obs(7), first_obs(8)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name])
    assert not np.allclose(a["position"], c["position"])
    assert np.all(np.abs(a["position"] - [0, 0, 1]) <= 0.1 + 1e-12)
    assert np.all(np.abs(a["euler"][:2]) <= np.radians(5) + 1e-12)
    plain = load("hover", backend=backend, seed=7).reset().observation
    np.testing.assert_array_equal(plain["position"], [0, 0, 1])


@pytest.mark.parametrize("backend", BACKENDS)
def test_rollouts_are_deterministic(backend):
    def roll(seed):
        env = load("square", backend=backend, seed=seed, random_init=True)
        rng = np.random.default_rng(0)
        ts = env.reset()
        out = []
        for _ in range(50):
            ts = env.step(env.physics.params.hover_thrust * (1 + 0.05 * rng.uniform(-1, 1, 4)))
            out.append(ts.observation["position"].copy())
        return np.array(out)

    np.testing.assert_array_equal(roll(3), roll(3))


@pytest.mark.parametrize("backend", BACKENDS)
def test_dropped_vehicle_crashes_when_it_falls_the_height(backend):
    env = load("hover", backend=backend, seed=0)
    ts = env.reset()
    steps = 0
    while not ts.last():
        ts = env.step(np.zeros(4))
        steps += 1
    assert env.task.termination == "crash"
    assert ts.discount == 0.0
    # Free fall from 1 m until the hull (0.06 m below the centre) reaches z = 0.
    expected = np.sqrt(2 * (1.0 - env.physics.params.ground_clearance) / env.physics.params.gravity)
    assert steps * 0.01 == pytest.approx(expected, abs=0.015)


@pytest.mark.parametrize("backend", BACKENDS)
def test_flipped_vehicle_hits_the_attitude_limit(backend):
    env = load("hover", backend=backend, seed=0, max_tilt_deg=60.0)
    p = env.physics.params
    ts = env.reset()
    flip = p.thrust_max.copy()
    flip[1] = p.thrust_min[1]  # rotor 2 off: rolls
    for _ in range(100):
        ts = env.step(flip)
        if ts.last():
            break
    assert env.task.termination == "attitude_limit"
    assert env.physics.tilt() > np.radians(60.0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_nan_action_ends_the_episode_as_non_finite(backend):
    env = load("hover", backend=backend, seed=0)
    env.reset()
    env.step(np.full(4, env.physics.params.hover_thrust))
    ts = env.step(np.array([np.nan, 1.0, 1.0, 1.0]))
    assert ts.last() and env.task.termination == "non_finite"
    # The next episode starts clean.
    ts = env.reset()
    assert env.task.termination is None and np.all(np.isfinite(ts.observation["position"]))


def test_non_finite_state_ends_the_episode():
    env = load("hover", backend="eq1", seed=0)
    env.reset()
    env.physics._x[0, 0] = np.inf  # the analytic state itself diverged
    ts = env.step(np.full(4, 1.0))
    assert ts.last() and env.task.termination == "non_finite"


@pytest.mark.parametrize("period", [0.0015, 0.0005, 0.0])
def test_control_period_must_be_whole_physics_steps(period):
    with pytest.raises(ConfigError, match="whole multiple"):
        load("hover", control_timestep=period)


def test_control_period_sets_the_substeps():
    env = load("hover", control_timestep=0.02)
    assert env.control_timestep() == pytest.approx(0.02)
    env.reset()
    env.step(np.full(4, env.physics.params.hover_thrust))
    assert env.physics.time() == pytest.approx(0.02)


@pytest.mark.slow  # > 10 s: make test-slow (CI runs it)
def test_square_episode_is_100_s_of_10000_steps():
    env = load("square", backend="eq1")
    ts = env.reset()
    n = 0
    while not ts.last():
        ts = env.step(np.full(4, env.physics.params.hover_thrust * 1.0005))
        n += 1
    assert n == 10_000 and ts.discount == 1.0 and env.task.termination is None


def test_square_reference_corners_and_timing():
    env = load("square")
    ref = env.task.reference
    assert ref.position(0.0).tolist() == [0, 0, 1]
    assert ref.position(12.6).tolist() == [2, 0, 1]
    assert ref.position(25.1).tolist() == [2, 2, 1]
    assert ref.position(37.6).tolist() == [0, 2, 1]
    assert ref.position(50.1).tolist() == [0, 0, 1]
    assert [s[0] for s in ref.steps(100.0)] == [12.5, 25.0, 37.5, 50.0, 62.5, 75.0, 87.5]


def test_constant_speed_square_and_helix_references():
    ref = load("square_constant_speed").task.reference
    np.testing.assert_allclose(ref.position(6.25), [1.0, 0.0, 1.0])  # half way along edge 1
    np.testing.assert_allclose(ref.velocity(6.25), [0.16, 0.0, 0.0])
    helix = load("helix").task.reference
    np.testing.assert_allclose(
        helix.position(10.0), [np.cos(np.pi), np.sin(np.pi), 1.0], atol=1e-12
    )
    # Velocity is the derivative of position.
    t, h = 3.3, 1e-6
    np.testing.assert_allclose(
        helix.velocity(t), (helix.position(t + h) - helix.position(t - h)) / (2 * h), atol=1e-8
    )


def test_unknown_names_are_refused_with_the_valid_ones():
    with pytest.raises(ConfigError, match="choose from: square, square_constant_speed, hover"):
        load("triangle")
    with pytest.raises(ConfigError, match="mujoco, eq1, rigid_body"):
        load("hover", backend="bullet")
    with pytest.raises(ConfigError, match="takes no option radius"):
        load("hover", radius=2.0)


def test_tracking_tolerance_is_dm_controls_gaussian_tolerance():
    from dm_control.utils import rewards

    from mjpid.tasks.tracking import REWARD_BOUND, tracking_tolerance

    distances = np.array([0.0, 0.02, REWARD_BOUND, 0.1, 0.5, 1.0, 3.0])  # E = 7
    for margin in (0.5, 1.0, 2.0):
        expected = rewards.tolerance(
            distances, bounds=(0.0, REWARD_BOUND), margin=margin, sigmoid="gaussian"
        )
        got = tracking_tolerance(distances, margin)
        assert got.shape == distances.shape
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-300)


def test_registering_a_taken_task_name_is_refused():
    from mjpid.tasks.quadrotor import _TASKS, register

    before = dict(_TASKS)
    with pytest.raises(ConfigError, match="a task named 'square' is already registered"):
        register("square")(lambda **kwargs: None)
    assert before == _TASKS  # the original factory is still the one registered


def test_tracking_functions_over_a_batch_equal_each_vehicle_alone():
    # The single task calls the functions without a batch axis, the batched env over E:
    # every row of a batch must be bit for bit the same call made alone.
    from mjpid.tasks import tracking

    rng = np.random.default_rng(0)
    e = 5
    measured = [rng.normal(size=(e, 3)) for _ in tracking.MEASURED]
    truth = [rng.normal(size=(e, 3)) for _ in range(3)]
    reference = (rng.normal(size=(e, 3)), rng.normal(size=(e, 3)), rng.uniform(-4, 4, e))
    tilt = rng.uniform(0.0, 2.0, e)
    batch = tracking.observation(measured, reference, truth)
    reward = tracking.tracking_reward(reference[0], truth[0], tilt, 0.7)
    assert reward.shape == (e,)
    for i in range(e):
        alone = tracking.observation(
            [m[i] for m in measured], [r[i] for r in reference], [t[i] for t in truth]
        )
        assert alone.keys() == batch.keys()
        for key, value in alone.items():
            assert value.shape == batch[key][i].shape
            assert np.array_equal(value, batch[key][i]), key
        assert tracking.tracking_reward(reference[0][i], truth[0][i], tilt[i], 0.7) == reward[i]


def test_tracking_reward_and_yaw_error_by_hand():
    from mjpid.tasks import tracking

    # Inside the bound and level: 1. One margin beyond the bound, tilted 90 deg: 0.1 * 1/2.
    ref = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    pos = np.array([[0.03, 0.0, 1.0], [0.0, 0.0, 1.0 - tracking.REWARD_BOUND - 0.8]])
    got = tracking.tracking_reward(ref, pos, np.array([0.0, np.pi / 2]), 0.8)
    np.testing.assert_allclose(got, [1.0, 0.05], rtol=1e-12)
    # Yaw error wraps through +-pi: reference pi - 0.1, measured -pi + 0.1 -> -0.2.
    zeros = np.zeros((1, 3))
    euler = np.array([[0.0, 0.0, -np.pi + 0.1]])
    obs = tracking.observation(
        [zeros, zeros, euler, zeros, zeros], (zeros, zeros, np.array([np.pi - 0.1])), [zeros] * 3
    )
    np.testing.assert_allclose(obs["yaw_error"], [[-0.2]], atol=1e-12)
    assert obs["reference_yaw"].shape == (1, 1)


def test_termination_reasons_in_precedence_order():
    from mjpid.tasks import tracking

    # Non-finite before contact before tilt; nothing wrong: None.
    finite = [False, True, True, True]
    contact = [True, True, False, False]
    tilt = np.array([2.0, 2.0, 2.0, 0.1])
    got = tracking.termination_reasons(finite, contact, tilt, max_tilt=1.0)
    assert got == ["non_finite", "crash", "attitude_limit", None]
    assert tracking.finite_actions(np.array([[1.0, 2.0], [np.nan, 1.0]])).tolist() == [True, False]
