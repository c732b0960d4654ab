"""Drawing one frame: `FrameRenderer` writes a pose into an MjData of the scene model,
renders it from a named camera with `mujoco.Renderer`, adds the reference path (green),
the trail (orange), the current reference point and the error to it as scene geoms, and
draws the status text (`TextOverlay`) into the image. Only poses are drawn, so the
analytic backends render exactly like MuJoCo."""

from __future__ import annotations

import functools
import itertools
from pathlib import Path

import numpy as np

from mjpid.errors import ConfigError, RenderError
from mjpid.paths import DEFAULT_SCENE
from mjpid.viz.gl import process_gl

# Colours (RGBA, 0..1) of what is drawn into the scene.
REFERENCE_RGBA = (0.2, 0.95, 0.4, 0.9)
TARGET_RGBA = (0.15, 1.0, 0.35, 1.0)
TRAIL_RGBA = (1.0, 0.45, 0.0, 1.0)
ERROR_RGBA = (1.0, 0.2, 0.2, 0.9)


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

        from mjpid.sim.scene import load_scene
        from mjpid.sim.vehicle import inspect_model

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


def rgb_255(rgba) -> tuple[int, int, int]:
    """An RGBA colour in 0..1 as 8-bit RGB."""
    return tuple(round(255 * c) for c in rgba[:3])
