"""What a matrix flies, checked before anything is flown: the controller specs (`online:RUN`
and their labels for tables), the tasks, the scenarios (`all` expanded to the evaluation
presets), the backends and the episode length; a bad entry is a one-line `ConfigError`."""

from __future__ import annotations

from pathlib import Path

from mjpid.errors import ConfigError


def plan_matrices(controllers, scenarios, tasks, backends, seconds):
    """`plan_matrix` for several backends (each checked, named once)."""
    from mjpid.sim.physics import BACKENDS

    if not backends:
        raise ConfigError("--backend needs at least one entry")
    if len(set(backends)) != len(backends):
        raise ConfigError(f"--backend names a backend twice: {','.join(backends)}")
    for b in backends:
        if b not in BACKENDS:
            raise ConfigError(f"unknown backend '{b}'; choose from: {', '.join(BACKENDS)}")
    return plan_matrix(controllers, scenarios, tasks, backends[0], seconds)


ONLINE_PREFIX = "online:"


def parse_controller(controller: str) -> tuple[str, bool]:
    """(the `make_controller` spec, online) of a matrix controller: `online:RUN` flies
    checkpoint RUN learning online, anything else as `make_controller` builds it."""
    if controller.startswith(ONLINE_PREFIX):
        return controller[len(ONLINE_PREFIX) :], True
    return controller, False


def controller_label(controller: str) -> str:
    """A short name for tables: names stay, files give their name (without a .json
    suffix), plug-ins "module:factory" (the module's last part, a file's stem),
    `online:RUN` gives "RUN (online)"; a run's RUN/best.pt gives "RUN (best)" and its
    validation weights RUN/validated/steps_N.pt "RUN @N" (every run's are named alike)."""
    spec, online = parse_controller(controller)
    if online:
        return f"{controller_label(spec)} (online)"

    from mjpid.apps.controllers import is_named, is_plugin_spec

    if is_named(spec):
        return spec
    if is_plugin_spec(spec):  # module.path:factory -> path:factory, FILE.py:f -> FILE:f
        module, factory = spec.rsplit(":", 1)
        stem = Path(module).stem if module.endswith(".py") else module.rsplit(".", 1)[-1]
        return f"{stem}:{factory}"
    path = Path(spec.split(":", 1)[1] if ":" in spec else spec)  # sb3:PATH, gains:FILE
    name = path.name
    if name == "best.pt":  # a run's best-on-validation weights: "RUN (best)"
        return f"{path.parent.name} (best)"
    if path.parent.name == "validated" and name.startswith("steps_") and name.endswith(".pt"):
        return f"{path.parent.parent.name} @{int(name[len('steps_') : -len('.pt')])}"
    return name[: -len(".json")] if name.endswith(".json") else name


def plan_matrix(
    controllers: list[str],
    scenarios: list[str],
    tasks: list[str],
    backend: str,
    seconds: float | None,
) -> tuple[list[str], list[str], list[str]]:
    """Check the matrix's inputs (one-line `ConfigError`s); expand --scenarios all."""
    from mjpid.errors import ConfigError
    from mjpid.sim.physics import BACKENDS
    from mjpid.tasks import task_names
    from mjpid.tasks.scenarios import EVALUATION_PRESETS, get_scenario

    if scenarios == ["all"]:
        scenarios = list(EVALUATION_PRESETS)
    if not controllers or not scenarios or not tasks:
        raise ConfigError("--controllers, --scenarios and --tasks each need at least one entry")
    for s in scenarios:
        get_scenario(s)  # refuse a bad name before starting anything
    for t in tasks:
        if t not in task_names():
            raise ConfigError(f"unknown task '{t}'; choose from: {', '.join(task_names())}")
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend '{backend}'; choose from: {', '.join(BACKENDS)}")
    if seconds is not None and not seconds > 0:
        raise ConfigError(f"--seconds must be positive, got {seconds:g}")
    _check_controllers(controllers)
    labels = [controller_label(c) for c in controllers]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"controllers need distinct names, got {', '.join(labels)}")
    return controllers, scenarios, tasks


def _check_controllers(controllers: list[str]) -> None:
    """Build each controller once (on the bundled vehicle) so that a bad spec is refused,
    by `make_controller`'s own message, before anything is flown."""
    from mjpid.apps.controllers import make_controller
    from mjpid.paths import DEFAULT_SCENE
    from mjpid.sim.vehicle import load_model
    from mjpid.tasks.quadrotor import DEFAULT_CONTROL_TIMESTEP

    params = load_model(DEFAULT_SCENE)[1]
    for c in controllers:
        spec, online = parse_controller(c)
        make_controller(spec, params, DEFAULT_CONTROL_TIMESTEP, online=online)
