"""`mjpid leaderboard SCORECARD... --out FILE.md [--quick]`: rank scorecards of the current
benchmark protocol (docs/benchmark.md); a stale one is refused."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "scorecards", nargs="+", metavar="SCORECARD", help="scorecard.json files (mjpid benchmark)"
    )
    parser.add_argument("--out", required=True, metavar="FILE.md", help="the leaderboard to write")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="rank scorecards of `mjpid benchmark --quick` (only those)",
    )


def run(args: argparse.Namespace) -> int:
    from mjpid.apps.leaderboard import write_leaderboard
    from mjpid.files import check_output_file

    out = check_output_file(args.out, "--out", suffixes=(".md",))
    text = write_leaderboard(args.scorecards, out, quick=args.quick)
    print(text + f"\nwrote {out}")
    return 0
