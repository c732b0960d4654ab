"""`mjpid report`: every figure from a tiny run, the table, and clear errors for bad folders."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from mjpid.apps.evaluate import evaluate, save_evaluation
from mjpid.files import write_json
from mjpid.learning.config import TrainConfig
from mjpid.learning.train import train
from mjpid.viz.report import ReportError, build_report, load_run


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    static = root / "static_pid"
    for backend in ("mujoco", "eq1"):
        result, episode = evaluate("square", "pid", backend, seconds=3.0)
        save_evaluation(static, f"square_{backend}", result, episode)
    write_json(static / "config.json", {"controller": "pid"})
    runs = [static]
    for algo, workers in (("a2c", 1), ("a3c", 2)):
        run = root / algo
        config = TrainConfig.from_dict(
            {
                "algo": algo,
                "workers": workers,
                "episodes": 2,
                "episode_seconds": 2.0,
                "agent": {"objective": "paper"},
            }
        )
        train(config, run, progress=False)
        result, episode = evaluate("square", str(run), "mujoco", seconds=3.0)
        save_evaluation(run, "square_mujoco", result, episode)
        runs.append(run)
    return root, runs


@pytest.mark.slow  # > 10 s: make test-slow (CI runs it)
def test_report_draws_every_figure_and_the_table(tiny_runs, tmp_path):
    root, runs = tiny_runs
    report = build_report(runs, tmp_path / "report")
    names = {p.name for p in (tmp_path / "report").glob("*.png")}
    assert names == {
        f"{kind}_paper.png"
        for kind in ("tracking_xyz", "attitude", "reward", "loss", "convergence", "gains")
    }
    for name in names:
        assert (tmp_path / "report" / name).stat().st_size > 20_000, name
    text = report.read_text()
    assert "| static PID |" in text and "| A3C-PID (2 workers) | paper | 1 |" in text
    assert "| A2C-PID (1 agent) | paper | 1 |" in text
    for name in names:
        assert f"({name})" in text
    # A folder of run folders stands for all of them.
    again = build_report([root], tmp_path / "report2")
    assert again.read_text().count("| A3C-PID") == 1


def test_bad_run_folders_are_refused_clearly(tmp_path):
    with pytest.raises(ReportError, match="is not a folder"):
        load_run(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ReportError, match=r"no config\.json"):
        load_run(tmp_path / "empty")
    (tmp_path / "garbage").mkdir()
    (tmp_path / "garbage" / "config.json").write_text("{not json")
    with pytest.raises(ReportError, match="not valid JSON"):
        load_run(tmp_path / "garbage")
    (tmp_path / "untrained").mkdir()
    (tmp_path / "untrained" / "config.json").write_text(json.dumps({"train": {"algo": "a3c"}}))
    with pytest.raises(ReportError, match="no training metrics"):
        load_run(tmp_path / "untrained")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "mjpid.cli",
            "report",
            str(tmp_path / "empty"),
            "--out",
            str(tmp_path / "r"),
        ],
        capture_output=True,
        text=True,
    )
    assert (
        proc.returncode == 2
        and len(proc.stderr.strip().splitlines()) == 1
        and "no config.json" in proc.stderr
    )


def test_gain_trace_rows_hold_a_few_controllers_each_and_keep_online_twins_together():
    from mjpid.viz.plots import FAMILY_SIZE, gain_trace_families

    labels = ["pid", "pid_dob", "pid_dob4", "best_fixed", "a3c_s0", "a3c_s0 (online)", "a2c_s0"]
    rows = list(gain_trace_families(labels).values())
    assert rows == [
        ["pid", "pid_dob", "pid_dob4"],
        ["best_fixed"],
        ["a3c_s0", "a3c_s0 (online)"],
        ["a2c_s0"],
    ]
    assert all(len(r) <= FAMILY_SIZE for r in rows)
    assert sorted(x for r in rows for x in r) == sorted(labels)  # each label drawn once


def test_gain_trace_figure_draws_one_row_per_family_and_marks_an_early_end(tmp_path, monkeypatch):
    from mjpid.viz import plots

    t = np.arange(-2.0, 8.0, 0.01)

    def trace(n):
        return {
            "time_s": t[:n],
            "gain_multiplier": np.ones((n, 4, 3)),
            "feedforward": np.zeros((n, 4)),
        }

    panels = {"payload_60_step: pickup at 30 s": {"pid": trace(len(t)), "ended": trace(300)}}
    figures = []
    real_save = plots._save
    monkeypatch.setattr(
        plots, "_save", lambda fig, path: (figures.append(fig), real_save(fig, path))
    )
    plots.plot_gain_traces(panels, tmp_path / "g.png", families={"a": ["pid"], "b": ["ended"]})
    axes = figures[0].axes
    assert len(axes) == 2 * 4  # two rows x (z, roll, pitch, feed-forward)
    crosses = [l for ax in axes for l in ax.lines if l.get_marker() == "x"]
    assert len(crosses) == 4  # the trace that ended early, in each of its row's panels
    assert (tmp_path / "g.png").stat().st_size > 5_000


def test_validation_curve_is_the_mean_and_std_over_seeds_by_hand(tmp_path):
    """Two seeds' validation points on different steps: interpolated onto the union of
    steps within each run's range, then mean ± std (ddof 1) over the runs there."""
    import numpy as np

    from mjpid.viz.report import Run, plot_validation_curves, validation_curve

    def run(points):
        lines = [{"validation/steps": s, "validation/mean_ratio": v, "charts/elapsed_s": 2 * s}
                 for s, v in points]  # fmt: skip
        return Run(tmp_path, "trained", {}, [{"episode": 1}, *lines], {})

    a, b = run([(100, 2.0), (300, 1.0)]), run([(200, 1.0), (400, 3.0)])
    c = validation_curve([a, b])
    assert c["x"].tolist() == [100, 200, 300, 400]
    assert c["count"].tolist() == [1, 2, 2, 1]
    # at 200: a interpolates to 1.5, b is 1.0; at 300: a 1.0, b 2.0
    assert c["mean"].tolist() == pytest.approx([2.0, 1.25, 1.5, 3.0])
    expected = [np.std([1.5, 1.0], ddof=1), np.std([1.0, 2.0], ddof=1)]
    assert c["std"][1:3].tolist() == pytest.approx(expected)
    assert validation_curve([a, b], "charts/elapsed_s")["x"].tolist() == [200, 400, 600, 800]
    assert validation_curve([run([])]) is None
    assert plot_validation_curves({"A2C": [a, b]}, tmp_path / "v.png", "t")
    assert (tmp_path / "v.png").stat().st_size > 0
