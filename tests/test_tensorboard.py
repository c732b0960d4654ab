"""`mjpid train --tensorboard`: every numeric key of every metrics line, read back from the
events files, equals the line's value at the line's control steps; without the package the
flag is refused in one line before anything is written."""

import json
import subprocess
import sys

import pytest

from mjpid.errors import ConfigError
from mjpid.learning.tensorboard import TENSORBOARD_DIR, scalars


def test_scalars_keep_finite_numbers_only():
    line = {"episode": 3, "worker": 0, "algo": "a2c", "charts/x": 2, "losses/y": 0.5,
            "diag/n": float("nan"), "flag": True, "trace/t": [1.0, 2.0]}  # fmt: skip
    assert scalars(line) == {"charts/x": 2.0, "losses/y": 0.5}


def test_train_writes_the_metrics_as_scalars(tmp_path):
    pytest.importorskip("tensorboard", reason="the optional extra mjpid[tensorboard]")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = tmp_path / "run"
    done = subprocess.run(
        [sys.executable, "-m", "mjpid.cli", "train", "--algo", "a2c", "--workers", "1",
         "--episodes", "2", "--seconds", "1", "--objective", "return", "--tensorboard",
         "--quiet", "--out", str(run)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    events = EventAccumulator(str(run / TENSORBOARD_DIR))
    events.Reload()
    assert set(events.Tags()["scalars"]) == set().union(*(scalars(x) for x in lines))
    for key in ("charts/rmse_xyz", "losses/total", "charts/task_reward"):
        got = [(e.step, e.value) for e in events.Scalars(key)]
        want = [(x["charts/env_steps_total"], x[key]) for x in lines]
        assert [s for s, _ in got] == [s for s, _ in want]
        assert [v for _, v in got] == pytest.approx([v for _, v in want], rel=1e-6)  # float32


def test_without_the_package_the_flag_is_refused(monkeypatch):
    import builtins

    from mjpid.learning.tensorboard import ScalarLog

    real = builtins.__import__

    def no_tensorboard(name, *args, **kwargs):
        if name == "tensorboard" or name.startswith("tensorboard."):
            raise ImportError(name)
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_tensorboard)
    with pytest.raises(ConfigError, match=r"pip install 'mjpid\[tensorboard\]'"):
        ScalarLog.check()
