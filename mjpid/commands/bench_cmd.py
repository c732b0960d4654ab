"""`mjpid bench [--json PATH] [--quick] [--only batched]`."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", metavar="PATH", help="write the figures as JSON")
    parser.add_argument("--quick", action="store_true", help="short runs (about a minute; for CI)")
    parser.add_argument(
        "--only",
        choices=("batched",),
        help="only these rows: batched (E vehicles stepped together: plant, static-PID "
        "environment, A2C training, each against the physics reference, interleaved)",
    )


def run(args: argparse.Namespace) -> int:
    from mjpid.apps.bench import format_bench, run_bench
    from mjpid.files import check_output_file, write_json

    json_path = None if args.json is None else check_output_file(args.json, "--json")
    result = run_bench(quick=args.quick, only=args.only)
    print(format_bench(result))
    if json_path is not None:
        write_json(json_path, result)
        print(f"wrote {json_path}")
    return 0
