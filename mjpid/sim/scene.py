"""The scene a vehicle flies in: an MJCF that is a scene already (models/scene.xml) is used
as it is; a vehicle alone is attached into the arena (models/arena.xml: floor, light,
cameras) with `mujoco.MjSpec`, and given a tracking camera (`scene_spec`, `load_scene`).
Failures are one-line `ModelError`s."""

from __future__ import annotations

from pathlib import Path

import mujoco

from mjpid.errors import ModelError
from mjpid.sim.vehicle import inspect_model, load_mjcf


def _read_spec(path: Path) -> mujoco.MjSpec:
    if not path.is_file():
        raise ModelError(f"model file not found: {path}")
    try:
        return mujoco.MjSpec.from_file(str(path))
    except ValueError as exc:
        first = " ".join(str(exc).split())
        raise ModelError(f"cannot read model {path}: {first}") from None


def _copy_fields(src, dst) -> None:
    for key in dir(src):
        if not key.startswith("_"):
            setattr(dst, key, getattr(src, key))


def scene_spec(path: str | Path) -> mujoco.MjSpec:
    """The `mujoco.MjSpec` of the scene that flies the model at `path`.

    A file whose worldbody already holds more than the vehicle (geoms or lights, like
    models/scene.xml) is the scene itself. A vehicle alone (its worldbody holds only
    bodies) is put into the arena (models/arena.xml: floor, light, cameras): the arena is
    attached to the vehicle's spec, so the vehicle keeps its names, options, keyframes
    and numerics, and the arena's elements are named "arena/..." ("arena/overview",
    "arena/top"). A vehicle without a camera named "track" gets one that follows it.
    """
    from mjpid.paths import ARENA

    path = Path(path)
    spec = _read_spec(path)
    world = spec.worldbody
    if world.geoms or world.lights:
        return spec
    # The vehicle alone must be flyable; inspect it before building anything around it.
    params, layout = inspect_model(load_mjcf(path), source=str(path))
    arena = _read_spec(ARENA)
    spec.attach(arena, prefix="arena/", frame=world.add_frame())
    # attach keeps the parent's visual and statistic; the arena's are the scene's look.
    for part in ("headlight", "rgba", "global_", "quality", "map", "scale"):
        _copy_fields(getattr(arena.visual, part), getattr(spec.visual, part))
    _copy_fields(arena.stat, spec.stat)
    if not any(c.name == "track" for c in spec.cameras):
        # As the reference vehicle's: behind-left and above, distance in proportion to size.
        size = min(max(params.arm_length / 0.23, 0.2), 5.0)
        camera = spec.body(layout.body_name).add_camera()
        camera.name = "track"
        camera.mode = mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM
        camera.pos = [-1.2 * size, -1.2 * size, 0.9 * size]
        camera.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
        camera.alt.xyaxes = [0.707, -0.707, 0, 0.35, 0.35, 0.87]
    return spec


def load_scene(path: str | Path) -> mujoco.MjModel:
    """Compile the scene that flies the model at `path` (`scene_spec`), as a `ModelError`
    on failure."""
    spec = scene_spec(path)
    try:
        return spec.compile()
    except ValueError as exc:
        first = " ".join(str(exc).split())
        raise ModelError(f"cannot compile the scene around {path}: {first}") from None
