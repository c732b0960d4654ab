"""Shared fixtures: the reference model, a writer for other quadrotor MJCFs, a clean
working directory, and skips (with the reason) for optional system libraries."""

from __future__ import annotations

import functools
import subprocess

import pytest

from mjpid.paths import DEFAULT_MODEL
from mjpid.sim.vehicle import load_model
from mjpid.viz import gl

from .mjcf_factory import write_quadrotor


@pytest.fixture(scope="session", autouse=True)
def _run_in_a_scratch_folder(tmp_path_factory):
    """Every test (and the subprocesses it starts) runs in a temporary working directory,
    so nothing lands in the checkout: MuJoCo writes MUJOCO_LOG.TXT into the working
    directory when a simulation warns, and relative output paths go there too."""
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp_path_factory.mktemp("cwd"))
        yield


@pytest.fixture
def cli(capsys):
    """`cli("eval", ...)`: the command line `mjpid ARGS` in this process, as
    `subprocess.run(..., capture_output=True, text=True)` reports it (returncode, stdout,
    stderr), without a fresh interpreter's seconds of imports. An exception the command
    lets out fails the test, so a pass also means no traceback. Tests of signals, kills and
    start-up keep real processes."""

    def run(*args) -> subprocess.CompletedProcess:
        from mjpid import cli as mjpid_cli

        capsys.readouterr()
        try:
            code = mjpid_cli.main([str(a) for a in args])
        except SystemExit as exc:  # argparse's own errors
            code = exc.code
        out, err = capsys.readouterr()
        return subprocess.CompletedProcess(["mjpid", *args], code, out, err)

    return run


@functools.cache
def _gl_problem(backend: str) -> str | None:
    """Why off-screen rendering with `backend` does not work here (None when it does)."""
    return gl.probe_gl(backend)


def _require_gl(backend: str) -> None:
    problem = _gl_problem(backend)
    if problem is not None:
        hint = f"; install it with: {gl.OSMESA_INSTALL}" if backend == "osmesa" else ""
        pytest.skip(f"{backend} off-screen rendering is not available ({problem}){hint}")


@pytest.fixture
def osmesa():
    """Skip the test, saying why and how to install it, where OSMesa (libosmesa6) is absent."""
    _require_gl("osmesa")


@pytest.fixture
def offscreen_gl():
    """Skip the test, saying why, where neither EGL nor OSMesa renders off screen."""
    if _gl_problem("egl") is not None:
        _require_gl("osmesa")


@pytest.fixture(scope="session")
def reference():
    """(MjModel, QuadrotorParams, ModelLayout) of the bundled quadrotor.xml."""
    return load_model(DEFAULT_MODEL)


@pytest.fixture(scope="session")
def heavy_model_path(tmp_path_factory):
    """A second quadrotor following the same conventions: heavier, longer arms, other b, d."""
    path = tmp_path_factory.mktemp("models") / "heavy.xml"
    write_quadrotor(
        path,
        mass=1.2,
        inertia=(0.012, 0.014, 0.022),
        arm=0.3,
        b=4.2e-5,
        d=9.0e-7,
        thrust_max=6.0,
    )
    return path
