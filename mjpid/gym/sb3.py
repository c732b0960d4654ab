"""Stable-Baselines3 policies trained on the mjpid Gymnasium environments, as controllers.

A model is saved with SB3's own `save` plus one extra attribute, `mjpid_env` (the env id,
its keyword arguments, the algorithm and the training cost), stored as plain JSON in the
zip's `data` entry. `mjpid eval --controller sb3:PATH` reads that entry to pick the
algorithm class and the environment's observation/action mapping (`mjpid.gym.envs`),
then flies the policy deterministically through the same `*Core` the environment uses.

Loading runs no code from the file (docs/trust.md). SB3's `load` unpickles (cloudpickle)
every field of `data` stored as ":serialized:" that it is not handed through
`custom_objects`; a pickle can run any code. So the zip is read once into memory, its
`data` read as plain JSON, and every serialized field SB3 needs is built here
(`SUPPLIED`: the policy class from the algorithm, the spaces from the environment's
core, constant stand-ins for the training-only schedules and buffers); a zip carrying
any other serialized field is refused before SB3 sees it. The weights (`*.pth`) are
first read here with `torch.load(weights_only=True)`, which admits tensors and plain
containers only: a weights file that needs anything else is refused too, whatever
SB3's own `torch.load` would do with it.
"""

from __future__ import annotations

import io
import json
import os
import pickle
import warnings
import zipfile
from pathlib import Path

import numpy as np

from mjpid.control import CascadeDesign, ControlOutput
from mjpid.errors import CheckpointError, ConfigError
from mjpid.gym.envs import GainTuningCore, RotorThrustCore, core_spaces

PREFIX = "sb3:"
#: Algorithms a saved model may name, and their SB3 class names.
ALGOS = {"ppo": "PPO", "sac": "SAC"}
#: Environment ids (without the "mjpid/" namespace) and the core that maps for them.
CORES = {"GainTuning-v0": GainTuningCore, "RotorThrust-v0": RotorThrustCore}
INSTALL_HINT = "pip install 'mjpid[sb3]'"
#: How SB3 marks a cloudpickled field of a model's `data`.
SERIALIZED = ":serialized:"
#: The serialized fields of `data` mjpid builds itself (`supplied_objects`): the only
#: ones a model may carry. The schedules and buffers only matter to further training,
#: which a loaded model is not for.
SUPPLIED = (
    "policy_class",  # the algorithm's MlpPolicy
    "observation_space",  # from the environment's core
    "action_space",
    "lr_schedule",  # constant stand-ins (training only)
    "clip_range",
    "train_freq",
    "rollout_buffer_class",  # SB3's own buffers
    "replay_buffer_class",
    "_last_obs",  # None: rollout state of the training session
    "_last_episode_starts",
    "_last_original_obs",
    "ep_info_buffer",
    "ep_success_buffer",
)


def stable_baselines3():
    """The stable_baselines3 module, or a `ConfigError` saying how to install it."""
    try:
        import stable_baselines3
    except ImportError:
        raise ConfigError(
            f"sb3: controllers need Stable-Baselines3, which is not installed ({INSTALL_HINT})"
        ) from None
    return stable_baselines3


def training_logger(folder: str | Path | None = None):
    """An SB3 logger for `model.set_logger`: SB3's training metrics as `folder`/progress.csv,
    or nothing at all when folder is None. (SB3's own default, without a tensorboard_log,
    makes an empty folder under the system's temp directory on every `learn`.)"""
    from stable_baselines3.common.logger import CSVOutputFormat, Logger

    if folder is None:
        return Logger(folder=None, output_formats=[])
    Path(folder).mkdir(parents=True, exist_ok=True)
    return Logger(folder=str(folder), output_formats=[CSVOutputFormat(f"{folder}/progress.csv")])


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
    # Saved beside it, then renamed: a model file is never half written.
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.zip")
    try:
        model.save(tmp, include=["mjpid_env"])
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _read_model(path: Path) -> tuple[bytes, dict]:
    """The bytes of the model zip at `path` and its `data` entry, read as plain JSON."""
    if not path.is_file():
        raise ConfigError(f"sb3 model not found: {path}")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read sb3 model {path}: {exc.strerror or exc}") from None
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as z:
            data = json.loads(z.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError):
        raise CheckpointError(f"{path} is not a Stable-Baselines3 model (.zip)") from None
    if not isinstance(data, dict):
        raise CheckpointError(f"{path} is not a Stable-Baselines3 model (.zip)")
    return raw, data


