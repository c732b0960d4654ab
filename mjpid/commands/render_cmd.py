"""`mjpid render --task T --controller C [--backend B] [--seconds S] [--camera NAME]
[--width W --height H] [--fps F] [--seed S] [--model PATH] [--random-init]
[--gl egl|osmesa] --out PATH`: an off-screen video (.mp4 or .gif) of one rollout.

The GL backend is tried before rendering: EGL by default, OSMesa when EGL fails (said in
one line) or when asked. MuJoCo fixes its GL backend when first imported, so when this
process already has another one, the command runs again in a fresh Python
(`python -m mjpid.commands.render_cmd ...`) with the chosen backend in its environment.

--out is checked before anything is flown. SIGTERM and SIGHUP stop a render like Ctrl-C:
the partial video is removed (by the fresh process too: the signal is passed on to it)
and the command exits with 128 + the signal number and one line on stderr.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from mjpid.commands import add_flight_arguments
from mjpid.stopping import Stopped, stop_signals_raise
from mjpid.viz.gl import GL_BACKENDS

#: Set in the environment of the fresh process: its --gl was already tried; never re-run.
CHILD_ENV = "MJPID_RENDER_CHILD"
#: How long a fresh render process may take to clean up after being stopped, s.
CHILD_STOP_TIMEOUT_S = 30.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_flight_arguments(parser, "; all are drawn in the MuJoCo scene")
    parser.add_argument(
        "--seconds",
        type=float,
        default=10.0,
        help="simulated time to fly and show, s (default: %(default)s)",
    )
    parser.add_argument(
        "--camera",
        default="track",
        help="a camera of the model; the scene has overview, top, track (follows the "
        "vehicle) and chase; a vehicle flown in the arena has arena/overview, arena/top, "
        "its own cameras and track (default: %(default)s)",
    )
    parser.add_argument("--width", type=int, default=640, help="frame width, px (default: 640)")
    parser.add_argument("--height", type=int, default=480, help="frame height, px (default: 480)")
    parser.add_argument(
        "--fps",
        type=float,
        default=30.0,
        help="frames per video second; the video has round(seconds * fps / speed) frames "
        "(default: 30)",
    )
    parser.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="simulated seconds per video second (default: 1, real time; e.g. 4 for a time-lapse)",
    )
    parser.add_argument(
        "--gl",
        choices=GL_BACKENDS,
        help="OpenGL for off-screen rendering (default: EGL, falling back to OSMesa)",
    )
    parser.add_argument(
        "--out",
        required=True,
        metavar="PATH",
        help="the video to write: .mp4 (H.264) or .gif (GIFs are large: keep them small, "
        "e.g. --width 320 --height 240 --fps 10)",
    )


def run(args: argparse.Namespace) -> int:
    """Render; exit status 128 + signal number (with one line) when stopped by SIGTERM/SIGHUP."""
    try:
        with stop_signals_raise():
            return _render(args)
    except Stopped as exc:
        print(
            f"mjpid render: stopped by {exc}; no video written (its partial file was removed)",
            file=sys.stderr,
        )
        return exc.exit_code


def _render(args: argparse.Namespace) -> int:
    from mjpid import errors
    from mjpid.apps import render
    from mjpid.files import check_output_file
    from mjpid.viz import gl as viz_gl
    from mjpid.viz import video

    video.check_rollout_options(
        args.out,
        seconds=args.seconds,
        fps=args.fps,
        width=args.width,
        height=args.height,
        speed=args.speed,
    )
    check_output_file(args.out, "--out", suffixes=video.VIDEO_FORMATS)
    child = os.environ.get(CHILD_ENV) == "1"
    if child and args.gl:
        gl = args.gl  # tried by the parent process
    else:
        choice = viz_gl.choose_gl(args.gl)
        if choice.egl_error:
            print(f"EGL failed ({choice.egl_error}); rendering with OSMesa", flush=True)
        gl = choice.backend
    if not viz_gl.use_gl_in_process(gl):
        if child:
            raise errors.RenderError(f"cannot switch this process to MUJOCO_GL={gl}")
        return _run_in_fresh_process(args, gl)

    result = render.render_rollout(
        args.out,
        args.task,
        args.controller,
        backend=args.backend,
        seconds=args.seconds,
        fps=args.fps,
        width=args.width,
        height=args.height,
        camera=args.camera,
        seed=args.seed,
        model_path=args.model,
        random_init=args.random_init,
        speed=args.speed,
        scenario=args.scenario,
    )
    flown = (
        f"{result.flown_seconds:.2f} s"
        if result.termination == "time_limit"
        else f"ended by {result.termination} at {result.flown_seconds:.2f} s"
    )
    print(
        f"flew {result.controller} on '{result.task}' ({result.backend}): {flown}, "
        f"RMSE xyz {result.rmse_m:.3f} m"
    )
    print(
        f"wrote {result.path}: {result.frames} frames, {result.width}x{result.height}, "
        f"{result.fps:g} fps ({result.video_seconds:.2f} s), camera {result.camera}, "
        f"GL {result.gl}; rendered at {result.frames_per_wall_s:.1f} frames/s"
    )
    return 0


def _run_in_fresh_process(args: argparse.Namespace, gl: str) -> int:
    """Run this command again in a new Python with MUJOCO_GL=gl; its exit status."""
    import mjpid
    from mjpid.viz.gl import gl_environment

    argv = [
        *("--task", args.task, "--controller", args.controller, "--backend", args.backend),
        *("--seconds", repr(args.seconds), "--camera", args.camera),
        *("--width", str(args.width), "--height", str(args.height), "--fps", repr(args.fps)),
        *("--speed", repr(args.speed)),
        *("--seed", str(args.seed), "--scenario", args.scenario),
        *(("--model", str(args.model)) if args.model is not None else ()),
        *(("--random-init",) if args.random_init else ()),
        *("--gl", gl, "--out", str(args.out)),
    ]
    package_root = str(Path(mjpid.__file__).resolve().parent.parent)
    python_path = os.pathsep.join(p for p in (package_root, os.environ.get("PYTHONPATH")) if p)
    env = {**os.environ, **gl_environment(gl), CHILD_ENV: "1", "PYTHONPATH": python_path}
    sys.stdout.flush()
    sys.stderr.flush()
    proc = subprocess.Popen([sys.executable, "-m", "mjpid.commands.render_cmd", *argv], env=env)
    try:
        return proc.wait()
    except (Stopped, KeyboardInterrupt) as exc:
        # The child removes its partial file and says so itself; give it the chance.
        if isinstance(exc, Stopped):
            proc.send_signal(exc.signum)
        return _wait_or_kill(proc, Path(args.out))


def _wait_or_kill(proc: subprocess.Popen, out: Path) -> int:
    """The stopped child's exit status; killed (and its partial video removed) if it hangs."""
    from mjpid.viz.video import partial_path

    try:
        return proc.wait(timeout=CHILD_STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        partial_path(out, proc.pid).unlink(missing_ok=True)
        print(
            f"mjpid render: the render process did not stop within {CHILD_STOP_TIMEOUT_S:g} s; "
            "killed it and removed its partial video",
            file=sys.stderr,
        )
        return proc.returncode


def main(argv: Sequence[str] | None = None) -> int:
    """This command on its own, as `mjpid` runs it (one-line errors, exit status 2)."""
    from mjpid.commands import OneLineParser
    from mjpid.errors import MjpidError

    parser = OneLineParser(prog="mjpid render", description="off-screen video of a rollout")
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return int(run(args) or 0)
    except MjpidError as exc:
        print(f"mjpid render: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mjpid render: interrupted; no video written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
