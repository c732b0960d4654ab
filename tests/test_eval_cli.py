"""`mjpid eval`: the JSON keys docs/json.md lists, and one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from .docs_keys import documented_keys, missing_keys


def _mjpid(*args):
    return subprocess.run(
        [sys.executable, "-m", "mjpid.cli", *args], capture_output=True, text=True
    )


def test_eval_writes_the_documented_keys_and_a_plot(tmp_path):
    out, plot = tmp_path / "out.json", tmp_path / "track.png"
    proc = _mjpid(
        "eval",
        "--task",
        "hover",
        "--random-init",
        "--seconds",
        "3",
        "--json",
        str(out),
        "--plot",
        str(plot),
    )
    assert proc.returncode == 0, proc.stderr
    r = json.loads(out.read_text())
    assert missing_keys(r, documented_keys("eval")) == []
    assert set(r["rmse_m"]) == {"x", "y", "z", "xyz"}
    assert set(r["rmse_rad"]) == {"roll", "pitch", "yaw"}
    assert r["task"] == "hover" and r["controller"] == "pid" and r["backend"] == "mujoco"
    assert r["seconds"] == pytest.approx(3.0) and r["crashed"] is False
    assert plot.stat().st_size > 10_000
    assert "RMSE x / y / z" in proc.stdout


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (
            ("--task", "triangle"),
            "choose from: square, square_constant_speed, hover, step, circle, helix",
        ),
        (("--backend", "bullet"), "choose from: mujoco, eq1, rigid_body"),
        (
            ("--controller", "lqr"),
            "choose from: pid, pid_band, pid_dob, pid_dob4, pid_tilt, se3, indi, se3_l1, a2c16_return, "
            "converged_horizon_nominal, converged_horizon_nominal_guarded, converged_paper, "
            "converged_return, converged_return_ff, converged_return_ff2_guarded, "
            "converged_return_ff_scheduled, converged_return_ff_scheduled_guarded, "
            "converged_return_guarded, or a checkpoint path",
        ),
        (("--seconds", "-1"), "must be a finite positive number"),
        (("--seconds", "inf"), "must be a finite positive number"),
        (("--seconds", "nan"), "must be a finite positive number"),
        (("--seed", "-5"), "seed must be in [0, 4294967295], got -5"),
        (("--plot", "x.xyz"), "--plot must end in .png, .pdf or .svg, got '.xyz'"),
        (("--model", "missing.xml"), "not found"),
    ],
)
def test_bad_input_is_one_line_and_nonzero(args, needle):
    proc = _mjpid("eval", *args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
