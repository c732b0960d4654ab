"""`mjpid render`: video files and frame counts, frame content, GL backends, one-line errors."""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys

import imageio.v3 as iio
import numpy as np
import pytest

from mjpid import errors
from mjpid.apps import render
from mjpid.commands import render_cmd
from mjpid.viz import gl, video

# 2 s at 10 fps, 160x120: 20 small frames.
SMALL = ("--seconds", "2", "--fps", "10", "--width", "160", "--height", "120")

# `mjpid ...` in a fresh interpreter.
_CLI = "import sys; from mjpid import cli; sys.exit(cli.main(sys.argv[1:]))"


def _mjpid(*args, env=None):
    return subprocess.run(
        [sys.executable, "-c", _CLI, *args],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
    )


def _args(*argv) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    render_cmd.add_arguments(parser)
    return parser.parse_args(argv)


def _frames(path) -> np.ndarray:
    plugin = "FFMPEG" if str(path).endswith(".mp4") else None
    return iio.imread(path, index=None, plugin=plugin)[..., :3].astype(float)


def _assert_moving_video(frames: np.ndarray, count: int) -> None:
    assert frames.shape == (count, 120, 160, 3)
    assert frames.std(axis=0).mean() > 2.0  # pixels change over time
    assert np.abs(frames[0] - frames[-1]).mean() > 3.0
    for frame in (frames[0], frames[-1]):  # not blank: the scene has contrast
        assert frame.std() > 20.0


@pytest.mark.parametrize("ext", [".mp4", ".gif"])
def test_render_writes_one_frame_every_1_over_fps_seconds(tmp_path, capfd, ext, offscreen_gl):
    out = tmp_path / f"step{ext}"
    assert render_cmd.run(_args("--task", "step", *SMALL, "--out", str(out))) == 0
    _assert_moving_video(_frames(out), 20)
    stdout = capfd.readouterr().out
    assert f"wrote {out}: 20 frames, 160x120" in stdout
    assert re.search(r"GL (egl|osmesa)", stdout)
    assert not list(tmp_path.glob(".*partial*"))  # no temporary file left behind


def test_frame_count_is_rounded_seconds_times_fps():
    assert len(video.frame_times(2.0, 10.0)) == 20
    assert len(video.frame_times(1.05, 30.0)) == round(1.05 * 30.0)
    assert len(video.frame_times(0.5, 25.0)) == 12  # round(12.5), half to even
    np.testing.assert_allclose(video.frame_times(1.0, 4.0), [0.0, 0.25, 0.5, 0.75])
    # A 4x time-lapse: a quarter of the frames, four times as far apart.
    np.testing.assert_allclose(video.frame_times(4.0, 4.0, speed=4.0), [0.0, 1.0, 2.0, 3.0])
    assert len(video.frame_times(100.0, 10.0, speed=5.0)) == 200


def test_analytic_backend_is_drawn_in_the_scene(tmp_path, offscreen_gl):
    out = tmp_path / "rigid.mp4"
    result = render.render_rollout(
        out, "circle", backend="rigid_body", seconds=1.25, fps=12, width=64, height=48
    )
    assert result.frames == 15 and result.termination == "time_limit"
    frames = iio.imread(out, index=None, plugin="FFMPEG")
    assert frames.shape == (15, 48, 64, 3) and frames.std() > 20.0


def test_pose_is_interpolated_between_control_steps():
    flight = render.fly("circle", seconds=0.5)
    assert len(flight.time) == 51  # 50 control steps and the end
    p0, _ = flight.pose(0.2)
    p1, _ = flight.pose(0.21)
    mid, q = flight.pose(0.205)
    np.testing.assert_allclose(mid, (p0 + p1) / 2, atol=1e-12)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    np.testing.assert_array_equal(flight.pose(9.0)[0], flight.position[-1])


def test_osmesa_on_request_and_in_a_fresh_process(tmp_path, capfd, osmesa):
    # This process's MuJoCo already uses EGL, so --gl osmesa re-runs in a new Python.
    out = tmp_path / "osmesa.gif"
    args = _args("--task", "circle", *SMALL, "--gl", "osmesa", "--out", str(out))
    assert render_cmd.run(args) == 0
    assert "GL osmesa" in capfd.readouterr().out
    _assert_moving_video(_frames(out), 20)


def test_egl_failure_falls_back_to_osmesa_and_says_so(tmp_path, osmesa):
    out = tmp_path / "fallback.mp4"
    # An EGL device that does not exist makes EGL fail.
    proc = _mjpid(
        "render",
        "--task",
        "circle",
        *SMALL,
        "--out",
        str(out),
        env={"MUJOCO_GL": "egl", "MUJOCO_EGL_DEVICE_ID": "99"},
    )
    assert proc.returncode == 0, proc.stderr
    first = proc.stdout.splitlines()[0]
    assert first.startswith("EGL failed (") and first.endswith("rendering with OSMesa")
    assert "GL osmesa" in proc.stdout
    assert _frames(out).shape[0] == 20


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("--camera", "nope"), "unknown camera 'nope'; choose from: overview, top, track, chase"),
        (("--width", "161"), "must be even for .mp4"),
        (("--out", "video.avi"), "--out must end in .mp4 or .gif"),
        (("--seconds", "0"), "--seconds must be positive"),
    ],
)
def test_bad_input_is_one_line_and_exit_status_2(tmp_path, args, needle):
    out = ("--out", str(tmp_path / "v.mp4"))
    proc = _mjpid("render", *SMALL, *out, *args, "--task", "hover")
    assert proc.returncode == 2
    assert needle in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert proc.stderr.startswith("mjpid render: error: ")
    assert not list(tmp_path.iterdir())


def test_nothing_works_gives_one_line_naming_both_options(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    monkeypatch.setattr(gl, "probe_gl", lambda backend, timeout=60.0: f"no {backend}")
    with pytest.raises(errors.RenderError) as err:
        gl.choose_gl(None)
    message = str(err.value)
    assert "\n" not in message
    for needle in ("--gl egl (no egl)", "--gl osmesa (no osmesa)", "apt-get install libosmesa6"):
        assert needle in message


@pytest.mark.slow  # a render long enough to stop: > 10 s
def test_sigterm_stops_a_render_in_one_line_and_leaves_no_file(tmp_path, offscreen_gl):
    import signal
    import time

    out = tmp_path / "v.mp4"
    proc = subprocess.Popen(
        [sys.executable, "-c", _CLI, "render", "--task", "square", "--seconds", "60",
         "--fps", "30", "--width", "160", "--height", "120", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 300
        while not any(tmp_path.glob(".v.*.partial.mp4")) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert any(tmp_path.glob(".v.*.partial.mp4")), "no partial video appeared"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 143, err
    assert "Traceback" not in err and "mjpid render: stopped by SIGTERM; no video written" in err
    assert list(tmp_path.iterdir()) == []  # neither the video nor its partial file
