"""A table shaped like Neural-Fly's Table 1 from an `mjpid matrix` run: controllers x
wind conditions, the headline cost (3-D position RMSE after the first 3 s, cm, mean over
seeds) and its ratio to the first controller's.

Run: python train/neural_fly_table.py docs/matrix/neural_fly/matrix.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def table(matrix: dict) -> str:
    cells = {(c["scenario"], c["label"]): c for c in matrix["cells"]}
    labels, scenarios = matrix["labels"], matrix["scenarios"]
    ref = labels[0]
    head = "| controller | " + " | ".join(f"`{s}`" for s in scenarios) + " |"
    lines = [head, "|---|" + "---|" * len(scenarios)]
    for label in labels:
        row = []
        for s in scenarios:
            c = cells[(s, label)]
            if c["cost_mean_m"] is None or cells[(s, ref)]["cost_mean_m"] is None:
                row.append("–")  # no cost (an episode shorter than the 3 s left out)
                continue
            cost = 100.0 * c["cost_mean_m"]
            ratio = c["cost_mean_m"] / cells[(s, ref)]["cost_mean_m"]
            ended = f" [{c['terminated']}/{c['runs']} ended early]" if c["terminated"] else ""
            row.append(f"{cost:.1f} ({ratio:.2f}×){ended}")
        lines.append(f"| {label} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("matrix", type=Path, help="matrix.json of an `mjpid matrix` run")
    args = parser.parse_args()
    try:
        matrix = json.loads(args.matrix.read_text())
    except (OSError, ValueError) as exc:
        raise SystemExit(f"cannot read {args.matrix}: {exc}") from None
    print(table(matrix))


if __name__ == "__main__":
    main()
