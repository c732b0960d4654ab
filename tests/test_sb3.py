"""Stable-Baselines3 on the mjpid environments: SB3's check_env, a short PPO run saved with
SB3's `save` and flown through `mjpid eval --controller sb3:PATH`, checked against the
same policy flown through the Gymnasium environment (a second loop)."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
import zipfile
from pathlib import Path

import gymnasium
import numpy as np
import pytest

import mjpid.gym  # noqa: F401  (registers the environments)
from mjpid.gym.sb3 import save_model, training_logger

from .docs_keys import documented_keys, missing_keys

sb3 = pytest.importorskip(
    "stable_baselines3", reason="Stable-Baselines3 is not installed (pip install 'mjpid[sb3]')"
)
from stable_baselines3.common.env_checker import check_env  # noqa: E402


def _mjpid(*args):
    return subprocess.run(
        [sys.executable, "-m", "mjpid.cli", *args], capture_output=True, text=True
    )


@pytest.mark.parametrize("env_id", ["mjpid/GainTuning-v0", "mjpid/RotorThrust-v0"])
def test_sb3_check_env(env_id):
    env = gymnasium.make(env_id, time_limit=0.5).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, warn=True)
    others = [str(w.message) for w in caught if "infinity" not in str(w.message)]
    assert others == []


@pytest.fixture(scope="module")
def ppo_model(tmp_path_factory):
    """PPO trained for 2048 steps on GainTuning-v0 (5 s hover episodes), saved."""
    kwargs = {"task": "hover", "time_limit": 5.0, "random_init": True}
    env = gymnasium.make("mjpid/GainTuning-v0", **kwargs)
    model = sb3.PPO("MlpPolicy", env, n_steps=512, batch_size=64, seed=0, device="cpu")
    model.set_logger(training_logger())
    model.learn(total_timesteps=2048)
    meta = {
        "env_id": "mjpid/GainTuning-v0",
        "env_kwargs": kwargs,
        "algo": "ppo",
        "training": {"env_steps": int(model.num_timesteps), "wall_s": 0.0, "seed": 0},
    }
    path = save_model(model, tmp_path_factory.mktemp("sb3") / "ppo", meta)
    return model, path


def test_ppo_flies_through_mjpid_eval_as_through_the_env(ppo_model, tmp_path):
    model, path = ppo_model
    assert path.suffix == ".zip" and model.num_timesteps == 2048
    out = tmp_path / "eval.json"
    proc = _mjpid(
        "eval", "--task", "square", "--controller", f"sb3:{path}", "--seconds", "3",
        "--seed", "4", "--json", str(out),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    r = json.loads(out.read_text())
    assert missing_keys(r, documented_keys("eval")) == []
    assert r["controller"] == "ppo-GainTuning-v0, 2,048 steps"
    assert r["controller_spec"] == f"sb3:{path}"
    # The same policy through the Gymnasium env, same task, seed and length.
    env = gymnasium.make("mjpid/GainTuning-v0", task="square", time_limit=3.0)
    obs, _ = env.reset(seed=4)
    actions = []
    while True:
        action, _ = model.predict(obs, deterministic=True)
        actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert np.ptp(np.array(actions), axis=0).max() > 0  # the gains do move: not the static PID
    for key in ("x", "y", "z", "xyz"):
        assert r["rmse_m"][key] == pytest.approx(info["metrics"]["rmse_m"][key], rel=1e-9)
    assert r["mean_reward"] == pytest.approx(info["metrics"]["mean_reward"], rel=1e-9)


@pytest.mark.parametrize(
    ("spec", "extra", "needle"),
    [
        ("sb3:/nonexistent/model.zip", (), "sb3 model not found: /nonexistent/model.zip"),
        ("sb3:NOTZIP", (), "is not a Stable-Baselines3 model"),
        ("sb3:PLAIN", (), "was not saved by train/sb3_baselines.py"),
        ("sb3:MODEL", ("--online",), "--online applies to mjpid checkpoints"),
    ],
)
def test_bad_sb3_specs_are_one_line_errors(spec, extra, needle, tmp_path, ppo_model, cli):
    not_zip = tmp_path / "x.zip"
    not_zip.write_text("hello")
    plain = tmp_path / "plain.zip"
    with zipfile.ZipFile(plain, "w") as z:
        z.writestr("data", json.dumps({"policy_class": "x"}))
    spec = (
        spec.replace("NOTZIP", str(not_zip))
        .replace("PLAIN", str(plain))
        .replace("MODEL", str(ppo_model[1]))
    )
    proc = cli("eval", "--controller", spec, "--seconds", "0.1", *extra)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr


def test_a_gain_scheduler_flies_around_the_static_design_it_was_trained_with(ppo_model, tmp_path):
    from mjpid.control import CascadeDesign
    from mjpid.control.gains import BAND_PID_CONFIG
    from mjpid.gym.sb3 import load_controller, read_meta
    from mjpid.tasks import load

    model, _ = ppo_model
    band = CascadeDesign.load(BAND_PID_CONFIG)
    meta = {
        "env_id": "mjpid/GainTuning-v0",
        "env_kwargs": {},
        "algo": "ppo",
        "training": {"env_steps": 2048, "wall_s": 0.0, "seed": 0},
        "static_pid": band.to_dict(),
    }
    path = save_model(model, tmp_path / "band", meta)
    assert read_meta(path)["static_pid"] == band.to_dict()
    env = load("hover")
    params, dt = env.physics.params, env.control_timestep()
    assert load_controller(path, params, dt).core.cascade.design == band
    # Without the record (models saved before it), the current default design.
    _, plain = ppo_model
    assert load_controller(plain, params, dt).core.cascade.design == CascadeDesign.load()
    assert band != CascadeDesign.load()


class _WritesAFile:
    """Unpickling this runs code: it writes `path` (a stand-in for anything worse)."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (exec, (f"open({self.path!r}, 'w').write('ran')",))


