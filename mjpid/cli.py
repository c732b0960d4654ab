"""The `mjpid` command line: validate, eval, train, render, report, bench, matrix,
check-controller, benchmark, leaderboard.

Every subcommand has --help; bad input gives one line on stderr and exit status 2.
Subcommands live in their own modules and register here through `COMMANDS`.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from mjpid import __version__
from mjpid.commands import OneLineParser, RegistryHelpFormatter
from mjpid.errors import MjpidError

#: subcommand -> (module with add_arguments(parser) and run(args) -> int, one-line help)
# fmt: off
COMMANDS = {
    "validate": ("mjpid.commands.validate_cmd", "check MuJoCo against Eq. 2, Eq. 1 and a rigid body"),
    "eval": ("mjpid.commands.eval_cmd", "fly one controller on one task and backend, report metrics"),
    "train": ("mjpid.commands.train_cmd", "train the adaptive PID with A3C or A2C into a run folder"),
    "render": ("mjpid.commands.render_cmd", "off-screen video of a rollout (EGL, OSMesa fallback)"),
    "report": ("mjpid.commands.report_cmd", "the paper's figures and a metrics table from run folders"),
    "bench": ("mjpid.commands.bench_cmd", "throughput: physics, environment, controllers, training"),
    "matrix": ("mjpid.commands.matrix_cmd", "every controller x task x scenario x seed: table, JSON, figure"),
    "check-controller": ("mjpid.commands.check_cmd", "does a controller keep the contract? finite, in limits, deterministic, resets, hovers"),
    "benchmark": ("mjpid.commands.benchmark_cmd", "score a controller on the versioned benchmark protocol: scorecard.json/.md"),
    "leaderboard": ("mjpid.commands.leaderboard_cmd", "rank benchmark scorecards into a markdown leaderboard"),
}
# fmt: on


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="mjpid",
        description="MuJoCo benchmark for A3C/A2C-tuned PID control of a quadrotor.",
    )
    parser.add_argument("--version", action="version", version=f"mjpid {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    sub.required = True
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(
            name, help=help_text, description=help_text, formatter_class=RegistryHelpFormatter
        )
        p.set_defaults(_module=module)
        importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    module = importlib.import_module(args._module)
    try:
        return int(module.run(args) or 0)
    except MjpidError as exc:
        print(f"mjpid {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mjpid {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into e.g. `head`
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
