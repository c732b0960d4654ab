"""CLI subcommands: each module has add_arguments(parser) and run(args) -> exit code.

Heavy imports (torch, matplotlib, the physics) happen inside run(), so --help is fast.
"""

from __future__ import annotations

import argparse

from mjpid.learning.config import SEED_MAX
from mjpid.paths import DEFAULT_SCENE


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
    parser.add_argument("--task", default="square", help="task name (default: %(default)s)")
    parser.add_argument(
        "--controller",
        default="pid",
        help="'pid' (2-DOF static PID), 'pid_band' (the original one), a checkpoint (file or "
        "run folder) or sb3:PATH (a Stable-Baselines3 model) (default: %(default)s)",
    )
    parser.add_argument(
        "--backend",
        default="mujoco",
        help=f"mujoco, eq1 or rigid_body{backend_help} (default: %(default)s)",
    )
    parser.add_argument(
        "--seed",
        type=parse_seed,
        default=0,
        help="seed of the initial state and learner (default: 0)",
    )
    parser.add_argument(
        "--model",
        default=str(DEFAULT_SCENE),
        help="multirotor MJCF: a scene, or a vehicle alone, which is flown in the arena "
        "(floor, light, cameras) (default: %(default)s)",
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
        help="plant, wind and sensor effects: a preset (nominal, payload_30, payload_60, "
        "payload_60_step, payload_drop_30, rotor_loss_60, inertia_200, wind_dryden, "
        "sensor_noise, motor_lag, battery_sag, randomized), presets joined by '+', or a "
        "JSON file (docs/scenarios.md)" + (" (default: %(default)s)" if default else ""),
    )
