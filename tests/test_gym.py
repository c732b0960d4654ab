"""mjpid.gym: registration, the Gymnasium API contract, and the environments checked
against the dm_env task flown by the static cascade (an independent loop)."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mjpid.gym
from mjpid.apps.evaluate import evaluate
from mjpid.control import CascadeDesign, CascadePID
from mjpid.errors import ConfigError
from mjpid.gym import envs as gym_envs
from mjpid.learning.config import AgentConfig
from mjpid.tasks import load

IDS = ("mjpid/GainTuning-v0", "mjpid/RotorThrust-v0")


def _make(env_id, **kwargs):
    return gymnasium.make(env_id, **kwargs)


def _fly(env, action, seed=0):
    """Reset with `seed`, step `action` until the episode ends; (observations, rewards, last info, flags)."""
    obs, _ = env.reset(seed=seed)
    observations, rewards = [obs], []
    while True:
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            return np.array(observations), np.array(rewards), info, (terminated, truncated)


def test_ids_are_registered_on_import():
    for env_id in IDS:
        assert env_id in gymnasium.registry
        assert env_id.split("/")[1] in gymnasium.registry  # for "mjpid.gym:NAME"
    env = _make("mjpid/GainTuning-v0")
    assert isinstance(env.unwrapped, mjpid.gym.GainTuningEnv)
    assert env.action_space.shape == (12,) and env.observation_space.shape == (24,)
    env = _make("mjpid/RotorThrust-v0")
    assert env.action_space.shape == (4,) and env.observation_space.shape == (15,)


def test_module_form_of_the_id_needs_no_import():
    code = (
        "import sys, gymnasium; assert 'mjpid.gym' not in sys.modules; "
        "e = gymnasium.make('mjpid.gym:GainTuning-v0'); o, _ = e.reset(seed=0); print(o.shape)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "(24,)"


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env(env_id):
    env = _make(env_id, time_limit=0.5, random_init=True).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    # The only complaint allowed: the observations are unbounded (they are errors and rates).
    others = [str(w.message) for w in caught if "infinity" not in str(w.message)]
    assert others == []


@pytest.mark.parametrize("action", [0.0, 0.6, -0.8])
def test_constant_gain_action_flies_the_static_cascade_with_those_gains(action):
    """GainTuning with a constant action a == the dm_env task flown by CascadePID with
    gains K^s (1 + 0.5 a), through mjpid.apps.evaluate's loop (a = 0: the static PID)."""
    a = np.full(12, action, dtype=np.float32)
    a[3] = 0.5 * action  # pitch Kp differs from the rest: the axis order is checked
    static = CascadeDesign.load().axis_gains()
    gains = static * (1.0 + 0.5 * a.astype(float).reshape(4, 3))

    def cascade(params, dt):
        return CascadePID(params, dt=dt, axis_gains=gains)

    result, episode = evaluate("square", cascade, seed=0, seconds=2.0)
    env = _make("mjpid/GainTuning-v0", time_limit=2.0)
    _, rewards, info, flags = _fly(env, a)
    assert flags == (False, True)
    np.testing.assert_array_equal(rewards, episode.trajectory.reward)
    for key in ("x", "y", "z", "xyz"):
        assert info["metrics"]["rmse_m"][key] == result["rmse_m"][key]
    assert info["metrics"]["control_effort"] == result["control_effort"]


