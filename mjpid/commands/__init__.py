"""CLI subcommands: each module has add_arguments(parser) and run(args) -> exit code.

Heavy imports (torch, matplotlib) happen inside run(), so --help is fast; the choices in the
help come from the registries that define them (tasks, scenarios, backends, controllers),
looked up only when the help is printed (`RegistryHelpFormatter`). What every command's
parser shares lives here, below `mjpid.cli`, so that a command run on its own (`mjpid
render`'s child process) needs nothing from the CLI module: `OneLineParser` (one-line
errors), the help formatter, the flight and scenario options.
"""

from __future__ import annotations

import argparse

from mjpid.learning.config import SEED_MAX
from mjpid.paths import DEFAULT_SCENE
from mjpid.sim import BACKENDS


def one_of(names) -> str:
    """'a, b or c': choices for a help string, from the registry that defines them."""
    names = list(names)
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} or {names[-1]}"


def _task_names() -> str:
    from mjpid.tasks import task_names

    return one_of(task_names())


def _scenario_names() -> str:
    from mjpid.tasks.scenarios import scenario_names

    return ", ".join(scenario_names())


def _controller_names() -> str:
    from mjpid.apps.controllers import CONTROLLER_NAMES, installed_controllers

    return ", ".join(CONTROLLER_NAMES + tuple(installed_controllers()))


#: Placeholders in help strings, filled from the registries only when help is printed:
#: building the parser must not import MuJoCo, which picks its GL backend once, on import
#: (`mjpid render` chooses it first).
REGISTRY_PLACEHOLDERS = {
    "{tasks}": _task_names,
    "{scenarios}": _scenario_names,
    "{controllers}": _controller_names,
    "{backends}": lambda: one_of(BACKENDS),
}


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line: 'prog: error: message'."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class RegistryHelpFormatter(argparse.HelpFormatter):
    """Fills `REGISTRY_PLACEHOLDERS` in help strings as the help is printed."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = super()._get_help_string(action)
        for key, names in REGISTRY_PLACEHOLDERS.items():
            if text and key in text:
                text = text.replace(key, names())
        return text


def parse_seed(text: str) -> int:
    """argparse type of --seed: an integer in [0, SEED_MAX] (what numpy's seeding takes)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"seed must be an integer, got '{text}'") from None
    if not 0 <= value <= SEED_MAX:
        raise argparse.ArgumentTypeError(f"seed must be in [0, {SEED_MAX}], got {value}")
    return value


def add_flight_arguments(parser: argparse.ArgumentParser, backend_help: str = "") -> None:
    """The options of every command that flies one episode (eval, render)."""
    parser.add_argument("--task", default="square", help="{tasks} (default: %(default)s)")
    parser.add_argument(
        "--controller",
        default="pid",
        help="a named controller ({controllers}; 'pid' is the 2-DOF static PID), "
        "gains:FILE.json, a checkpoint (file or run folder), sb3:PATH (a Stable-Baselines3 "
        "model), or a plug-in module.path:factory or FILE.py:factory (docs/controllers.md) "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--backend",
        default="mujoco",
        help=f"{{backends}}{backend_help} (default: %(default)s)",
    )
    parser.add_argument(
        "--seed",
        type=parse_seed,
        default=0,
        help="seed of the initial state and learner (default: 0)",
    )
    parser.add_argument(
        "--model",
        help="multirotor MJCF: a scene, or a vehicle alone, which is flown in the arena "
        "(floor, light, cameras) (default: for a checkpoint the vehicle it was trained on, "
        f"else {DEFAULT_SCENE})",
    )
    parser.add_argument(
        "--random-init", action="store_true", help="perturb the initial position and attitude"
    )
    add_scenario_argument(parser)


def add_scenario_argument(parser: argparse.ArgumentParser, default: str | None = "nominal") -> None:
    """--scenario: a preset, presets joined by '+', or a JSON file (docs/scenarios.md)."""
    parser.add_argument(
        "--scenario",
        default=default,
        metavar="NAME|FILE.json",
        help="plant, wind and sensor effects: a preset ({scenarios}), "
        "presets joined by '+', or a JSON file (docs/scenarios.md)"
        + (" (default: %(default)s)" if default else ""),
    )
