"""`mjpid matrix`: the cell statistics by hand, bad input, and a small run end to end."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mjpid.commands.matrix_cmd import markdown, summarize


def _row(label, cost, *, terminated=False, seed=0, events=()):
    return {
        "controller": label,
        "label": label,
        "task": "square",
        "scenario": "payload_60",
        "seed": seed,
        "headline_cost_m": cost,
        "rmse_m": {"xyz": cost + 0.3},
        "terminated": terminated,
        "max_tilt_deg": 25.0,
        "control_effort": 0.1,
        "steady_state_error_m": {"x": 0.0, "y": 0.0, "z": 0.5 * cost},
        "events": list(events),
    }


def test_cells_score_an_early_end_as_the_worst_finished_cost_of_the_row():
    rows = [
        _row("pid", 0.02, seed=0, events=[{"peak_deviation_m": 0.2, "recovery_s": 2.0}]),
        _row("pid", 0.04, seed=1, events=[{"peak_deviation_m": 0.4, "recovery_s": None}]),
        _row("old", 0.10, seed=0),
        _row("old", 0.01, seed=1, terminated=True),  # crashed: scored 0.10, the row's worst
    ]
    cells = summarize(rows, ["pid", "old"], ["square"], ["payload_60"])
    pid, old = cells
    assert pid["cost_mean_m"] == pytest.approx(0.03) and pid["cost_std_m"] == pytest.approx(0.01)
    assert old["cost_mean_m"] == pytest.approx(0.10) and old["cost_std_m"] == 0.0
    assert old["terminated"] == 1 and pid["terminated"] == 0
    assert pid["event_peak_mean_m"] == pytest.approx(0.3)
    assert pid["event_recovery_mean_s"] == 2.0 and pid["event_unrecovered"] == 1
    assert old["steady_state_z_mean_m"] == pytest.approx(0.05)  # the finished seed only
    table = markdown(cells, ["pid", "old"], ["square"], ["payload_60"], 2)
    assert "| payload_60 | 0.030 ± 0.010 | 0.100 ± 0.000 (3.33×) [1/2 ended early] |" in table
    assert "| square | payload_60 | 0.300 / 2.00 (1 not back) |" in table


def _mjpid(*args):
    return subprocess.run(
        [sys.executable, "-m", "mjpid.cli", *args], capture_output=True, text=True, timeout=300
    )


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("--scenarios", "windy"), "unknown scenario 'windy'"),
        (("--tasks", "loop"), "unknown task 'loop'"),
        (("--controllers", "lqr"), "unknown controller 'lqr'"),
        (("--seeds", "0"), "--seeds must be >= 1"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, needle):
    proc = _mjpid("matrix", "--out", str(tmp_path / "m"), *args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
    assert not (tmp_path / "m").exists()


def test_a_small_matrix_end_to_end(tmp_path):
    out = tmp_path / "m"
    proc = _mjpid(
        "matrix",
        *("--controllers", "pid,pid_band", "--scenarios", "nominal,payload_60"),
        *("--tasks", "hover", "--seeds", "2", "--seconds", "2", "--workers", "2"),
        *("--out", str(out)),
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads((out / "matrix.json").read_text())
    assert len(data["runs"]) == 2 * 2 * 2
    assert {(r["label"], r["scenario"], r["seed"]) for r in data["runs"]} == {
        (c, s, k) for c in ("pid", "pid_band") for s in ("nominal", "payload_60") for k in (0, 1)
    }
    assert data["scenario_definitions"]["payload_60"]["effects"][0]["mass_fraction"] == 0.6
    table = (out / "matrix.md").read_text()
    assert "| nominal |" in table and "pid_band" in table
    assert (out / "matrix.png").stat().st_size > 10_000
