"""`mjpid benchmark SPEC --out DIR [--quick] [--workers W]`: fly a controller and the
reference on the benchmark protocol (mjpid/configs/protocol.json, docs/benchmark.md);
writes DIR/scorecard.json, DIR/scorecard.md and the matrix it flew, DIR/matrix/."""

from __future__ import annotations

import argparse
import os


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "spec",
        metavar="SPEC",
        help="the controller: a name ({controllers}), gains:FILE.json, a checkpoint, sb3:PATH, "
        "or a plug-in module.path:factory or FILE.py:factory (docs/controllers.md)",
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="the protocol's small subset (tests, a first look): not a protocol result",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="parallel processes (default: the machine's cores, %(default)s)",
    )


def run(args: argparse.Namespace) -> int:
    from mjpid.apps.benchmark import plan_benchmark, run_benchmark
    from mjpid.apps.benchmark_protocol import load_protocol
    from mjpid.errors import ConfigError
    from mjpid.files import check_output_dir, one_writer

    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    protocol = load_protocol(quick=args.quick)
    plan_benchmark(args.spec, protocol)  # a bad spec costs no folder and no flight
    out = check_output_dir(args.out, "--out")
    with one_writer(out, "mjpid benchmark"):
        card = run_benchmark(args.spec, out, protocol=protocol, workers=args.workers, progress=True)
    score = "–" if card["score"] is None else f"{card['score']:.3f}"
    print(
        f"{card['controller']['label']}: score {score} (protocol {card['protocol']}"
        + (", --quick" if args.quick else "")
        + f"; crashed {card['crashed']['held_out']} held-out episodes); "
        f"wrote {out / 'scorecard.json'}, {out / 'scorecard.md'}"
    )
    return 0
