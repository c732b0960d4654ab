"""Build a controller by name ("pid") or from a checkpoint file; one entry point for eval,
render, validate and bench."""

from __future__ import annotations

from pathlib import Path

from mjpid.control import CascadeDesign, CascadePID
from mjpid.control.gains import BAND_PID_CONFIG
from mjpid.errors import ConfigError, ModelError
from mjpid.paths import DEFAULT_SCENE
from mjpid.sim.vehicle import QuadrotorParams

#: Controllers known by name; anything else must be a checkpoint file. "pid": the
#: committed static PID (2-DOF, back-calculation); "pid_band": the original one
#: (integral separation band), kept so comparisons stay reproducible; "pid_dob": "pid"
#: plus a disturbance observer (`mjpid.control.dob`; fed forward on yaw and z);
#: "pid_dob4": "pid" plus the identifier-driven feed-forward of the learned controllers
#: with an untrained identifier (identifier_prior "nominal": the nominal plant), i.e. a
#: classical disturbance observer on all four inner axes in the learned one's own form,
#: so that a trained identifier is credited only with what training adds. The field's
#: non-learned references (docs/baselines.md): "se3" (Lee's geometric controller,
#: `mjpid.control.se3`), "indi" (incremental nonlinear dynamic inversion on its loops,
#: `mjpid.control.indi`), "se3_l1" (se3 plus L1 adaptive augmentation, `mjpid.control.l1`).
CONTROLLER_NAMES = ("pid", "pid_band", "pid_dob", "pid_dob4", "se3", "indi", "se3_l1")
#: The geometric baselines' factories, (params, dt) -> controller.
_BASELINES = {
    "se3": ("mjpid.control.se3", "SE3Controller"),
    "indi": ("mjpid.control.indi", "INDIController"),
    "se3_l1": ("mjpid.control.l1", "SE3L1Controller"),
}


def make_controller(
    spec: str, params: QuadrotorParams, dt: float, *, online: bool = False, seed: int | None = None
):
    """A controller for `spec`: a name in CONTROLLER_NAMES, a checkpoint path,
    "gains:FILE.json" (fixed or scheduled gain multipliers, `mjpid.control.schedule`), or
    "sb3:PATH" (a Stable-Baselines3 model saved by train/sb3_baselines.py).

    online: for learned controllers, keep learning during the episode (frozen otherwise).
    """
    if spec in CONTROLLER_NAMES:
        if online:
            raise ConfigError(
                f"--online applies to learned controllers (checkpoints), not '{spec}'"
            )
        if spec == "pid_band":
            return CascadePID(params, CascadeDesign.load(BAND_PID_CONFIG), dt=dt, label="pid_band")
        if spec == "pid_dob":
            from mjpid.control.dob import DOBPID

            return DOBPID(params, dt=dt)
        if spec == "pid_dob4":
            return untrained_identifier_feedforward(params, dt)
        if spec in _BASELINES:
            import importlib

            module, factory = _BASELINES[spec]
            return getattr(importlib.import_module(module), factory)(params, dt=dt)
        return CascadePID(params, dt=dt)
    if spec.startswith("gains:"):
        if online:
            raise ConfigError(f"--online applies to learned controllers, not '{spec}'")
        from mjpid.control.schedule import GainsFile, ScheduledPID

        return ScheduledPID(params, GainsFile.load(spec[len("gains:") :]), dt=dt)
    if spec.startswith("sb3:"):
        if online:
            raise ConfigError("--online applies to mjpid checkpoints, not to sb3: policies")
        from mjpid.gym.sb3 import load_controller as load_sb3

        return load_sb3(spec[len("sb3:") :], params, dt)
    path = Path(spec)
    if path.is_dir() or path.suffix in (".pt", ".pth") or path.exists():
        from mjpid.learning.checkpoint import load_controller

        return load_controller(path, params, dt, online=online, seed=seed)
    raise ConfigError(
        f"unknown controller '{spec}'; choose from: {', '.join(CONTROLLER_NAMES)}, or a checkpoint path, gains:FILE.json or sb3:PATH"
    )


def vehicle_for(spec: str, model: str | Path | None = None) -> Path:
    """The MJCF to fly controller `spec` on: `model` when given; for a checkpoint, the
    vehicle it was trained on (its config's `model`, when the run named one), so that
    `eval RUN` flies the run's own vehicle; else the bundled scene. `ModelError` (one
    line) when the run's vehicle file is gone."""
    if model is not None:
        return Path(model)
    path = Path(spec)
    if spec in CONTROLLER_NAMES or ":" in spec or not (path.is_dir() or path.exists()):
        return DEFAULT_SCENE
    from mjpid.learning.checkpoint import load_checkpoint

    trained_on = load_checkpoint(path)["config"].model
    if not trained_on:
        return DEFAULT_SCENE
    if not Path(trained_on).is_file():
        raise ModelError(
            f"{spec} was trained on {trained_on}, which is not there (from this folder); "
            "give the vehicle with --model"
        )
    return Path(trained_on)


def untrained_identifier_feedforward(params: QuadrotorParams, dt: float):
    """ "pid_dob4": the static PID with the identifier feed-forward and a nominal-prior
    identifier that never learns. The tuner's and the identifier mean's output layers start
    at zero, so the gains are exactly K^s and the prediction exactly the nominal plant's,
    whatever the (seeded) hidden weights."""
    import torch

    from mjpid.learning.agent import AdaptivePID
    from mjpid.learning.config import AgentConfig
    from mjpid.learning.nets import AgentNets

    config = AgentConfig(feedforward="identifier", identifier_prior="nominal")
    torch.manual_seed(0)  # hidden weights do not reach the outputs; seeded all the same
    nets = AgentNets.for_config(config)
    return AdaptivePID(params, nets, config, dt, record=False, label="pid_dob4")
