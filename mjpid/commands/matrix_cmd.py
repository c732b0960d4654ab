"""`mjpid matrix --controllers pid[,pid_band,RUN,online:RUN...] --scenarios all|NAME,...
--tasks square,figure_eight --seeds N --out DIR [--backend B[,B...]] [--workers W]
[--seconds S] [--engine mp|ray [--address ADDR]] [--no-batch]`: every controller x task x
scenario x seed, in parallel over the machine's cores (mp) or as Ray tasks (ray; on a
cluster the files the controller specs name must be at the same path on every node),
in batches where the controller allows (`mjpid.apps.matrix.plan_units`; --no-batch: every
episode alone).

Parse, call, print: the matrix is planned by `mjpid.apps.matrix_plan`, flown by
`mjpid.apps.matrix.run_matrices` and written by `mjpid.apps.matrix_write`.
"""

from __future__ import annotations

import argparse
import os
import sys

from mjpid.errors import ConfigError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--controllers",
        default="pid",
        help="comma-separated controller specs ({controllers}, gains:FILE.json, checkpoints, "
        "sb3:PATH, module.path:factory, FILE.py:factory) "
        "or online:RUN (checkpoint RUN learning online); the first is the reference of the "
        "relative cost (default: %(default)s)",
    )
    parser.add_argument(
        "--scenarios",
        default="all",
        help="'all' (every preset but randomized) or comma-separated presets, '+' "
        "compositions or JSON files (default: %(default)s)",
    )
    parser.add_argument(
        "--tasks", default="square,figure_eight", help="comma-separated (default: %(default)s)"
    )
    parser.add_argument("--seeds", type=int, default=3, help="seeds per cell (default: 3)")
    parser.add_argument(
        "--backend",
        default="mujoco",
        help="plant, or several comma-separated (one output folder each, DIR/<backend>/) "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--seconds", type=float, help="episode length, s (default: each task's own)"
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="parallel processes (default: the machine's cores, %(default)s)",
    )
    parser.add_argument(
        "--engine",
        choices=("mp", "ray"),
        default="mp",
        help="run the episodes in processes of this machine (mp) or as Ray tasks, one CPU "
        "each (ray; needs mjpid[ray]; --workers is then Ray's to choose) (default: %(default)s)",
    )
    parser.add_argument(
        "--address",
        metavar="ADDR",
        help="Ray cluster to join (with --engine ray; default: a local Ray instance)",
    )
    parser.add_argument(
        "--no-batch",
        dest="batch",
        action="store_false",
        help="fly every episode alone (default: the episodes of the built-in controllers, "
        "gains files and frozen checkpoints fly in batches, one batched plant per "
        "controller x task: the same rows, faster)",
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")


def _split(text: str) -> list[str]:
    return [p.strip() for p in text.split(",") if p.strip()]


def run(args: argparse.Namespace) -> int:
    if args.seeds < 1:
        raise ConfigError(f"--seeds must be >= 1, got {args.seeds}")
    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    from mjpid.apps.matrix import run_matrices
    from mjpid.apps.matrix_log import EPISODES_NAME
    from mjpid.apps.matrix_plan import plan_matrices
    from mjpid.files import check_output_dir
    from mjpid.learning.ray_engine import check_engine
    from mjpid.stopping import Stopped, stop_signals_raise

    check_engine(args.engine, args.address)

    backends = _split(args.backend)
    controllers, scenarios, tasks = plan_matrices(
        _split(args.controllers), _split(args.scenarios), _split(args.tasks), backends, args.seconds
    )
    check_output_dir(args.out, "--out")  # bad input first, then the folder, then the work
    try:
        with stop_signals_raise():
            summaries = run_matrices(
                controllers=controllers,
                scenarios=scenarios,
                tasks=tasks,
                seeds=args.seeds,
                out=args.out,
                backends=backends,
                seconds=args.seconds,
                workers=args.workers,
                progress=True,
                engine=args.engine,
                address=args.address,
                batch=args.batch,
            )
    except (Stopped, KeyboardInterrupt) as exc:
        how = f"stopped by {exc}" if isinstance(exc, Stopped) else "interrupted"
        print(
            f"\nmjpid matrix: {how}; every finished episode is kept in {args.out} "
            f"({EPISODES_NAME}); run the same command to resume",
            file=sys.stderr,
        )
        return exc.exit_code if isinstance(exc, Stopped) else 130
    for backend, summary in summaries.items():
        if len(summaries) > 1:
            print(f"\n## backend {backend}\n")
        print(summary)
    return 0
