"""Neural-Fly's Table 1 on this vehicle: controllers x wind conditions on `figure_eight_nf`,
the headline cost (3-D position RMSE after the first 3 s, cm, mean over seeds) and its
ratio to the first controller's (docs/baselines.md says how to read it).

Flies the matrix (`mjpid matrix`: resumable, the episodes its folder's log holds are not
flown again) and writes OUT/table.md beside OUT/matrix.{json,md,png}:

    python train/neural_fly_table.py --out docs/matrix/neural_fly
    python train/neural_fly_table.py --out docs/matrix/neural_fly --add runs/best/run
    python train/neural_fly_table.py --table docs/matrix/neural_fly/matrix.json

--add appends controller specs (a learned checkpoint, gains:FILE.json, ...) to the
default set; in a folder that already holds the default set's episodes only the added
controllers fly.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

#: The controllers of the table, the first the reference of the ratios.
CONTROLLERS = ("pid", "pid_tilt", "pid_dob4", "se3", "indi", "se3_l1")
#: Calm air, Neural-Fly's four winds, and the same at the fractions of this vehicle's
#: largest sustainable wind (docs/baselines.md).
SCENARIOS = (
    "nominal",
    "nf_wind_4p2",
    "nf_wind_8p5",
    "nf_wind_12p1",
    "nf_wind_8p5_sin",
    "nf_scaled_4p2",
    "nf_scaled_8p5",
    "nf_scaled_12p1",
    "nf_scaled_8p5_sin",
)
TASK = "figure_eight_nf"


def table(matrix: dict) -> str:
    """The markdown table of a matrix.json: per controller and scenario the cost of the
    cell's finished runs (cm), × the reference's when neither cell has a crash, and the
    matrix's crash mark ("✗ n/N crashed")."""
    from mjpid.apps.matrix_write import crash_mark

    cells = {(c["scenario"], c["label"]): c for c in matrix["cells"]}
    labels, scenarios = matrix["labels"], matrix["scenarios"]
    ref = labels[0]
    head = "| controller | " + " | ".join(f"`{s}`" for s in scenarios) + " |"
    lines = [head, "|---|" + "---|" * len(scenarios)]
    for label in labels:
        row = []
        for s in scenarios:
            c, b = cells[(s, label)], cells[(s, ref)]
            if c["finished_cost_mean_m"] is None:
                row.append(f"**{crash_mark(c)}**" if c["terminated"] else "–")
                continue
            text = f"{100.0 * c['finished_cost_mean_m']:.1f}"
            if not (c["terminated"] or b["terminated"]):
                text += f" ({c['finished_cost_mean_m'] / b['finished_cost_mean_m']:.2f}×)"
            if c["terminated"]:
                text += f" **{crash_mark(c)}**"
            row.append(text)
        lines.append(f"| {label} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def tilt_line(matrix: dict) -> str:
    """Per controller, the range over the scenarios of the largest tilt flown, deg."""
    parts = []
    for label in matrix["labels"]:
        tilts = [c["max_tilt_deg"] for c in matrix["cells"] if c["label"] == label]
        parts.append(f"{label} {min(tilts):.0f}–{max(tilts):.0f}°")
    return "Largest tilt flown (max over seeds, range over the scenarios): " + ", ".join(parts)


def controller_set(controllers: list[str], add: list[str]) -> list[str]:
    """The matrix's controllers: `controllers` (the first the reference), then each spec
    of `add` that is not among them."""
    return controllers + [c for c in add if c not in controllers]


def _names(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--out", type=Path, help="matrix folder: fly (or resume), then tabulate")
    what.add_argument("--table", type=Path, help="only tabulate this matrix.json")
    parser.add_argument(
        "--add", type=_names, default=[], help="controller specs to add to the default set"
    )
    parser.add_argument(
        "--controllers",
        type=_names,
        default=list(CONTROLLERS),
        help=f"the whole set, the first the reference (default: {','.join(CONTROLLERS)})",
    )
    parser.add_argument("--seeds", type=int, default=2, help="seeds per cell (default: 2)")
    parser.add_argument("--workers", type=int, default=2, help="processes (default: 2)")
    args = parser.parse_args(argv)
    from mjpid.errors import ConfigError

    try:
        if args.table is not None:
            try:
                matrix = json.loads(args.table.read_text())
            except (OSError, ValueError) as exc:
                raise ConfigError(f"cannot read {args.table}: {exc}") from None
        else:
            from mjpid.apps.matrix import run_matrices

            controllers = controller_set(args.controllers, args.add)
            run_matrices(
                controllers=controllers, scenarios=list(SCENARIOS), tasks=[TASK],
                seeds=args.seeds, out=args.out, backends=["mujoco"], workers=args.workers,
                progress=True,
            )  # fmt: skip
            matrix = json.loads((args.out / "matrix.json").read_text())
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    text = table(matrix) + "\n\n" + tilt_line(matrix) + "\n"
    if args.out is not None:
        (args.out / "table.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
