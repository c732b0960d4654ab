"""`mjpid validate [--model PATH] [--json PATH] [--plot PATH]`.

Exit status: 0 when every check passes its tolerance, 1 when one fails (the table and
the JSON say which), 2 on bad input.
"""

from __future__ import annotations

import argparse

from mjpid.paths import DEFAULT_MODEL


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--model", default=str(DEFAULT_MODEL), help="quadrotor MJCF (default: %(default)s)"
    )
    parser.add_argument("--json", metavar="PATH", help="write the report as JSON")
    parser.add_argument("--plot", metavar="PATH", help="write the Eq. 1 error-growth figure (PNG)")
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the random inputs (default: 0)"
    )
    parser.add_argument(
        "--skip-closed-loop",
        action="store_true",
        help="skip the static-PID flights on all three models",
    )


def run(args: argparse.Namespace) -> int:
    from mjpid.io import write_json
    from mjpid.validate import ValidationConfig, render_report, run_validation, without_series

    report = run_validation(
        args.model, ValidationConfig(seed=args.seed), closed_loop=not args.skip_closed_loop
    )
    print(render_report(report))
    if args.json:
        write_json(args.json, without_series(report))
        print(f"\nwrote {args.json}")
    if args.plot:
        from mjpid.plots import plot_validation

        plot_validation(report, args.plot)
        print(f"wrote {args.plot}")
    return 0 if report["passed"] else 1
