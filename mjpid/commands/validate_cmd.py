"""`mjpid validate [--model PATH] [--json PATH] [--plot PATH] [--require-eq1]`.

Exit status: 0 when every check of the vehicle passes its tolerance, 1 when one fails
(the table and the JSON say which), 2 on bad input. The comparisons with the paper's
Eq. 1 are always run and reported, with the reasons Eq. 1 departs from the vehicle; they
decide the exit status only on the reference vehicle (the bundled quadrotor, marked by
`<numeric name="eq1_reference" data="1"/>` in its MJCF) or with --require-eq1.
"""

from __future__ import annotations

import argparse

from mjpid.commands import parse_seed
from mjpid.paths import DEFAULT_MODEL


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--model", default=str(DEFAULT_MODEL), help="multirotor MJCF (default: %(default)s)"
    )
    parser.add_argument("--json", metavar="PATH", help="write the report as JSON")
    parser.add_argument(
        "--plot",
        metavar="PATH",
        help="write the Eq. 1 error-growth figure (.png, .pdf or .svg; no extension: .png)",
    )
    parser.add_argument(
        "--seed", type=parse_seed, default=0, help="seed of the random inputs (default: 0)"
    )
    parser.add_argument(
        "--require-eq1",
        action="store_true",
        help="fail when the paper's Eq. 1 does not fit the vehicle (always so on the reference "
        "vehicle)",
    )
    parser.add_argument(
        "--skip-closed-loop",
        action="store_true",
        help="skip the static-PID flights on all three models",
    )


def run(args: argparse.Namespace) -> int:
    from mjpid.apps.validate import ValidationConfig, run_validation, without_series
    from mjpid.apps.validate_report import format_report
    from mjpid.files import PLOT_SUFFIXES, check_output_file, write_json, writing

    # Outputs are checked before the validation flies anything.
    json_path = None if args.json is None else check_output_file(args.json, "--json")
    plot_path = (
        None
        if args.plot is None
        else check_output_file(args.plot, "--plot", suffixes=PLOT_SUFFIXES, default_suffix=".png")
    )
    report = run_validation(
        args.model,
        ValidationConfig(seed=args.seed),
        closed_loop=not args.skip_closed_loop,
        require_eq1=args.require_eq1,
    )
    print(format_report(report))
    if json_path is not None:
        write_json(json_path, without_series(report))
        print(f"\nwrote {json_path}")
    if plot_path is not None:
        from mjpid.viz.plots import plot_validation

        with writing(plot_path):
            plot_validation(report, plot_path)
        print(f"wrote {plot_path}")
    return 0 if report["passed"] else 1
