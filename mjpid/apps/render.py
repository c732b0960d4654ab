"""Off-screen videos of a rollout (`mjpid render`): the vehicle flying a task, its reference
path, the flown trail, and a status bar with the time and the tracking error.

How a video is made:

1. `fly()` flies one episode with `mjpid.eval.rollout.run_episode` on any backend (mujoco, eq1,
   rigid_body) and keeps the vehicle pose at every control step (100 Hz) and at the end.
2. Frame k shows simulated time t_k = k / fps, k = 0 .. round(seconds * fps) - 1
   (`frame_times`); the pose at t_k is interpolated between control steps (position
   linearly, attitude by normalised quaternion lerp), so any fps gives evenly timed frames.
   The video plays at the same fps, i.e. in real time.
3. `FrameRenderer` writes the pose into an MjData of the scene model (qpos, then
   mj_forward), renders it from a named camera with `mujoco.Renderer`, adds the reference
   path (green), the trail of the last seconds (orange), the current reference point and
   the error to it as scene geoms, and draws the status text into the image.
4. `VideoRecorder` writes the frames to .mp4 (H.264, yuv420p) or .gif.

Only poses are drawn, so the analytic backends render exactly like MuJoCo (the propellers
do not spin in either).

The pieces live in `mjpid.viz`: `gl` (the GL backend), `frames` (drawing), `video`
(writing); this module flies the episode and puts them together.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from mjpid.viz.frames import (
    ERROR_RGBA,
    REFERENCE_RGBA,
    TRAIL_RGBA,
    FrameRenderer,
    TextOverlay,
    reference_path,
    rgb_255,
)
from mjpid.viz.gl import process_gl
from mjpid.viz.video import (
    VideoRecorder,
    check_frame_count,
    check_rollout_options,
    frame_times,
)


@dataclasses.dataclass(eq=False)
class Flight:
    """One flown episode, kept for drawing. World frame, SI units; K = control steps + 1."""

    time: np.ndarray
    """Time of each pose, s, shape=(K,): every control step, then the end of the episode."""
    position: np.ndarray
    """Vehicle position, m, shape=(K, 3)."""
    quaternion: np.ndarray
    """Attitude body -> world (w, x, y, z), shape=(K, 4)."""
    reference: object
    """The task's reference (`mjpid.tasks.references.Reference`): position(t), m."""
    termination: str
    """"time_limit" or why the episode ended early ("crash", "attitude_limit", ...)."""
    controller: str
    """The controller's label."""
    rmse_m: float
    """Tracking RMSE of the 3-D distance over the episode, m (as `mjpid eval` reports)."""

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Position (m, shape=(3,)) and unit quaternion (shape=(4,)) at time t, s.

        Interpolated between control steps; the last pose after the episode ended.
        """
        times = self.time
        if t >= times[-1] or len(times) == 1:
            return self.position[-1].copy(), self.quaternion[-1].copy()
        i = max(int(np.searchsorted(times, t, side="right")) - 1, 0)
        a = (t - times[i]) / (times[i + 1] - times[i])
        position = (1.0 - a) * self.position[i] + a * self.position[i + 1]
        q0, q1 = self.quaternion[i], self.quaternion[i + 1]
        if np.dot(q0, q1) < 0.0:  # q and -q are the same attitude: take the short way
            q1 = -q1
        q = (1.0 - a) * q0 + a * q1
        return position, q / np.linalg.norm(q)

    def trail(self, t: float, seconds: float, spacing: float = 0.04) -> np.ndarray:
        """Flown positions over (t - seconds, t], about `spacing` s apart, ending at t, m, (n, 3)."""
        t = min(t, self.time[-1])  # after an early end the trail stays where it stopped
        dt = self.time[1] - self.time[0] if len(self.time) > 1 else 1.0
        stride = max(1, round(spacing / dt))
        i0 = int(np.searchsorted(self.time, t - seconds, side="right"))
        i1 = int(np.searchsorted(self.time, t, side="right"))
        points = self.position[i0:i1:stride]
        return np.vstack([points, self.pose(t)[0]])


def fly(
    task: str = "square",
    controller: str = "pid",
    *,
    backend: str = "mujoco",
    seconds: float = 10.0,
    seed: int | None = 0,
    model_path: str | Path | None = None,
    random_init: bool = False,
    scenario: str | None = None,
) -> Flight:
    """Fly `controller` on `task` for `seconds` s of simulated time; keep every pose.
    model_path: default the vehicle a checkpoint was trained on, else the bundled scene."""
    from mjpid.apps.controllers import make_controller, vehicle_for
    from mjpid.eval.metrics import episode_metrics
    from mjpid.eval.rollout import run_episode
    from mjpid.sim.state import euler_to_quat
    from mjpid.tasks import load

    env = load(
        task,
        backend=backend,
        seed=seed,
        model_path=vehicle_for(controller, model_path),
        time_limit=seconds,
        random_init=random_init,
        scenario=scenario,
    )
    ctrl = make_controller(controller, env.physics.params, env.control_timestep(), seed=seed)
    episode = run_episode(env, ctrl)
    traj = episode.trajectory
    final = env.physics.kinematics()  # the state after the last step
    metrics = episode_metrics(episode, env.task.reference, env.physics.params.hover_thrust)
    return Flight(
        time=np.append(traj.time, env.physics.time()),
        position=np.vstack([traj.position, final.position]),
        quaternion=np.vstack([euler_to_quat(traj.euler), final.quaternion]),
        reference=env.task.reference,
        termination=episode.termination,
        controller=getattr(ctrl, "label", ctrl.name),
        rmse_m=metrics["rmse_m"]["xyz"],
    )


@dataclasses.dataclass(frozen=True)
class RenderResult:
    """What `render_rollout` wrote and how the flight went."""

    path: Path
    frames: int
    width: int
    height: int
    fps: float
    camera: str
    gl: str
    """The GL backend that rendered the frames ("egl", "osmesa")."""
    task: str
    controller: str
    backend: str
    termination: str
    flown_seconds: float
    """Simulated time actually flown, s (less than the video when it ended early)."""
    rmse_m: float
    """Tracking RMSE of the 3-D distance over the flight, m."""
    render_wall_s: float
    """Wall time spent drawing and encoding the frames, s."""

    @property
    def video_seconds(self) -> float:
        return self.frames / self.fps

    @property
    def frames_per_wall_s(self) -> float:
        return self.frames / self.render_wall_s if self.render_wall_s > 0 else math.inf


def render_rollout(
    out: str | Path,
    task: str = "square",
    controller: str = "pid",
    *,
    backend: str = "mujoco",
    seconds: float = 10.0,
    fps: float = 30.0,
    width: int = 640,
    height: int = 480,
    camera: str = "track",
    seed: int | None = 0,
    model_path: str | Path | None = None,
    random_init: bool = False,
    trail_seconds: float = 3.0,
    speed: float = 1.0,
    scenario: str | None = None,
) -> RenderResult:
    """Fly `controller` on `task` and write a video of it to `out` (.mp4 or .gif).

    seconds: simulated time to fly and show, s. fps: frames per simulated second, also
    the playback rate (the video runs in real time); the video has round(seconds * fps)
    frames, frame k at t = k / fps (after an early end, the last pose is held).
    width, height: frame size, px. camera: a camera name of the model ("track" follows
    the vehicle); model_path as for `fly`. trail_seconds: length of the flown trail, s. speed: simulated seconds
    per video second (1: real time; 4: a 4x time-lapse with round(seconds fps / 4) frames).
    Renders with this process's GL backend (see `choose_gl` and `use_gl_in_process`).
    Refuses (ConfigError) more frames than the flight has physics steps, before flying.
    """
    from mjpid.apps.controllers import vehicle_for

    path = check_rollout_options(
        out, seconds=seconds, fps=fps, width=width, height=height, speed=speed
    )
    model_path = vehicle_for(controller, model_path)  # the scene drawn is the one flown
    with FrameRenderer(model_path, width, height, camera) as drawer:
        check_frame_count(seconds, fps, speed, float(drawer.model.opt.timestep))
        flight = fly(
            task,
            controller,
            backend=backend,
            seconds=seconds,
            seed=seed,
            model_path=model_path,
            random_init=random_init,
            scenario=scenario,
        )
        path_points = reference_path(flight.reference, seconds)
        overlay = TextOverlay(width, height)
        labels = (
            f"{task} | {flight.controller} | {backend}"
            + (f" | {scenario}" if scenario not in (None, "nominal") else "")
            + (f" | x{speed:g}" if speed != 1 else "")
        )
        legend = (
            ("reference", rgb_255(REFERENCE_RGBA)),
            ("flown", rgb_255(TRAIL_RGBA)),
            ("error", rgb_255(ERROR_RGBA)),
        )
        end = flight.time[-1]
        t0 = time.perf_counter()
        with VideoRecorder(path, fps, width, height) as video:
            for t in frame_times(seconds, fps, speed):
                position, quaternion = flight.pose(t)
                target = flight.reference.position(min(t, end))
                frame = drawer.render(
                    position,
                    quaternion,
                    path=path_points,
                    trail=flight.trail(t, trail_seconds),
                    target=target,
                )
                error = float(np.linalg.norm(target - position))
                status = f"t {t:5.2f} s   error {error:.3f} m"
                if flight.termination != "time_limit" and t >= end:
                    overlay.draw(
                        frame,
                        status,
                        f"{flight.termination} at {end:.2f} s",
                        right_fill=(255, 90, 90),
                        legend=legend,
                    )
                else:
                    overlay.draw(frame, status, labels, legend=legend)
                video.add(frame)
        wall = time.perf_counter() - t0
    return RenderResult(
        path=path,
        frames=video.frames,
        width=width,
        height=height,
        fps=float(fps),
        camera=camera,
        gl=process_gl() or "none",
        task=task,
        controller=flight.controller,
        backend=backend,
        termination=flight.termination,
        flown_seconds=float(end),
        rmse_m=flight.rmse_m,
        render_wall_s=wall,
    )