def test_gain_observation_is_the_normalised_errors_states_rates_and_previous_command():
    env = _make("mjpid/GainTuning-v0", time_limit=1.0, random_init=True)
    core = env.unwrapped.core
    obs, _ = env.reset(seed=3)
    # Start: level, at rest, z 0.5 +- 0.1 m under the 1 m corner; the scales of AgentConfig.
    cfg = AgentConfig()
    dm_obs = env.unwrapped._ts.observation
    z = dm_obs["position"][2]
    x = obs.reshape(4, 6)
    # e_p is the cascade's: the 2-DOF weighted error b r + (1 - b) LP(r) - z, whose
    # prefilter starts at z and takes one step g = 1 - exp(-dt / (Kp / Ki)) towards r.
    zd = core.cascade.design.z
    b, g = zd.setpoint_weight(), 1.0 - np.exp(-env.unwrapped.dt / zd.prefilter_time())
    assert x[3, 0] == pytest.approx((1.0 - z) * (b + (1.0 - b) * g) / cfg.state_scale[3], rel=1e-6)
    assert x[3, 3] == pytest.approx(z / cfg.state_scale[3], rel=1e-6)
    assert x[0, 3] == pytest.approx(dm_obs["euler"][0] / cfg.state_scale[0], rel=1e-6)
    np.testing.assert_array_equal(x[:, 5], 0.0)  # no previous command yet
    rng = np.random.default_rng(0)
    last_ki = None
    for _ in range(30):
        action = rng.uniform(-1, 1, 12).astype(np.float32)
        gains = core.static_gains * (1.0 + 0.5 * action.astype(float).reshape(4, 3))
        before = env.unwrapped._ts.observation
        previous = x
        obs, *_ = env.step(action)
        x = obs.reshape(4, 6)
        applied = gains.copy()
        if last_ki is not None:  # bumpless: Ki e_i is continuous, so the old Ki acts on e_i
            applied[:, 1] = last_ki
        last_ki = gains[:, 1]
        u = (
            applied
            * (previous[:, :3] * np.array([cfg.state_scale, cfg.integral_scale, cfg.rate_scale]).T)
        ).sum(1)
        np.testing.assert_allclose(x[:, 5] * cfg.command_scale, u, rtol=1e-5, atol=1e-5)
        now = env.unwrapped._ts.observation
        assert now is not before
        rates = [*now["euler_rates"], now["velocity"][2]]
        np.testing.assert_allclose(x[:, 4], np.array(rates) / cfg.rate_scale, rtol=1e-5, atol=1e-7)
        ref_vel_z = now["reference_velocity"][2]
        assert x[3, 2] == pytest.approx(
            (ref_vel_z - now["velocity"][2]) / cfg.rate_scale[3], rel=1e-5, abs=1e-7
        )
        assert x[2, 0] == pytest.approx(
            now["yaw_error"][0] / cfg.state_scale[2], rel=1e-5, abs=1e-7
        )


def test_rotor_thrust_action_maps_onto_the_rotor_range_and_a_fall_terminates():
    env = _make("mjpid/RotorThrust-v0")
    p = env.unwrapped.params
    core = env.unwrapped.core
    np.testing.assert_allclose(
        core.thrusts(np.array([-1.0, 0.0, 1.0, 0.5])),
        [
            p.thrust_min[0],
            (p.thrust_min[1] + p.thrust_max[1]) / 2,
            p.thrust_max[2],
            p.thrust_min[3] + 0.75 * (p.thrust_max[3] - p.thrust_min[3]),
        ],
    )
    obs, _, info, flags = _fly(env, np.full(4, -1.0, dtype=np.float32))
    # Rotors off from rest at 0.5 m: free fall, the ground after sqrt(2 h / g) ~ 0.3 s.
    assert flags == (True, False)
    assert info["termination"] == "crash" and info["metrics"]["crashed"] is True
    fall = np.sqrt(2 * 0.5 / p.gravity)
    assert abs(info["metrics"]["seconds"] - fall) < 0.1
    x0 = obs[0]
    np.testing.assert_allclose(x0[:3], [0.0, 0.0, 0.5], atol=1e-7)  # the first corner is above


