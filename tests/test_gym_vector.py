"""The native vector envs fly what the single Gymnasium envs fly, environment by environment."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import mjpid.gym  # noqa: F401  (registers the ids)
from mjpid.errors import ConfigError


def _single_run(env_id, seed, actions, **kwargs):
    env = gymnasium.make(env_id, **kwargs)
    obs, _ = env.reset(seed=seed)
    rows = [(obs, 0.0, False, False)]
    for a in actions:
        obs, reward, terminated, truncated, _ = env.step(a)
        rows.append((obs, reward, terminated, truncated))
        if terminated or truncated:
            break
    env.close()
    return rows


@pytest.mark.parametrize("env_id", ["mjpid/GainTuning-v0", "mjpid/RotorThrust-v0"])
def test_vector_env_equals_the_single_envs(env_id):
    e, steps, seed = 3, 60, 7
    kwargs = {"task": "hover", "random_init": True, "time_limit": 0.4}
    rng = np.random.default_rng(0)
    venv = gymnasium.make_vec(env_id, num_envs=e, vectorization_mode="vector_entry_point", **kwargs)
    size = venv.single_action_space.shape[0]
    scale = 0.3 if "Gain" in env_id else 0.05
    # RotorThrust: around hover (action 0 is half thrust), small noise.
    base = 0.0 if "Gain" in env_id else 2.0 * 1.594125 / 6.0 - 1.0
    actions = (base + scale * rng.uniform(-1, 1, (steps, e, size))).astype(np.float32)
    obs, _ = venv.reset(seed=seed)
    got = [(obs, np.zeros(e), np.zeros(e, bool), np.zeros(e, bool), {})]
    for k in range(steps):
        got.append(venv.step(actions[k]))
    venv.close()
    for i in range(e):
        alone = _single_run(env_id, seed + i, actions[:, i], **kwargs)
        ended = False
        for k, (obs1, r1, term1, trunc1) in enumerate(alone):
            obs, r, term, trunc, info = got[k]
            seen = info["final_obs"][i] if term1 or trunc1 else obs[i]
            np.testing.assert_allclose(seen, obs1, rtol=0, atol=1e-6)
            assert abs(r[i] - r1) <= 1e-12
            assert (term[i], trunc[i]) == (term1, trunc1)
            ended = term1 or trunc1
        assert ended  # 0.4 s: the episode reached its end inside the 60 steps


def test_vector_env_checks_its_inputs():
    venv = gymnasium.make_vec(
        "mjpid/GainTuning-v0", num_envs=2, vectorization_mode="vector_entry_point"
    )
    with pytest.raises(ConfigError, match="reset"):
        venv.step(np.zeros((2, 12)))
    venv.reset(seed=0)
    with pytest.raises(ConfigError, match="shape"):
        venv.step(np.zeros((3, 12)))
    venv.close()
