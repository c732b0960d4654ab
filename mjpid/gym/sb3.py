"""Stable-Baselines3 policies trained on the mjpid Gymnasium environments, as controllers.

A model is saved with SB3's own `save` plus one extra attribute, `mjpid_env` (the env id,
its keyword arguments, the algorithm and the training cost), stored as plain JSON in the
zip's `data` entry. `mjpid eval --controller sb3:PATH` reads that entry to pick the
algorithm class and the environment's observation/action mapping (`mjpid.gym.envs`),
then flies the policy deterministically through the same `*Core` the environment uses.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from mjpid.control import CascadeDesign, ControlOutput
from mjpid.errors import CheckpointError, ConfigError
from mjpid.gym.envs import GainTuningCore, RotorThrustCore

PREFIX = "sb3:"
#: Algorithms a saved model may name, and their SB3 class names.
ALGOS = {"ppo": "PPO", "sac": "SAC"}
#: Environment ids (without the "mjpid/" namespace) and the core that maps for them.
CORES = {"GainTuning-v0": GainTuningCore, "RotorThrust-v0": RotorThrustCore}
INSTALL_HINT = "pip install 'mjpid[sb3]'"


def stable_baselines3():
    """The stable_baselines3 module, or a `ConfigError` saying how to install it."""
    try:
        import stable_baselines3
    except ImportError:
        raise ConfigError(
            f"sb3: controllers need Stable-Baselines3, which is not installed ({INSTALL_HINT})"
        ) from None
    return stable_baselines3


def save_model(model, path: str | Path, meta: dict) -> Path:
    """Save `model` with SB3's `save`, `meta` (JSON-able: env_id, env_kwargs, algo,
    training) included as `mjpid_env`; returns the .zip path written."""
    for key in ("env_id", "env_kwargs", "algo", "training"):
        if key not in meta:
            raise ConfigError(f"sb3 model metadata lacks '{key}'")
    json.dumps(meta)  # must stay plain JSON in the zip, readable without SB3
    model.mjpid_env = dict(meta)
    path = Path(path)
    path = path if path.suffix == ".zip" else path.with_name(path.name + ".zip")
    model.save(path, include=["mjpid_env"])
    return path


def read_meta(path: str | Path) -> dict:
    """The `mjpid_env` metadata of a saved model (no SB3 needed)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"sb3 model not found: {path}")
    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError):
        raise CheckpointError(f"{path} is not a Stable-Baselines3 model (.zip)") from None
    meta = data.get("mjpid_env")
    if not isinstance(meta, dict) or meta.get("algo") not in ALGOS:
        raise CheckpointError(
            f"{path} was not saved by train/sb3_baselines.py (no mjpid_env metadata)"
        )
    if _env_name(meta.get("env_id")) not in CORES:
        raise CheckpointError(f"{path}: unknown environment '{meta.get('env_id')}'")
    return meta


def _env_name(env_id) -> str | None:
    return env_id.split("/")[-1] if isinstance(env_id, str) else None


class SB3Controller:
    """A saved SB3 policy flying through an environment's core (the `Controller` API)."""

    name = "sb3"

    def __init__(self, model, core, label: str):
        self.model, self.core, self.label = model, core, label
        self._shape = (core.action_size,)

    def reset(self) -> None:
        self.core.reset()

    def act(self, observation) -> ControlOutput:
        x = self.core.observe(observation)
        action, _ = self.model.predict(x, deterministic=True)
        return self.core.act(observation, np.clip(np.reshape(action, self._shape), -1.0, 1.0))


def load_controller(path: str | Path, params, dt: float) -> SB3Controller:
    """An `SB3Controller` for the model at `path` (a .zip written by `save_model`)."""
    meta = read_meta(path)
    sb3 = stable_baselines3()
    algo = getattr(sb3, ALGOS[meta["algo"]])
    model = algo.load(str(path), device="cpu")
    core_cls = CORES[_env_name(meta["env_id"])]
    if core_cls is GainTuningCore and "static_pid" in meta:
        # The static design the policy was trained around (models saved before it was
        # recorded fly around the current default).
        try:
            design = CascadeDesign.from_dict(meta["static_pid"])
        except (KeyError, TypeError, ValueError, ConfigError) as exc:
            raise CheckpointError(f"{path}: bad static_pid in its metadata: {exc}") from None
        core = core_cls(params, dt, design)
    else:
        core = core_cls(params, dt)
    if model.observation_space.shape != (core.observation_size,) or model.action_space.shape != (
        core.action_size,
    ):
        raise CheckpointError(
            f"{path}: the policy's spaces {model.observation_space.shape} -> "
            f"{model.action_space.shape} do not fit {meta['env_id']}"
        )
    steps = meta["training"].get("env_steps")
    budget = f", {steps:,} steps" if isinstance(steps, int) else ""
    return SB3Controller(model, core, f"{meta['algo']}-{_env_name(meta['env_id'])}{budget}")
