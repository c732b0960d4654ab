"""Build a controller by name ("pid"), from a checkpoint file or from a plug-in; one entry
point for eval, render, validate, bench, matrix, check-controller and benchmark.

How a spec is read, first match wins (docs/controllers.md):

1. a built-in name (`CONTROLLER_NAMES`), then a shipped checkpoint's name
   (`shipped_checkpoints`: mjpid/checkpoints/NAME.pt), then a name an installed package
   adds through the entry-point group `mjpid.controllers` (`PLUGIN_GROUP`);
2. `gains:FILE.json`, `sb3:PATH` (the reserved prefixes, `RESERVED_PREFIXES`);
3. a plug-in `module.path:factory` or `path/to/file.py:factory` (`is_plugin_spec`): the
   factory, called as factory(params, dt), returns the controller;
4. anything else is a checkpoint path.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import re
import sys
from pathlib import Path

from mjpid.control import CascadeDesign, CascadePID
from mjpid.control.gains import BAND_PID_CONFIG
from mjpid.errors import ConfigError, ModelError
from mjpid.paths import CHECKPOINTS_DIR, DEFAULT_SCENE
from mjpid.sim.vehicle import QuadrotorParams

#: Controllers known by name; anything else must be a checkpoint file. "pid": the
#: committed static PID (2-DOF, back-calculation); "pid_band": the original one
#: (integral separation band), kept so comparisons stay reproducible; "pid_dob": "pid"
#: plus a disturbance observer (`mjpid.control.dob`; fed forward on yaw and z);
#: "pid_dob4": "pid" plus the identifier-driven feed-forward of the learned controllers
#: with an untrained identifier (identifier_prior "nominal": the nominal plant), i.e. a
#: classical disturbance observer on all four inner axes in the learned one's own form,
#: so that a trained identifier is credited only with what training adds. "pid_tilt":
#: "pid" with its 25 deg tilt limit on the thrust vector's total tilt instead of on roll
#: and pitch separately (`CascadeDesign.tilt_limit` "total"), the tilt authority the
#: geometric controllers have, for comparisons that tilt decides. The field's
#: non-learned references (docs/baselines.md): "se3" (Lee's geometric controller,
#: `mjpid.control.se3`), "indi" (incremental nonlinear dynamic inversion on its loops,
#: `mjpid.control.indi`), "se3_l1" (se3 plus L1 adaptive augmentation, `mjpid.control.l1`).
CONTROLLER_NAMES = (
    "pid",
    "pid_band",
    "pid_dob",
    "pid_dob4",
    "pid_tilt",
    "se3",
    "indi",
    "se3_l1",
)
#: The geometric baselines' factories, (params, dt) -> controller.
_BASELINES = {
    "se3": ("mjpid.control.se3", "SE3Controller"),
    "indi": ("mjpid.control.indi", "INDIController"),
    "se3_l1": ("mjpid.control.l1", "SE3L1Controller"),
}

#: Entry-point group through which an installed package adds controller names: each entry
#: point is a factory (params, dt) -> Controller, e.g. in the package's pyproject.toml
#: `[project.entry-points."mjpid.controllers"] my_ctrl = "my_pkg.control:make"`.
PLUGIN_GROUP = "mjpid.controllers"

#: Spec prefixes that are not plug-in modules ("online:" is the matrix's; a plug-in module
#: of one of these names must be given by a longer path, e.g. `mypkg.gains:make`).
RESERVED_PREFIXES = ("gains", "sb3", "online")

#: Module-name prefix of the plug-in files loaded by path (`FILE.py:factory`).
PLUGIN_FILE_MODULE = "mjpid_plugin_"

_DOTTED = r"[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*"
_PLUGIN_MODULE = re.compile(rf"^({_DOTTED}):({_DOTTED})$")
_PLUGIN_FILE = re.compile(rf"^(.+\.py):({_DOTTED})$")


def is_plugin_spec(spec: str) -> bool:
    """Whether `spec` names a plug-in factory: `module.path:factory` (the module not one of
    `RESERVED_PREFIXES`) or `FILE.py:factory`."""
    m = _PLUGIN_MODULE.match(spec)
    if m:
        return m.group(1) not in RESERVED_PREFIXES
    return _PLUGIN_FILE.match(spec) is not None


def installed_controllers() -> dict:
    """Name -> entry point of every controller an installed package adds (`PLUGIN_GROUP`);
    a built-in name is not overridden."""
    from importlib.metadata import entry_points

    return {
        ep.name: ep for ep in entry_points(group=PLUGIN_GROUP) if ep.name not in CONTROLLER_NAMES
    }


def shipped_checkpoints() -> dict[str, Path]:
    """The learned controllers the package ships, by name: mjpid/checkpoints/NAME.pt."""
    return {p.stem: p for p in sorted(CHECKPOINTS_DIR.glob("*.pt"))}


def is_named(spec: str) -> bool:
    """Whether `spec` is a controller name: built-in, a shipped checkpoint or added by an
    installed package."""
    return (
        spec in CONTROLLER_NAMES or spec in shipped_checkpoints() or spec in installed_controllers()
    )


def _load_factory(spec: str):
    """The callable a plug-in spec names; `ConfigError` (one line) when it cannot be found."""
    m = _PLUGIN_FILE.match(spec)
    if m and not _PLUGIN_MODULE.match(spec):
        path, attr = Path(m.group(1)), m.group(2)
        if not path.is_file():
            raise ConfigError(f"controller plug-in '{spec}': file not found: {path}")
        name = PLUGIN_FILE_MODULE + re.sub(r"\W", "_", str(path.resolve()))
        module = sys.modules.get(name)
        if module is None:
            loader_spec = importlib.util.spec_from_file_location(name, path)
            module = importlib.util.module_from_spec(loader_spec)
            try:
                loader_spec.loader.exec_module(module)
            except Exception as exc:
                raise ConfigError(
                    f"controller plug-in '{spec}': importing {path} raised {_one_line(exc)}"
                ) from None
            sys.modules[name] = module
    else:
        m = _PLUGIN_MODULE.match(spec)
        module_name, attr = m.group(1), m.group(2)
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            raise ConfigError(
                f"controller plug-in '{spec}': no module named '{exc.name}' "
                "(is it installed, or on PYTHONPATH?)"
            ) from None
        except Exception as exc:
            raise ConfigError(
                f"controller plug-in '{spec}': importing {module_name} raised {_one_line(exc)}"
            ) from None
    factory = module
    for part in attr.split("."):
        if not hasattr(factory, part):
            raise ConfigError(f"controller plug-in '{spec}': {module.__name__} has no '{attr}'")
        factory = getattr(factory, part)
    if not callable(factory):
        raise ConfigError(f"controller plug-in '{spec}': '{attr}' is not callable")
    return factory


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def build_plugin(spec: str, factory, params: QuadrotorParams, dt: float):
    """factory(params, dt), checked to be a `Controller` (callable reset and act, a str
    name); `ConfigError` (one line) when the factory raises or returns something else."""
    try:
        ctrl = factory(params, dt)
    except Exception as exc:
        raise ConfigError(
            f"controller plug-in '{spec}': the factory raised {_one_line(exc)}"
        ) from None
    missing = [m for m in ("reset", "act") if not callable(getattr(ctrl, m, None))]
    if missing or not isinstance(getattr(ctrl, "name", None), str):
        lack = f"no {missing[0]}() method" if missing else "no str 'name'"
        raise ConfigError(
            f"controller plug-in '{spec}': the factory returned a {type(ctrl).__name__}, "
            f"which is not a Controller ({lack}; see docs/controllers.md)"
        )
    return ctrl


def make_controller(
    spec: str, params: QuadrotorParams, dt: float, *, online: bool = False, seed: int | None = None
):
    """A controller for `spec`: a name in CONTROLLER_NAMES or added by an installed package
    (`PLUGIN_GROUP`), "gains:FILE.json" (fixed or scheduled gain multipliers,
    `mjpid.control.schedule`), "sb3:PATH" (a Stable-Baselines3 model saved by
    train/sb3_baselines.py), a plug-in "module.path:factory" or "FILE.py:factory", or a
    checkpoint path (the order in which they are tried: the module docstring).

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
        if spec == "pid_tilt":
            design = dataclasses.replace(CascadeDesign.load(), tilt_limit="total")
            return CascadePID(params, design, dt=dt, label="pid_tilt")
        if spec in _BASELINES:
            module, factory = _BASELINES[spec]
            return getattr(importlib.import_module(module), factory)(params, dt=dt)
        return CascadePID(params, dt=dt)
    shipped = shipped_checkpoints().get(spec)
    if shipped is not None:
        from mjpid.learning.checkpoint import load_controller

        return load_controller(shipped, params, dt, online=online, seed=seed)
    plugin = installed_controllers().get(spec) if ":" not in spec else None
    if plugin is not None or is_plugin_spec(spec):
        if online:
            raise ConfigError(f"--online applies to learned controllers, not '{spec}'")
        if plugin is not None:
            try:
                factory = plugin.load()
            except Exception as exc:
                raise ConfigError(
                    f"controller '{spec}' ({plugin.value}, installed): loading raised {_one_line(exc)}"
                ) from None
        else:
            factory = _load_factory(spec)
        return build_plugin(spec, factory, params, dt)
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
        f"unknown controller '{spec}'; choose from: {', '.join(CONTROLLER_NAMES + tuple(shipped_checkpoints()) + tuple(installed_controllers()))}, "
        "or a checkpoint path, gains:FILE.json, sb3:PATH, module.path:factory or FILE.py:factory"
    )


def vehicle_for(spec: str, model: str | Path | None = None) -> Path:
    """The MJCF to fly controller `spec` on: `model` when given; for a checkpoint, the
    vehicle it was trained on (its config's `model`, when the run named one), so that
    `eval RUN` flies the run's own vehicle; else the bundled scene. `ModelError` (one
    line) when the run's vehicle file is gone."""
    if model is not None:
        return Path(model)
    path = Path(spec)
    if is_named(spec) or ":" in spec or not (path.is_dir() or path.exists()):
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
