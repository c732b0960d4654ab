"""SB3's VecEnv over the native vector environments (`mjpid.gym.sb3_vec`) against SB3's
own `DummyVecEnv` over the single Gymnasium environments: same seeds and actions, the
same observations, rewards, dones, truncation flags and terminal observations, step by
step, through episode ends and the episodes after them; and PPO learns on it."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

sb3 = pytest.importorskip("stable_baselines3", reason="pip install 'mjpid[sb3]'")

from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

import mjpid.gym  # noqa: E402, F401  (registers the ids)
from mjpid.errors import ConfigError  # noqa: E402
from mjpid.gym.sb3 import training_logger  # noqa: E402
from mjpid.gym.sb3_vec import make_sb3_vec_env  # noqa: E402

KWARGS = {"task": "hover", "random_init": True, "time_limit": 0.3}


@pytest.mark.parametrize("env_id", ["mjpid/GainTuning-v0", "mjpid/RotorThrust-v0"])
def test_native_vec_env_steps_as_dummy_vec_env_over_single_envs(env_id):
    e, steps, seed = 3, 75, 11  # 30 steps an episode: two resets inside the run
    native = make_sb3_vec_env(env_id, e, **KWARGS)
    dummy = DummyVecEnv([lambda: gymnasium.make(env_id, **KWARGS) for _ in range(e)])
    size = native.action_space.shape[0]
    assert dummy.action_space == native.action_space
    assert dummy.observation_space == native.observation_space
    rng = np.random.default_rng(0)
    base = 0.0 if "Gain" in env_id else 2.0 * 1.594125 / 6.0 - 1.0  # about hover
    actions = (base + 0.2 * rng.uniform(-1, 1, (steps, e, size))).astype(np.float32)
    native.seed(seed)
    dummy.seed(seed)
    worst = _compare(native.reset(), dummy.reset())
    ends = 0
    for k in range(steps):
        obs, rew, done, info = native.step(actions[k])
        obs1, rew1, done1, info1 = dummy.step(actions[k])
        worst = max(worst, _compare(obs, obs1))
        assert rew.dtype == rew1.dtype and np.max(np.abs(rew - rew1)) <= 1e-12
        assert np.array_equal(done, done1)
        for i in range(e):
            assert info[i]["TimeLimit.truncated"] == info1[i]["TimeLimit.truncated"]
            if done1[i]:
                ends += 1
                worst = max(
                    worst,
                    _compare(info[i]["terminal_observation"], info1[i]["terminal_observation"]),
                )
                assert info[i]["termination"] == info1[i]["termination"]
    assert ends == 2 * e  # every environment ended twice and flew on
    assert worst <= 1e-12, worst  # float32 observations: equal here
    native.close()
    dummy.close()


def _compare(a, b) -> float:
    assert a.dtype == b.dtype == np.float32 and a.shape == b.shape
    return float(np.max(np.abs(a.astype(float) - b.astype(float))))


def test_native_vec_env_refuses_what_it_cannot_do_in_one_line():
    venv = make_sb3_vec_env("mjpid/GainTuning-v0", 2)
    assert venv.get_attr("render_mode") == [None, None]
    assert venv.env_is_wrapped(gymnasium.Wrapper) == [False, False]
    with pytest.raises(ConfigError, match="per environment"):
        venv.set_attr("x", 1)
    with pytest.raises(ConfigError, match="per environment"):
        venv.env_method("reset")
    with pytest.raises(ConfigError, match="step_async"):
        venv.step_wait()
    venv._seeds = [1, None]
    with pytest.raises(ConfigError, match="every environment or none"):
        venv.reset()
    venv.close()


def test_ppo_trains_on_the_native_vec_env(tmp_path, monkeypatch):
    import csv
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))  # SB3's default home
    (tmp_path / "tmp").mkdir()
    venv = make_sb3_vec_env("mjpid/GainTuning-v0", 4, **KWARGS)
    model = sb3.PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.set_logger(training_logger(tmp_path / "log"))
    model.learn(total_timesteps=256)
    assert model.num_timesteps == 256
    # One row per rollout of 4 x 32 steps, in the given folder; nothing in the temp dir.
    with (tmp_path / "log" / "progress.csv").open() as f:
        steps = [int(row["time/total_timesteps"]) for row in csv.DictReader(f)]
    assert steps == [128, 256]
    assert [p.name for p in (tmp_path / "tmp").iterdir() if p.name.startswith("SB3-")] == []
    assert any(
        not np.array_equal(a.numpy(), b.detach().numpy())
        for a, b in zip(before, model.policy.parameters(), strict=True)
    )
    venv.close()


@pytest.mark.slow  # the script flies its model for 100 s: minutes on 2 loaded cores
def test_sb3_baselines_trains_on_e_envs_and_the_model_flies(tmp_path, monkeypatch):
    import importlib
    import json
    from pathlib import Path

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "train"))
    script = importlib.import_module("sb3_baselines")
    code = script.main(["--out", str(tmp_path), "--only", "sac_gains", "--steps-scale", "0.006",
                        "--envs", "3"])  # fmt: skip
    assert code == 0
    (summary,) = json.loads((tmp_path / "summary.json").read_text())
    assert summary["envs"] == 3 and summary["env_steps"] >= 120  # 3 at a time
    flown = json.loads((tmp_path / "sac_gains.eval.json").read_text())  # sb3:PATH, flown
    assert flown["training"]["envs"] == 3 and flown["termination"] == "time_limit"
    assert script.main(["--out", str(tmp_path / "x"), "--envs", "0"]) == 2
