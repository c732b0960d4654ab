"""A fresh install works: the wheel carries its models, `python -m mjpid` is the CLI, and
an installed (non-editable) copy flies an episode from an unrelated working directory."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import mjpid
from mjpid.paths import DEFAULT_MODEL, DEFAULT_SCENE, MODELS_DIR

REPO = Path(__file__).resolve().parents[1]


def _run(*argv, cwd, env=None, timeout=300):
    return subprocess.run(
        argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout, check=False
    )


@pytest.fixture(scope="module")
def installed_wheel(tmp_path_factory):
    """(wheel path, a folder the wheel was installed into with `pip --target`)."""
    if not (REPO / "pyproject.toml").is_file():
        pytest.skip("not running from a source checkout")
    # Build from a copy of the sources: a build writes build/ and *.egg-info beside them.
    source = tmp_path_factory.mktemp("src") / "mjpid"
    ignore = shutil.ignore_patterns(
        ".git", ".venv", "build", "*.egg-info", "__pycache__", "out", "runs"
    )
    shutil.copytree(REPO, source, symlinks=True, ignore=ignore)
    dist = tmp_path_factory.mktemp("dist")
    proc = _run(
        sys.executable,
        *("-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation"),
        *("--wheel-dir", str(dist), str(source)),
        cwd=dist,
    )
    assert proc.returncode == 0, proc.stderr
    (wheel,) = dist.glob("mjpid-*.whl")
    target = tmp_path_factory.mktemp("site")
    proc = _run(
        sys.executable,
        *("-m", "pip", "install", "--quiet", "--no-deps", "--target", str(target), str(wheel)),
        cwd=dist,
    )
    assert proc.returncode == 0, proc.stderr
    return wheel, target


def test_the_wheel_holds_every_bundled_model_file(installed_wheel):
    wheel, _ = installed_wheel
    names = set(zipfile.ZipFile(wheel).namelist())
    bundled = [p.relative_to(MODELS_DIR.parent.parent).as_posix() for p in MODELS_DIR.iterdir()]
    assert "mjpid/models/quadrotor.xml" in bundled and "mjpid/models/scene.xml" in bundled
    assert set(bundled) <= names
    package = MODELS_DIR.parent
    configs = [
        p.relative_to(package.parent).as_posix() for p in (package / "configs").rglob("*.json")
    ]
    assert "mjpid/configs/gains/best_fixed_pm50.json" in configs  # the gains: baselines
    assert set(configs) <= names
    assert "mjpid/__main__.py" in names
    shipped = [f"mjpid/checkpoints/{p.name}" for p in (package / "checkpoints").glob("*.pt")]
    assert shipped and set(shipped) <= names  # the learned controllers flown by name


def test_an_installed_copy_validates_and_flies_from_another_directory(installed_wheel, tmp_path):
    _, target = installed_wheel
    # Only the installed copy is importable as mjpid: the dependencies come from this
    # interpreter, the package from the wheel (PYTHONPATH precedes the editable finder).
    env = {**os.environ, "PYTHONPATH": str(target)}
    where = _run(sys.executable, "-c", "import mjpid; print(mjpid.__file__)", cwd=tmp_path, env=env)
    assert Path(where.stdout.strip()).is_relative_to(target), where.stdout + where.stderr

    proc = _run(
        sys.executable, "-m", "mjpid", "validate", "--skip-closed-loop", cwd=tmp_path, env=env
    )
    assert proc.returncode == 0, proc.stderr
    assert str(target) in proc.stdout  # it read the installed model, not the checkout's

    out = tmp_path / "eval.json"
    proc = _run(
        sys.executable,
        *("-m", "mjpid", "eval", "--task", "square", "--controller", "pid"),
        *("--seconds", "2", "--json", str(out)),
        cwd=tmp_path,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads(out.read_text())
    assert result["seconds"] == pytest.approx(2.0) and result["termination"] == "time_limit"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["eval.json"]


def test_python_dash_m_mjpid_is_the_cli(tmp_path):
    proc = _run(sys.executable, "-m", "mjpid", "--help", cwd=tmp_path)
    assert proc.returncode == 0
    for command in ("validate", "eval", "train", "render", "report", "bench"):
        assert command in proc.stdout
    bad = _run(sys.executable, "-m", "mjpid", "eval", "--task", "nope", cwd=tmp_path)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1


def test_the_version_is_stated_once():
    assert "version =" not in (REPO / "pyproject.toml").read_text().split("[tool")[0]
    from importlib.metadata import version

    assert version("mjpid") == mjpid.__version__


def test_the_checkout_models_folder_is_the_packaged_one():
    assert DEFAULT_MODEL.parent == MODELS_DIR and DEFAULT_SCENE.parent == MODELS_DIR
    link = REPO / "models"
    if link.exists():
        assert link.resolve() == MODELS_DIR.resolve()