def _with_field(model_zip, out, name, payload):
    """A copy of `model_zip` whose `data` carries `name` as a cloudpickled `payload`."""
    import base64
    import pickle

    with zipfile.ZipFile(model_zip) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    data = json.loads(entries["data"])
    data[name] = {
        ":type:": "<class 'object'>",
        ":serialized:": base64.b64encode(pickle.dumps(payload)).decode(),
    }
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(out, "w") as z:
        for n, raw in entries.items():
            z.writestr(n, raw)
    return out


def test_a_model_with_a_foreign_serialized_field_is_refused_without_running_it(ppo_model, tmp_path):
    from stable_baselines3.common.save_util import json_to_data

    _, path = ppo_model
    # The payload is live: SB3's own reading of `data` runs it.
    probe = tmp_path / "probe-ran"
    live = _with_field(path, tmp_path / "live.zip", "extra", _WritesAFile(probe))
    with zipfile.ZipFile(live) as z:
        json_to_data(z.read("data").decode())
    assert probe.read_text() == "ran"

    target = tmp_path / "must-not-exist"
    evil = _with_field(path, tmp_path / "evil.zip", "extra", _WritesAFile(target))
    proc = _mjpid("eval", "--controller", f"sb3:{evil}", "--seconds", "0.1")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "refused" in lines[0] and "extra" in lines[0], proc.stderr
    assert not target.exists()


def test_a_tampered_field_that_mjpid_supplies_is_never_unpickled(ppo_model, tmp_path):
    """policy_class is built by mjpid (custom_objects): a payload in its place is ignored."""
    _, path = ppo_model
    target = tmp_path / "must-not-exist"
    tampered = _with_field(path, tmp_path / "t.zip", "policy_class", _WritesAFile(target))
    out = tmp_path / "eval.json"
    proc = _mjpid(
        "eval", "--task", "hover", "--controller", f"sb3:{tampered}", "--seconds", "1",
        "--json", str(out),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert not target.exists()
    assert json.loads(out.read_text())["controller"].startswith("ppo-GainTuning-v0")


def test_sac_models_load_through_the_supplied_fields_only(tmp_path):
    from mjpid.gym.sb3 import SUPPLIED, load_controller, serialized_fields
    from mjpid.tasks import load

    env = gymnasium.make("mjpid/GainTuning-v0", time_limit=0.3)
    model = sb3.SAC("MlpPolicy", env, seed=0, device="cpu", learning_starts=10)
    model.set_logger(training_logger())
    model.learn(40)
    meta = {
        "env_id": "mjpid/GainTuning-v0",
        "env_kwargs": {"time_limit": 0.3},
        "algo": "sac",
        "training": {"env_steps": 40, "wall_s": 0.0, "seed": 0},
    }
    path = save_model(model, tmp_path / "sac", meta)
    with zipfile.ZipFile(path) as z:
        fields = serialized_fields(json.loads(z.read("data")))
    assert "policy_class" in fields and set(fields) <= set(SUPPLIED)
    task = load("hover")
    ctrl = load_controller(path, task.physics.params, task.control_timestep())
    obs = np.zeros(ctrl.core.observation_size, dtype=np.float32)
    expected, _ = model.predict(obs, deterministic=True)
    loaded, _ = ctrl.model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(loaded, expected)  # the same weights


def test_a_weights_file_that_would_run_code_is_refused_without_running_it(ppo_model, tmp_path):
    import pickle

    _, path = ppo_model
    target = tmp_path / "must-not-exist"
    with zipfile.ZipFile(path) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    assert "policy.pth" in entries
    entries["policy.pth"] = pickle.dumps(_WritesAFile(target))  # runs on a plain unpickle
    evil = tmp_path / "evil.zip"
    with zipfile.ZipFile(evil, "w") as z:
        for n, raw in entries.items():
            z.writestr(n, raw)
    proc = _mjpid("eval", "--controller", f"sb3:{evil}", "--seconds", "0.1")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "policy.pth is not plain weights" in lines[0], proc.stderr
    assert not target.exists()


@pytest.mark.slow
def test_the_models_train_sb3_baselines_writes_still_fly(tmp_path):
    script = Path(__file__).resolve().parents[1] / "train" / "sb3_baselines.py"
    out = tmp_path / "sb3"
    proc = subprocess.run(
        [sys.executable, str(script), "--out", str(out), "--only", "ppo_gains", "sac_gains",
         "--steps-scale", "0.005"],
        capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    for name in ("ppo_gains", "sac_gains"):
        flown = json.loads((out / f"{name}.eval.json").read_text())  # flown by the script
        assert flown["termination"] == "time_limit"
        again = _mjpid("eval", "--controller", f"sb3:{out / name}.zip", "--seconds", "2")
        assert again.returncode == 0, again.stderr
    assert not list(out.glob(".*.tmp.zip"))  # saved atomically, nothing left beside
