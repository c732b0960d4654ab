"""`mjpid report RUN_DIR [RUN_DIR ...] --out DIR`."""

from __future__ import annotations

import argparse
import shlex
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "runs",
        nargs="+",
        metavar="RUN_DIR",
        help="run folders (training runs, static-PID baseline), or a folder of them",
    )
    parser.add_argument(
        "--out", required=True, metavar="DIR", help="where figures and report.md go"
    )


def run(args: argparse.Namespace) -> int:
    from mjpid.viz.report import build_report

    command = "mjpid report " + " ".join(shlex.quote(a) for a in sys.argv[2:])
    report = build_report(args.runs, args.out, command=command)
    figures = sorted(p.name for p in report.parent.glob("*.png"))
    print(f"wrote {report} and {len(figures)} figures: {', '.join(figures)}")
    return 0
