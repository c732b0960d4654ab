"""The repository's leaderboard, docs/leaderboard.md, from the scorecards in
docs/scorecards/ (docs/benchmark.md).

    python train/leaderboard.py                  # regenerate docs/leaderboard.md (make leaderboard)
    python train/leaderboard.py --add SPEC ...   # benchmark each SPEC (mjpid benchmark, into
        # out/benchmark/<label>/), commit-ready: docs/scorecards/<label>.json, then regenerate
        # (make scorecard SPEC=...)
    python train/leaderboard.py --all            # --add every controller in BUILT_IN (~3 min each
        # on the 2-core reference machine)
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCORECARDS = ROOT / "docs" / "scorecards"
LEADERBOARD = ROOT / "docs" / "leaderboard.md"
#: The controllers this checkout ships whose scorecards are committed.
BUILT_IN = (
    "pid",
    "pid_band",
    "pid_dob",
    "pid_dob4",
    "gains:mjpid/configs/gains/best_fixed_pm50.json",
    "gains:mjpid/configs/gains/best_fixed_wide.json",
    "gains:mjpid/configs/gains/best_fixed_xy_pm50.json",
    "se3",
    "indi",
    "se3_l1",
    "a2c16_return",
)


def add(spec: str, workers: int) -> Path:
    """Benchmark `spec`; its scorecard copied into docs/scorecards/<label>.json."""
    from mjpid import cli
    from mjpid.apps.matrix_plan import controller_label
    from mjpid.errors import MjpidError
    from mjpid.files import atomic_write_bytes

    label = controller_label(spec)
    slug = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in label)
    out = ROOT / "out" / "benchmark" / slug
    status = cli.main(["benchmark", spec, "--out", str(out), "--workers", str(workers)])
    if status != 0:
        raise MjpidError(f"mjpid benchmark {spec} failed (exit {status})")
    target = SCORECARDS / f"{slug}.json"
    atomic_write_bytes(target, (out / "scorecard.json").read_bytes())
    return target


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--add", nargs="+", metavar="SPEC", help="benchmark these controllers first")
    p.add_argument("--all", action="store_true", help="benchmark every controller in BUILT_IN")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = p.parse_args(argv)

    from mjpid.apps.leaderboard import write_leaderboard
    from mjpid.errors import MjpidError

    try:
        for spec in (args.add or []) + (list(BUILT_IN) if args.all else []):
            print(f"wrote {add(spec, args.workers)}")
        cards = sorted(SCORECARDS.glob("*.json"))
        print(write_leaderboard(cards, LEADERBOARD))
    except MjpidError as exc:
        print(f"leaderboard: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {LEADERBOARD}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
