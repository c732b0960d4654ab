"""Off-screen videos of a rollout (`mjpid render`): the vehicle flying a task, its reference
path, the flown trail, and a status bar with the time and the tracking error.

How a video is made:

1. `fly()` flies one episode with `mjpid.metrics.run_episode` on any backend (mujoco, eq1,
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

OpenGL: MuJoCo (and PyOpenGL) choose their GL backend from MUJOCO_GL / PYOPENGL_PLATFORM
once, when first imported, so this module imports mujoco only inside functions.
`choose_gl()` tries EGL and OSMesa in short subprocesses; `use_gl_in_process()` says
whether this process can still render with the chosen one; if not, the caller renders in
a fresh process (as `mjpid render` does).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import itertools
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from mjpid.errors import ConfigError, MjpidError
from mjpid.io import writing
from mjpid.paths import DEFAULT_SCENE

GL_BACKENDS = ("egl", "osmesa")
OSMESA_INSTALL = "apt-get install libosmesa6 on Debian/Ubuntu"
VIDEO_FORMATS = (".mp4", ".gif")
#: GIF frame delays are whole 1/100 s and players stretch delays under 20 ms.
GIF_MAX_FPS = 50.0
MIN_SIZE = 16  # px

# Colours (RGBA, 0..1) of what is drawn into the scene.
REFERENCE_RGBA = (0.2, 0.95, 0.4, 0.9)
TARGET_RGBA = (0.15, 1.0, 0.35, 1.0)
TRAIL_RGBA = (1.0, 0.45, 0.0, 1.0)
ERROR_RGBA = (1.0, 0.2, 0.2, 0.9)


class RenderError(MjpidError):
    """Off-screen rendering is not possible (no working GL backend, renderer failure)."""


# --- OpenGL backend ---------------------------------------------------------------------

_PROBE = (
    "import mujoco\n"
    "r = mujoco.Renderer(mujoco.MjModel.from_xml_string('<mujoco/>'), 16, 16)\n"
    "try:\n"
    "    r.render()\n"
    "finally:\n"
    "    r.close()\n"
)


@dataclasses.dataclass(frozen=True)
class GLChoice:
    """The GL backend to render with, and why EGL was passed over (if it was)."""

    backend: str
    """Either "egl" or "osmesa"."""
    egl_error: str | None = None
    """Set when EGL was tried, failed, and OSMesa is the fallback: EGL's error, one line."""


def gl_environment(backend: str) -> dict[str, str]:
    """The environment variables that make MuJoCo and PyOpenGL use `backend`."""
    return {"MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}


def probe_gl(backend: str, timeout: float = 60.0) -> str | None:
    """Render one tiny image with `backend` in a fresh Python: None if that works, else why not.

    The answer is one line (the last line of the error output).
    """
    env = {**os.environ, **gl_environment(backend)}
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _PROBE],
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        return f"no image within {timeout:g} s"
    if proc.returncode == 0:
        return None
    lines = [line.strip() for line in proc.stderr.splitlines() if line.strip()]
    if lines:
        return lines[-1][:300]
    if proc.returncode < 0:
        return f"crashed with signal {-proc.returncode}"
    return f"exit status {proc.returncode}"


def choose_gl(requested: str | None = None) -> GLChoice:
    """The GL backend to render with, after trying it (`probe_gl`).

    requested: "egl" or "osmesa" to insist on one; None for EGL with a fallback to OSMesa
    (or OSMesa directly when the environment says MUJOCO_GL=osmesa).
    Raises RenderError (one line, naming both options) when nothing works.
    """
    if requested is not None and requested not in GL_BACKENDS:
        raise ConfigError(
            f"unknown GL backend '{requested}'; choose from: {', '.join(GL_BACKENDS)}"
        )
    if requested is None and os.environ.get("MUJOCO_GL", "").lower() == "osmesa":
        requested = "osmesa"
    if requested is not None:
        error = probe_gl(requested)
        if error is None:
            return GLChoice(requested)
        if requested == "osmesa":
            raise RenderError(
                f"OSMesa off-screen rendering failed ({error}); install OSMesa "
                f"({OSMESA_INSTALL}) or try --gl egl"
            )
        raise RenderError(f"EGL off-screen rendering failed ({error}); try --gl osmesa")
    egl_error = probe_gl("egl")
    if egl_error is None:
        return GLChoice("egl")
    osmesa_error = probe_gl("osmesa")
    if osmesa_error is None:
        return GLChoice("osmesa", egl_error=egl_error)
    raise RenderError(
        f"off-screen rendering failed with both --gl egl ({egl_error}) and --gl osmesa "
        f"({osmesa_error}); install OSMesa ({OSMESA_INSTALL}) or an EGL driver"
    )