def test_truncated_at_the_time_limit_with_the_metrics():
    env = _make("mjpid/GainTuning-v0", time_limit=0.5)
    _, rewards, info, flags = _fly(env, np.zeros(12, np.float32))
    assert flags == (False, True) and len(rewards) == 50
    assert info["termination"] == "time_limit"
    assert info["metrics"]["seconds"] == pytest.approx(0.5)
    assert info["metrics"]["steps"] == 50
    with pytest.raises(ConfigError, match="episode has ended"):
        env.unwrapped.step(np.zeros(12, np.float32))


def test_reset_seed_is_the_eval_seed_and_repeats():
    env = _make("mjpid/RotorThrust-v0", random_init=True)
    starts = {}
    for seed in (0, 1, 0):
        env.reset(seed=seed)
        starts.setdefault(seed, []).append(env.unwrapped._ts.observation["position"].copy())
    np.testing.assert_array_equal(starts[0][0], starts[0][1])
    assert not np.allclose(starts[0][0], starts[1][0])
    dm = load("square", seed=1, random_init=True)
    np.testing.assert_array_equal(starts[1][0], dm.reset().observation["position"])


def test_async_vector_env_autoresets():
    vec = gymnasium.vector.AsyncVectorEnv(
        [lambda: gymnasium.make("mjpid/GainTuning-v0", time_limit=0.2)] * 2
    )
    try:
        obs, _ = vec.reset(seed=[0, 1])
        assert obs.shape == (2, 24) and obs.dtype == np.float32
        ends = []
        for i in range(25):
            obs, _, terminated, truncated, info = vec.step(np.zeros((2, 12), np.float32))
            assert not terminated.any()
            if truncated.any():
                ends.append(i)
                assert truncated.all()
                assert list(info["termination"]) == ["time_limit", "time_limit"]
        assert ends == [19]  # 0.2 s of 10 ms steps; the next step resets (gymnasium's autoreset)
    finally:
        vec.close()


def test_rgb_array_render(offscreen_gl):
    env = _make("mjpid/GainTuning-v0", render_mode="rgb_array", width=64, height=48)
    env.reset(seed=0)
    frame = env.render()
    env.close()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    assert frame.std() > 1.0  # a scene, not a blank buffer


def test_scenario_is_passed_through_only_when_given(monkeypatch):
    calls = []
    real = gym_envs.load

    def spy(task, **kwargs):
        calls.append(dict(kwargs))
        kwargs.pop("scenario", None)
        return real(task, **kwargs)

    monkeypatch.setattr(gym_envs, "load", spy)
    env = gym_envs.GainTuningEnv("hover")
    assert "scenario" not in calls[-1]
    env = gym_envs.GainTuningEnv("hover", scenario="payload_60")
    assert calls[-1]["scenario"] == "payload_60"
    _, info = env.reset(seed=0)
    assert info["scenario"] == "payload_60"


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"render_mode": "human"}, "render_mode must be None or one of rgb_array"),
        ({"task": "triangle"}, "unknown task 'triangle'"),
        ({"backend": "bullet"}, "unknown backend 'bullet'"),
        ({"time_limit": -1.0}, "time limit must be positive"),
    ],
)
def test_bad_arguments_are_one_line_errors(kwargs, needle):
    with pytest.raises(ConfigError, match=needle):
        gym_envs.GainTuningEnv(**kwargs)


def test_bad_actions_and_calls():
    env = gym_envs.RotorThrustEnv()
    with pytest.raises(ConfigError, match="reset"):
        env.step(np.zeros(4))
    env.reset(seed=0)
    with pytest.raises(ConfigError, match=r"shape \(4,\)"):
        env.step(np.zeros(12))
    with pytest.raises(ConfigError, match="no options"):
        env.reset(options={"start": 1})
    _, _, terminated, _, info = env.step(np.full(4, np.nan))
    assert terminated and info["termination"] == "non_finite"


def test_sb3_controller_without_stable_baselines3_says_how_to_install(monkeypatch):
    from mjpid.gym import sb3

    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    with pytest.raises(ConfigError, match=r"pip install 'mjpid\[sb3\]'"):
        sb3.stable_baselines3()
