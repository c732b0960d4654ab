"""`mjpid check-controller SPEC [--seconds S]`: does a controller keep the contract
(`mjpid.apps.check`, docs/controllers.md)? One line per check; exit 1 when one fails."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "spec",
        metavar="SPEC",
        help="a controller: a name ({controllers}), gains:FILE.json, a checkpoint, sb3:PATH, "
        "or a plug-in module.path:factory or FILE.py:factory (docs/controllers.md)",
    )
    parser.add_argument(
        "--seconds",
        type=float,
        help="length of each checking flight, s (default: mjpid.apps.check.CHECK_SECONDS)",
    )


def run(args: argparse.Namespace) -> int:
    from mjpid.apps.check import CHECK_SECONDS, HOVER_TAIL_S, check_controller
    from mjpid.errors import ConfigError

    seconds = CHECK_SECONDS if args.seconds is None else args.seconds
    if not seconds > HOVER_TAIL_S:
        raise ConfigError(f"--seconds must be more than {HOVER_TAIL_S:g}, got {seconds:g}")
    checks = check_controller(args.spec, seconds=seconds)
    for c in checks:
        print(c.line())
    failed = [c.name for c in checks if c.ok is False]
    print(f"{args.spec}: " + (f"FAILED ({', '.join(failed)})" if failed else "passes every check"))
    return 1 if failed else 0