def process_gl() -> str | None:
    """The GL backend MuJoCo renders with in this process; None before mujoco is imported.

    "unavailable" when mujoco was imported but its GL backend failed to load.
    """
    mujoco = sys.modules.get("mujoco")
    if mujoco is None:
        return None
    module = getattr(getattr(mujoco, "GLContext", None), "__module__", "")
    known = {"mujoco.egl": "egl", "mujoco.osmesa": "osmesa", "mujoco.glfw": "glfw"}
    return known.get(module, "unavailable")


def use_gl_in_process(backend: str) -> bool:
    """Make this process render with `backend` if it still can.

    True when MuJoCo already uses `backend`, or is not imported yet (the GL environment
    variables are then set here). False when it was imported with another backend: render
    in a fresh process with `gl_environment(backend)` instead.
    """
    current = process_gl()
    if current is not None:
        return current == backend
    if "OpenGL" in sys.modules and os.environ.get("PYOPENGL_PLATFORM") != backend:
        return False
    os.environ.update(gl_environment(backend))
    return True


# --- options and frame timing -----------------------------------------------------------


def check_video_options(path: str | Path, width: int, height: int, fps: float) -> Path:
    """Check an output path and frame size and rate; ConfigError (one line) if they do not fit.

    width, height: pixels (even for .mp4: H.264 with yuv420p halves the colour planes).
    fps: frames per second, > 0 (at most GIF_MAX_FPS for .gif).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_FORMATS:
        got = f"'{path.suffix}'" if path.suffix else "no extension"
        raise ConfigError(f"--out must end in .mp4 or .gif, got {got} ({path})")
    if width < MIN_SIZE or height < MIN_SIZE:
        raise ConfigError(
            f"frame size must be at least {MIN_SIZE}x{MIN_SIZE}, got {width}x{height}"
        )
    if suffix == ".mp4" and (width % 2 or height % 2):
        raise ConfigError(
            f"--width and --height must be even for .mp4 (H.264, yuv420p), got {width}x{height}"
        )
    if not (math.isfinite(fps) and fps > 0):
        raise ConfigError(f"--fps must be positive, got {fps:g}")
    if suffix == ".gif" and fps > GIF_MAX_FPS:
        raise ConfigError(
            f"--fps must be at most {GIF_MAX_FPS:g} for .gif (frame delays are whole 1/100 s), got {fps:g}"
        )
    return path


def check_rollout_options(
    path: str | Path, *, seconds: float, fps: float, width: int, height: int, speed: float = 1.0
) -> Path:
    """`check_video_options` plus the episode length: seconds > 0 and at least one frame."""
    if not (math.isfinite(seconds) and seconds > 0):
        raise ConfigError(f"--seconds must be positive, got {seconds:g}")
    path = check_video_options(path, width, height, fps)
    if not (math.isfinite(speed) and speed > 0):
        raise ConfigError(f"--speed must be positive, got {speed:g}")
    if round(seconds * fps / speed) < 1:
        raise ConfigError(
            f"{seconds:g} s at {fps:g} fps and speed {speed:g} is less than one frame"
        )
    return path


def check_frame_count(seconds: float, fps: float, speed: float, timestep: float) -> int:
    """The number of frames, or ConfigError (one line) when there would be more frames
    than physics steps (each frame would repeat an interpolated pose, at great cost).

    seconds: simulated time, s; timestep: the model's physics step, s.
    """
    frames = round(seconds * fps / speed)
    steps = round(seconds / timestep)
    if frames > steps:
        raise ConfigError(
            f"{frames} frames from {steps} physics steps ({seconds:g} s at {timestep:g} s per "
            f"step): at most one frame per physics step, i.e. --fps <= {speed / timestep:g} "
            f"at --speed {speed:g}"
        )
    return frames


def partial_path(path: str | Path, pid: int) -> Path:
    """Where process `pid` writes the video `path` before it is complete (hidden, same folder)."""
    path = Path(path)
    return path.with_name(f".{path.stem}.{pid}.partial{path.suffix.lower()}")


def frame_times(seconds: float, fps: float, speed: float = 1.0) -> np.ndarray:
    """Simulated time of each frame, s: k speed / fps for k = 0 .. round(seconds fps / speed) - 1.

    speed > 1 is a time-lapse: the video plays `speed` simulated seconds per second.
    """
    return np.arange(round(seconds * fps / speed)) * speed / fps


# --- the flight -------------------------------------------------------------------------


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
    model_path: str | Path = DEFAULT_SCENE,
    random_init: bool = False,
    scenario: str | None = None,
) -> Flight:
    """Fly `controller` on `task` for `seconds` s of simulated time; keep every pose."""
    from mjpid.controllers import make_controller
    from mjpid.metrics import episode_metrics, run_episode
    from mjpid.state import euler_to_quat
    from mjpid.tasks import load

    env = load(
        task,
        backend=backend,
        seed=seed,
        model_path=model_path,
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


def reference_path(
    reference, seconds: float, dt: float = 0.01, min_spacing: float = 0.02
) -> np.ndarray:
    """Points along `reference` over [0, seconds], at least `min_spacing` m apart, m, (n, 3).

    Sampled every `dt` s; a waypoint jump becomes one straight segment.
    """
    samples = [reference.position(t) for t in np.arange(0.0, seconds + 0.5 * dt, dt)]
    points = [samples[0]]
    for p in samples[1:]:
        if np.linalg.norm(p - points[-1]) >= min_spacing:
            points.append(p)
    if np.linalg.norm(samples[-1] - points[-1]) > 1e-9:
        points.append(samples[-1])
    return np.array(points)


# --- drawing ----------------------------------------------------------------------------


def camera_names(model) -> list[str]:
    """Names of the cameras of an MjModel, in model order."""
    import mujoco

    names = (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam))
    return [n for n in names if n]


@functools.lru_cache(maxsize=8)
def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)  # scalable with FreeType (Pillow >= 10.1)
    except TypeError:  # older Pillow: the fixed bitmap font
        return ImageFont.load_default()


class TextOverlay:
    """Text drawn into frames: a dark status bar on top and a colour legend at the bottom.

    Sizes follow the frame height (a bar of about height / 18 px).
    """

    def __init__(self, width: int, height: int):
        self.width, self.height = width, height
        self.bar = max(12, round(height / 18))
        self.pad = max(3, self.bar // 4)
        self.font = _font(max(9, round(self.bar * 0.72)))

    def draw(
        self,
        frame: np.ndarray,
        left: str,
        right: str = "",
        *,
        right_fill=(225, 225, 225),
        legend: tuple[tuple[str, tuple], ...] = (),
    ) -> np.ndarray:
        """Draw `left` and `right` (if it fits) in the top bar and `legend` (text, RGB)
        bottom left, into `frame` ((H, W, 3) uint8), and return it."""
        from PIL import Image, ImageDraw

        bar = self.bar
        top = Image.fromarray((frame[:bar] * 0.3).astype(np.uint8))
        draw = ImageDraw.Draw(top)
        y = self._baseline(draw, bar)
        draw.text((self.pad, y), left, font=self.font, fill=(255, 255, 255))
        if right:
            x = self.width - self.pad - draw.textlength(right, font=self.font)
            if x >= self.pad * 3 + draw.textlength(left, font=self.font):
                draw.text((x, y), right, font=self.font, fill=right_fill)
        frame[:bar] = np.asarray(top)
        if legend:
            strip = Image.fromarray(frame[-bar:])
            draw = ImageDraw.Draw(strip)
            x = self.pad
            for text, rgb in legend:
                draw.text(
                    (x, self._baseline(draw, bar)),
                    text,
                    font=self.font,
                    fill=rgb,
                    stroke_width=1,
                    stroke_fill=(0, 0, 0),
                )
                x += draw.textlength(text, font=self.font) + 3 * self.pad
            frame[-bar:] = np.asarray(strip)
        return frame

    def _baseline(self, draw, bar: int) -> float:
        _, top, _, bottom = draw.textbbox((0, 0), "Ag0", font=self.font)
        return (bar - (bottom - top)) / 2 - top


class FrameRenderer:
    """Renders the scene model at given vehicle poses, with a path, a trail and a target.

    width, height: frame size, px; camera: a camera name of the model (e.g. "track",
    which follows the vehicle). Uses this process's GL backend; call close() when done
    (OSMesa needs it).
    """

    def __init__(
        self,
        model_path: str | Path = DEFAULT_SCENE,
        width: int = 640,
        height: int = 480,
        camera: str = "track",
        *,
        max_decorations: int = 4000,
    ):
        import mujoco

        from mjpid.params import inspect_model, load_scene

        self.model = load_scene(model_path)
        _, layout = inspect_model(self.model, source=str(model_path))
        cameras = camera_names(self.model)
        if camera not in cameras:
            choices = ", ".join(cameras) if cameras else "none (the model has no cameras)"
            raise ConfigError(f"unknown camera '{camera}'; choose from: {choices}")
        vis = self.model.vis.global_
        if width > vis.offwidth or height > vis.offheight:
            raise ConfigError(
                f"{width}x{height} is larger than the model's off-screen buffer "
                f"{vis.offwidth}x{vis.offheight} (<visual><global offwidth offheight>)"
            )
        self.camera = camera
        self.width, self.height = width, height
        self._line_px = max(1.5, height / 160)
        self.data = mujoco.MjData(self.model)
        self._pose = self.data.qpos[layout.qpos_adr : layout.qpos_adr + 7]
        try:
            self.renderer = mujoco.Renderer(
                self.model, height, width, max_geom=self.model.ngeom + max_decorations
            )
        except Exception as exc:
            raise RenderError(
                f"cannot start off-screen rendering with MUJOCO_GL={process_gl()}: "
                f"{' '.join(str(exc).split())}"
            ) from None

    def render(
        self,
        position: np.ndarray,
        quaternion: np.ndarray,
        *,
        path: np.ndarray | None = None,
        trail: np.ndarray | None = None,
        target: np.ndarray | None = None,
    ) -> np.ndarray:
        """One frame, (height, width, 3) uint8, of the vehicle at `position` (m) and
        `quaternion` (w, x, y, z), with the polyline `path` (n, 3) m, the polyline `trail`
        (fading towards its start), and a `target` point joined to the vehicle."""
        import mujoco

        self._pose[:3] = position
        self._pose[3:] = quaternion
        mujoco.mj_forward(self.model, self.data)
        self.renderer.update_scene(self.data, camera=self.camera)
        scene = self.renderer.scene
        if path is not None:
            for a, b in itertools.pairwise(path):
                _add_segment(scene, a, b, REFERENCE_RGBA, line_px=self._line_px)
        if trail is not None and len(trail) > 1:
            n = len(trail) - 1
            for i, (a, b) in enumerate(itertools.pairwise(trail)):
                rgba = (*TRAIL_RGBA[:3], 0.15 + 0.85 * (i + 1) / n)
                _add_segment(scene, a, b, rgba, radius=0.012)
        if target is not None:
            _add_sphere(scene, target, 0.03, TARGET_RGBA)
            if np.linalg.norm(target - position) > 0.03:
                _add_segment(scene, position, target, ERROR_RGBA, line_px=self._line_px)
        return self.renderer.render()

    def close(self) -> None:
        """Free the GL context (explicitly: OSMesa's finaliser fails at interpreter exit)."""
        renderer = getattr(self, "renderer", None)
        if renderer is not None:
            renderer.close()
            self.renderer = None

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _add_segment(scene, a, b, rgba, *, radius: float = 0.0, line_px: float = 0.0) -> None:
    """Append a segment from a to b (m) to an MjvScene, if there is room: a capsule of
    `radius` m, or (radius 0) a flat line `line_px` pixels wide (much cheaper to draw)."""
    import mujoco

    if scene.ngeom >= scene.maxgeom or np.linalg.norm(b - a) < 1e-9:
        return
    kind = mujoco.mjtGeom.mjGEOM_CAPSULE if radius > 0 else mujoco.mjtGeom.mjGEOM_LINE
    geom = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(
        geom, kind, np.zeros(3), np.zeros(3), np.eye(3).ravel(), np.asarray(rgba, dtype=np.float32)
    )
    mujoco.mjv_connector(
        geom, kind, radius if radius > 0 else line_px, np.asarray(a, float), np.asarray(b, float)
    )
    geom.emission = 0.25
    scene.ngeom += 1


def _add_sphere(scene, center, radius: float, rgba) -> None:
    """Append a sphere at `center` (m) of `radius` m to an MjvScene (if there is room)."""
    import mujoco

    if scene.ngeom >= scene.maxgeom:
        return
    mujoco.mjv_initGeom(
        scene.geoms[scene.ngeom],
        mujoco.mjtGeom.mjGEOM_SPHERE,
        np.full(3, radius),
        np.asarray(center, float),
        np.eye(3).ravel(),
        np.asarray(rgba, dtype=np.float32),
    )
    scene.geoms[scene.ngeom].emission = 0.4
    scene.ngeom += 1


# --- writing ----------------------------------------------------------------------------


class VideoRecorder:
    """Writes RGB frames to an .mp4 (H.264, yuv420p) or a .gif, played at `fps` frames/s.

    Frames are (height, width, 3) uint8 arrays, added one by one with `add`. The video
    appears at `path` only when `close()` succeeds (it is written next to it under a
    temporary name first); as a context manager an exception discards it. GIF frames are
    held in memory until close() and their delays are rounded to 1/100 s.
    """

    def __init__(self, path: str | Path, fps: float, width: int, height: int):
        self.path = check_video_options(path, width, height, fps)
        self.fps, self.width, self.height = float(fps), int(width), int(height)
        self.frames = 0
        """Frames added so far."""
        self._tmp = partial_path(self.path, os.getpid())
        self._gif: list[np.ndarray] | None = None
        self._mp4 = None
        with writing(self.path):
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if self.path.suffix.lower() == ".gif":
                self._gif = []
            else:
                import imageio.v2 as imageio

                self._mp4 = imageio.get_writer(
                    self._tmp,
                    format="FFMPEG",
                    mode="I",
                    fps=self.fps,
                    codec="libx264",
                    pixelformat="yuv420p",
                    quality=6,  # libx264 CRF 20
                    macro_block_size=1,  # sizes are checked to be even; never rescale
                    ffmpeg_log_level="error",
                )

    def add(self, frame: np.ndarray) -> None:
        """Append one (height, width, 3) uint8 frame."""
        frame = np.asarray(frame)
        if frame.shape != (self.height, self.width, 3) or frame.dtype != np.uint8:
            raise ValueError(
                f"frame must be ({self.height}, {self.width}, 3) uint8, got {frame.shape} {frame.dtype}"
            )
        if self._gif is not None:
            self._gif.append(frame.copy())
        else:
            with writing(self.path):
                self._mp4.append_data(frame)
        self.frames += 1

    def close(self) -> Path:
        """Finish the file and move it to `path`; returns `path` (`OutputError` if it cannot)."""
        try:
            with writing(self.path):
                if self._gif is not None:
                    import imageio.v3 as iio

                    iio.imwrite(
                        self._tmp,
                        np.stack(self._gif),
                        extension=".gif",
                        duration=1000.0 / self.fps,  # ms per frame
                        loop=0,
                    )
                    self._gif = None
                elif self._mp4 is not None:
                    self._mp4.close()
                    self._mp4 = None
                os.replace(self._tmp, self.path)
        except BaseException:
            self.discard()
            raise
        return self.path

    def discard(self) -> None:
        """Stop writing and delete the partial file."""
        if self._mp4 is not None:
            with contextlib.suppress(Exception):  # already failing: keep the first error
                self._mp4.close()
            self._mp4 = None
        self._gif = None
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> VideoRecorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.discard()


# --- the whole thing --------------------------------------------------------------------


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
    model_path: str | Path = DEFAULT_SCENE,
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
    the vehicle). trail_seconds: length of the flown trail, s. speed: simulated seconds
    per video second (1: real time; 4: a 4x time-lapse with round(seconds fps / 4) frames).
    Renders with this process's GL backend (see `choose_gl` and `use_gl_in_process`).
    Refuses (ConfigError) more frames than the flight has physics steps, before flying.
    """
    path = check_rollout_options(
        out, seconds=seconds, fps=fps, width=width, height=height, speed=speed
    )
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
            ("reference", _rgb(REFERENCE_RGBA)),
            ("flown", _rgb(TRAIL_RGBA)),
            ("error", _rgb(ERROR_RGBA)),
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


def _rgb(rgba) -> tuple[int, int, int]:
    return tuple(round(255 * c) for c in rgba[:3])
