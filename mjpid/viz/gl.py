"""Choosing an OpenGL backend for off-screen rendering (EGL or OSMesa).

MuJoCo (and PyOpenGL) choose their GL backend from MUJOCO_GL / PYOPENGL_PLATFORM
once, when first imported, so this module imports mujoco only inside functions.
`choose_gl()` tries EGL and OSMesa in short subprocesses; `use_gl_in_process()` says
whether this process can still render with the chosen one; if not, the caller renders in
a fresh process (as `mjpid render` does).
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys

from mjpid.errors import ConfigError, RenderError

GL_BACKENDS = ("egl", "osmesa")
OSMESA_INSTALL = "apt-get install libosmesa6 on Debian/Ubuntu"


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
