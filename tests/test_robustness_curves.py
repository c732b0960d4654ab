"""The study's learning curves (train/robustness_curves.py), recomputed by hand on small
made-up inputs: the test ratio of a snapshot, the mean curve over seeds, the convergence
table's best / last / ends-on-best, and the validation level both algorithms reach."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "train"))

import robustness_curves as rc

from mjpid.learning.validation import CRASH_RATIO

PLAN = {"variants": {"return": {}}, "algos": ["a3c", "a2c"], "scenarios": ["nominal", "a", "b"]}


def row(label, scenario, cost, terminated=False):
    return {"label": label, "scenario": scenario, "headline_cost_m": cost, "terminated": terminated}


def test_a_snapshots_test_ratio_is_the_mean_over_the_held_out_scenarios_but_nominal():
    curves = {
        "runs": [
            row("pid", "nominal", 0.01), row("pid", "a", 0.02), row("pid", "b", 0.04),
            row("r @200", "nominal", 5.0),  # nominal is left out of the mean
            row("r @200", "a", 0.01), row("r @200", "b", 0.06),
            row("r @400", "a", 0.03), row("r @400", "b", 0.05, terminated=True),
        ]
    }  # fmt: skip
    got = rc._test_ratios(curves, PLAN["scenarios"])
    assert got["r @200"] == pytest.approx((0.5 + 1.5) / 2)
    # a flight that ended early counts as at least CRASH_RATIO
    assert got["r @400"] == pytest.approx((1.5 + max(CRASH_RATIO, 0.05 / 0.04)) / 2)
    assert "pid" not in got


def points(*triples):
    return [{"steps": s, "wall_s": w, "validation": v, "test": v + 0.1} for s, w, v in triples]


def test_the_mean_curve_is_over_the_validations_every_seed_reached():
    a = {"points": points((200, 10.0, 1.0), (400, 20.0, 0.8), (600, 30.0, 0.9))}
    b = {"points": points((200, 14.0, 1.2), (400, 30.0, 0.6))}
    xs, mean, std = rc.mean_curve([a, b], "validation")
    assert xs.tolist() == [200, 400]
    assert mean == pytest.approx([1.1, 0.7]) and std == pytest.approx([0.1, 0.1])
    xs, _, _ = rc.mean_curve([a, b], "test", x="wall_s")
    assert xs == pytest.approx([12.0, 25.0])
    # Seeds validate at the first episode end past each boundary: the k-th validations
    # pair up at the mean of their steps (exact step counts would share only the first).
    c = {"points": points((200, 12.0, 1.4), (413, 26.0, 0.7), (612, 40.0, 1.0))}
    xs, mean, _ = rc.mean_curve([a, c], "validation")
    assert xs == pytest.approx([200, 406.5, 606]) and mean == pytest.approx([1.2, 0.75, 0.95])


def curve(algo, seed, pts, reason="plateau: ..."):
    return {"name": f"{algo}_return_s{seed}", "variant": "return", "algo": algo, "seed": seed,
            "stop_reason": reason, "points": pts}  # fmt: skip


def test_the_convergence_table_gives_best_last_and_whether_it_ends_on_its_best():
    curves = [
        curve("a3c", 0, points((200, 1, 1.00), (400, 2, 0.90), (600, 3, 0.915))),  # +1.7 %
        curve("a3c", 1, points((200, 1, 0.80), (400, 2, 0.95)), reason="budget: 2 episodes"),
    ]
    curves[0]["points"][0]["test"] = 0.6  # its lowest test is not where validation was best
    text = rc.convergence_markdown(PLAN, curves)
    (line,) = [x for x in text.splitlines() if x.startswith("| return | A3C")]
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[2] == "2"  # seeds
    assert cells[3] == f"{np.mean([600, 400]):,.0f}"
    assert cells[4] == "budget, plateau"
    assert cells[5] == f"{np.mean([0.90, 0.80]):.3f} (400, 200)"
    assert cells[6] == f"{np.mean([0.915, 0.95]):.3f}"
    assert cells[7] == f"{np.mean([1.00, 0.90]):.3f}"  # test at best
    assert cells[9] == "0" and cells[10] == f"{np.mean([0.915, 0.95]):.3f} / {np.mean([0.915 + 0.1, 0.95 + 0.1]):.3f}"  # fmt: skip
    assert cells[11] == "1 of 2"  # seed 1 climbs back 19 %
    assert cells[12] == f"{np.mean([0.6, 0.80 + 0.1]):.3f}"  # lowest test: seed 0 at 200
    assert "A2C" not in text  # no A2C runs


def test_a_guarded_run_ends_on_the_weights_it_went_back_to():
    """Seed 0's last validation (1.2) sent it back to 400's weights (0.8), which it ends
    with: within 2 % of its best though its last validation is 50 % above."""
    pts = points((200, 1, 1.0), (400, 2, 0.8), (600, 3, 0.81), (800, 4, 1.2))
    pts[-1]["restored"] = True
    guarded = curve("a2c", 0, rc.add_held(pts))
    assert [p["held_steps"] for p in guarded["points"]] == [200, 400, 600, 400]
    text = rc.convergence_markdown(PLAN, [guarded])
    (line,) = [x for x in text.splitlines() if x.startswith("| return | A2C")]
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[6] == "1.200" and cells[9] == "1"  # last validation, returns
    assert cells[10] == "0.800 / 0.900" and cells[11] == "1 of 1"


def test_the_validation_level_is_the_worse_best_and_each_algorithm_s_first_time_to_it():
    curves = [
        curve("a3c", 0, points((200, 10, 1.0), (400, 20, 0.85), (600, 30, 0.80))),
        curve("a2c", 0, points((200, 40, 0.95), (400, 80, 0.90))),
    ]
    text = rc.validation_level_times(PLAN, curves)
    (line,) = [x for x in text.splitlines() if x.startswith("| return")]
    cells = [c.strip() for c in line.strip("|").split("|")]
    level = 0.90 * 1.02  # A2C's best is the worse one
    assert cells[1] == f"{level:.3f}"
    assert cells[2] == "20 / 400" and cells[3] == "80 / 400" and cells[4] == "A3C"
