"""`mjpid report`: every figure from a tiny run, the table, and clear errors for bad folders."""

from __future__ import annotations

import json
import subprocess
import sys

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
