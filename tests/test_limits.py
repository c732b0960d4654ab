"""Limits that protect the machine: finite episode lengths, worker counts, frame counts,
and a render stopped by SIGTERM leaving no partial file."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from mjpid import cli
from mjpid.apps.evaluate import evaluate
from mjpid.errors import ConfigError
from mjpid.learning import config as config_module
from mjpid.learning.config import TrainConfig, worker_warning
from mjpid.viz import gl as viz_gl
from mjpid.viz import video


def _mjpid(*args, cwd=None, env=None):
    return subprocess.run(
        [sys.executable, "-m", "mjpid.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env={**os.environ, **(env or {})},
    )


@pytest.mark.parametrize("seconds", [math.inf, -math.inf, math.nan, 0.0, -1.0])
def test_eval_refuses_episode_lengths_that_are_not_finite_and_positive(seconds):
    with pytest.raises(ConfigError, match="--seconds must be a finite positive number"):
        evaluate("hover", seconds=seconds)


@pytest.mark.parametrize("seconds", ["inf", "nan", "-1"])
def test_train_seconds_must_be_finite_and_positive(seconds, tmp_path, capsys):
    out = tmp_path / "run"
    status = cli.main(["train", "--seconds", seconds, "--episodes", "2", "--out", str(out)])
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1, err
    assert "episode_seconds must be" in err
    assert not out.exists()


def test_more_a3c_workers_than_cpus_is_warned_about():
    many = TrainConfig(algo="a3c", workers=64, episodes=64)
    line = worker_warning(many, cpus=2)
    assert line is not None and "\n" not in line
    assert line.startswith("64 A3C workers on 2 CPU(s)") and "32x slower" in line
    assert worker_warning(TrainConfig(algo="a3c", workers=2, episodes=2), cpus=2) is None
    # A2C's environments step in lockstep in one process: no CPU limit applies.
    assert worker_warning(TrainConfig(algo="a2c", workers=64, episodes=64), cpus=2) is None


def test_train_prints_the_worker_warning_once_before_training(tmp_path, monkeypatch, capsys):
    calls = []

    def fake_train(config, out, **kwargs):
        calls.append(config.workers)
        return SimpleNamespace(episodes=3, updates=0, sim_seconds=0.0)

    monkeypatch.setattr(config_module, "usable_cpus", lambda: 1)
    monkeypatch.setattr("mjpid.learning.train.train", fake_train)
    argv = ["train", "--algo", "a3c", "--workers", "3", "--episodes", "3", "--quiet"]
    assert cli.main([*argv, "--out", str(tmp_path / "run")]) == 0
    err = capsys.readouterr().err
    assert err == (
        "mjpid train: warning: 3 A3C workers on 1 CPU(s): they will share the cores, so each "
        "runs about 3x slower, and each worker process holds its own copy of torch in memory\n"
    )
    assert calls == [3]


def test_more_workers_than_episodes_is_refused_in_one_line(tmp_path, capsys):
    with pytest.raises(ConfigError, match=r"workers \(64\) must not exceed episodes \(10\)"):
        TrainConfig(workers=64, episodes=10)
    out = tmp_path / "run"
    status = cli.main(["train", "--workers", "64", "--episodes", "10", "--out", str(out)])
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1 and "must not exceed" in err
    assert not out.exists()


def test_frames_may_not_outnumber_physics_steps():
    # 1 s at 1 ms: 1000 physics steps, so at most 1000 frames.
    assert video.check_frame_count(1.0, 1000.0, 1.0, 0.001) == 1000
    with pytest.raises(ConfigError, match="100000 frames from 1000 physics steps"):
        video.check_frame_count(1.0, 100_000.0, 1.0, 0.001)
    # A 4x time-lapse shows a quarter of the frames: 4000 fps is then one frame per step.
    assert video.check_frame_count(1.0, 4000.0, 4.0, 0.001) == 1000
    with pytest.raises(ConfigError, match=r"--fps <= 4000 at --speed 4"):
        video.check_frame_count(1.0, 4004.0, 4.0, 0.001)


def test_render_refuses_more_frames_than_physics_steps_before_flying(tmp_path, offscreen_gl):
    # The model's timestep is known once MuJoCo is imported, i.e. after the GL choice.
    out = tmp_path / "v.mp4"
    t0 = time.perf_counter()
    proc = _mjpid("render", "--fps", "100000", "--seconds", "1", "--out", str(out))
    wall = time.perf_counter() - t0
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "100000 frames from 1000 physics steps" in lines[0], proc.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == []
    assert wall < 60  # rendering 100,000 frames would take hours


def _wait_for(condition, timeout: float):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.05)
    return None


# A render long enough to be stopped mid-way: 600 small frames (tens of seconds).
LONG = ("--seconds", "20", "--fps", "30", "--width", "160", "--height", "120")
# `mjpid render` in a process whose MuJoCo already uses another GL backend (GLFW) than the
# one asked for, so that it renders in a fresh child process (render_cmd's re-run path).
_VIA_CHILD = (
    "import sys, mujoco; from mjpid import cli; sys.exit(cli.main(['render', *sys.argv[1:]]))"
)


@pytest.mark.parametrize("via_child", [False, True], ids=["in_process", "fresh_process"])
def test_sigterm_during_render_removes_the_partial_file(tmp_path, via_child, offscreen_gl):
    out = tmp_path / "v.mp4"
    if via_child:
        gl = "egl" if viz_gl.probe_gl("egl") is None else "osmesa"
        argv = [sys.executable, "-c", _VIA_CHILD, *LONG, "--gl", gl, "--out", str(out)]
        env = {**os.environ, "MUJOCO_GL": "glfw", "PYOPENGL_PLATFORM": ""}
    else:
        argv = [sys.executable, "-m", "mjpid.cli", "render", *LONG, "--out", str(out)]
        env = dict(os.environ)
    proc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path
    )
    try:
        partial = _wait_for(lambda: list(tmp_path.glob(".v.*.partial.mp4")), timeout=120)
        if partial is None:
            proc.kill()
            pytest.fail(f"no partial video appeared: {proc.communicate()}")
        # The partial file is named after the process writing it: the child, or this one.
        writer = int(partial[0].name.split(".")[2])
        assert (writer != proc.pid) == via_child
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    assert "Traceback" not in stderr
    assert stderr.strip().splitlines()[-1] == (
        "mjpid render: stopped by SIGTERM; no video written (its partial file was removed)"
    )
    assert not Path(partial[0]).exists() and not out.exists()
    assert list(tmp_path.glob(".*partial*")) == []