def read_meta(path: str | Path) -> dict:
    """The `mjpid_env` metadata of a saved model (no SB3 needed, nothing unpickled)."""
    path = Path(path)
    return _meta(path, _read_model(path)[1])


def _meta(path: Path, data: dict) -> dict:
    meta = data.get("mjpid_env")
    if not isinstance(meta, dict) or meta.get("algo") not in ALGOS:
        raise CheckpointError(
            f"{path} was not saved by train/sb3_baselines.py (no mjpid_env metadata)"
        )
    if _env_name(meta.get("env_id")) not in CORES:
        raise CheckpointError(f"{path}: unknown environment '{meta.get('env_id')}'")
    if not isinstance(meta.get("training"), dict):
        raise CheckpointError(f"{path}: bad training record in its metadata")
    return meta


def serialized_fields(data: dict) -> list[str]:
    """The fields of a model's `data` that SB3 would unpickle (cloudpickle) on loading."""
    return [k for k, v in data.items() if isinstance(v, dict) and SERIALIZED in v]


def check_serialized(path: str | Path, data: dict) -> None:
    """Refuse (`CheckpointError`, one line) a model whose `data` carries a serialized
    field mjpid does not build itself: unpickling it could run any code."""
    foreign = [k for k in serialized_fields(data) if k not in SUPPLIED]
    if foreign:
        raise CheckpointError(
            f"{path}: refused: its data carries serialized (pickled) field(s) mjpid does not "
            f"supply, {', '.join(foreign)}; loading them could run code (see docs/trust.md)"
        )


def check_weights(path: str | Path, raw: bytes) -> None:
    """Refuse (`CheckpointError`, one line) a model whose `*.pth` entries are not plain
    weights: each must load with `torch.load(weights_only=True)`, which runs no code."""
    import torch

    with zipfile.ZipFile(io.BytesIO(raw)) as z:
        for name in z.namelist():
            if not name.endswith(".pth"):
                continue
            try:
                with warnings.catch_warnings():  # torch's notes on odd pickles: the refusal says it
                    warnings.simplefilter("ignore")
                    torch.load(io.BytesIO(z.read(name)), map_location="cpu", weights_only=True)
            except (pickle.UnpicklingError, RuntimeError, ValueError, EOFError, zipfile.BadZipFile):
                raise CheckpointError(
                    f"{path}: refused: {name} is not plain weights (it needs more than "
                    "tensors to load, which could run code; see docs/trust.md)"
                ) from None


def supplied_objects(algo, data: dict, core) -> dict:
    """SB3 `custom_objects` for every field in `SUPPLIED`: built here, never unpickled."""
    observation_space, action_space = core_spaces(core)

    def constant(value: float):
        return lambda _progress_remaining: value

    from stable_baselines3.common.buffers import ReplayBuffer, RolloutBuffer
    from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit

    rate = data.get("learning_rate")
    rate = float(rate) if isinstance(rate, int | float) and not isinstance(rate, bool) else 0.0
    objects = {
        "policy_class": algo.policy_aliases["MlpPolicy"],
        "observation_space": observation_space,
        "action_space": action_space,
        "lr_schedule": constant(rate),
        "clip_range": constant(0.2),
        "train_freq": TrainFreq(1, TrainFrequencyUnit.STEP),
        "rollout_buffer_class": RolloutBuffer,
        "replay_buffer_class": ReplayBuffer,
        "_last_obs": None,
        "_last_episode_starts": None,
        "_last_original_obs": None,
        "ep_info_buffer": None,
        "ep_success_buffer": None,
    }
    # Only what the file has (SB3 reads every custom object it is given, as is).
    return {k: objects[k] for k in SUPPLIED if k in data}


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
    """An `SB3Controller` for the model at `path` (a .zip written by `save_model`); a
    model carrying a serialized field mjpid does not supply is refused before anything
    is unpickled (`check_serialized`)."""
    path = Path(path)
    raw, data = _read_model(path)
    meta = _meta(path, data)
    check_serialized(path, data)
    check_weights(path, raw)
    algo = getattr(stable_baselines3(), ALGOS[meta["algo"]])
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
    # The same bytes that were checked (the file may change meanwhile).
    try:
        model = algo.load(
            io.BytesIO(raw), device="cpu", custom_objects=supplied_objects(algo, data, core)
        )
    except (RuntimeError, ValueError, KeyError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(
            f"{path}: the policy does not load for {meta['env_id']} ({first})"
        ) from None
    steps = meta["training"].get("env_steps")
    budget = f", {steps:,} steps" if isinstance(steps, int) else ""
    return SB3Controller(model, core, f"{meta['algo']}-{_env_name(meta['env_id'])}{budget}")
