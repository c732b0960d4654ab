"""Controller plug-ins: how a spec is read, the one-line errors, an installed package's
entry point, and the template entered end to end through the CLI alone."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mjpid import cli
from mjpid.apps.controllers import is_plugin_spec, make_controller
from mjpid.apps.matrix_plan import controller_label
from mjpid.errors import ConfigError
from mjpid.paths import DEFAULT_SCENE
from mjpid.sim.vehicle import load_model

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = "examples/my_controller.py:make"


@pytest.mark.parametrize(
    ("spec", "plugin"),
    [
        ("my_pkg.control:make", True),
        ("my_pkg:Factory.build", True),
        ("examples/my_controller.py:make", True),
        ("/abs/path/ctrl.py:make", True),
        ("gains:mjpid/configs/gains/best_fixed_pm50.json", False),  # reserved prefixes
        ("sb3:runs/ppo.zip", False),
        ("online:runs/a3c", False),
        ("sb3:make", False),  # even where the rest would read as a factory
        ("runs/a3c_paper_s0", False),  # a checkpoint folder
        ("pid", False),
        ("my_pkg.control:", False),
        ("my-pkg:make", False),  # not a module name
    ],
)
def test_which_specs_are_plugins(spec, plugin):
    assert is_plugin_spec(spec) is plugin


def test_labels_name_the_module_and_factory():
    assert controller_label("my_pkg.control:make") == "control:make"
    assert controller_label("examples/my_controller.py:make") == "my_controller:make"
    assert controller_label("gains:mjpid/configs/gains/best_fixed_pm50.json") == "best_fixed_pm50"


@pytest.fixture
def params():
    return load_model(DEFAULT_SCENE)[1]


def _module(tmp_path, monkeypatch, name: str, body: str) -> None:
    (tmp_path / f"{name}.py").write_text(body)
    monkeypatch.syspath_prepend(str(tmp_path))


def test_a_module_factory_builds_the_controller_it_returns(tmp_path, monkeypatch, params):
    _module(
        tmp_path,
        monkeypatch,
        "h24_ok_plugin",
        "from mjpid.control import CascadePID\n"
        "SEEN = []\n"
        "def make(params, dt):\n"
        "    SEEN.append((params.mass, dt))\n"
        "    return CascadePID(params, dt=dt, label='mine')\n",
    )
    ctrl = make_controller("h24_ok_plugin:make", params, 0.01)
    import h24_ok_plugin

    seen = h24_ok_plugin.SEEN
    assert seen == [(params.mass, 0.01)]  # called with (params, dt)
    assert ctrl.label == "mine"


@pytest.mark.parametrize(
    ("spec", "body", "needle"),
    [
        ("h24_nowhere.sub:make", None, "no module named 'h24_nowhere' (is it installed"),
        ("h24_p1:nothing", "def make(p, dt): pass\n", "h24_p1 has no 'nothing'"),
        ("h24_p2:VALUE", "VALUE = 3\n", "'VALUE' is not callable"),
        ("h24_p3:make", "def make(p, dt):\n    raise KeyError('mass')\n", "the factory raised KeyError: 'mass'"),
        ("h24_p4:make", "def make(p, dt):\n    return 42\n", "returned a int, which is not a Controller (no reset() method"),
        ("h24_p5:make", "class C:\n    def reset(self): pass\n    def act(self, o): pass\n"
         "def make(p, dt):\n    return C()\n", "not a Controller (no str 'name'"),
        ("h24_p6:make", "import nonexistent_dependency_h24\n", "no module named 'nonexistent_dependency_h24'"),
        ("h24_p7:make", "1/0\n", "importing h24_p7 raised ZeroDivisionError: division by zero"),
        ("tests/nowhere.py:make", None, "file not found: tests/nowhere.py"),
    ],
)  # fmt: skip
def test_every_plugin_error_is_one_line(spec, body, needle, tmp_path, monkeypatch, params, capsys):
    monkeypatch.chdir(REPO)
    if body is not None:
        _module(tmp_path, monkeypatch, spec.split(":")[0], body)
    with pytest.raises(ConfigError) as err:
        make_controller(spec, params, 0.01)
    assert needle in str(err.value) and "\n" not in str(err.value)
    assert str(err.value).startswith(f"controller plug-in '{spec}': ")
    # and through the CLI: exit 2, one line, before flying
    monkeypatch.setattr("mjpid.apps.evaluate.run_episode", lambda *a: pytest.fail("flew"))
    assert cli.main(["eval", "--controller", spec]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0]


def test_online_is_refused_for_a_plugin(params, monkeypatch):
    monkeypatch.chdir(REPO)
    with pytest.raises(ConfigError, match="--online applies to learned controllers"):
        make_controller(EXAMPLE, params, 0.01, online=True)


def _installed_package(tmp_path: Path) -> dict:
    """A package 'installed' as pip would leave it: a module and a dist-info folder whose
    entry_points.txt adds the name `h24_mine` to the group mjpid.controllers."""
    site = tmp_path / "site"
    (site / "h24_pkg").mkdir(parents=True)
    (site / "h24_pkg" / "__init__.py").write_text("")
    (site / "h24_pkg" / "ctrl.py").write_text(
        "import runpy\n"
        f"make = runpy.run_path({str(REPO / 'examples' / 'my_controller.py')!r})['make']\n"
    )
    info = site / "h24_pkg-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: h24-pkg\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[mjpid.controllers]\nh24_mine = h24_pkg.ctrl:make\n")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")])
    return env


def test_an_installed_package_adds_a_name_through_the_entry_point_group(tmp_path):
    env = _installed_package(tmp_path)

    def mjpid(*args):
        return subprocess.run(
            [sys.executable, "-m", "mjpid.cli", *args],
            capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path,
        )  # fmt: skip

    help_text = mjpid("eval", "--help").stdout
    assert "h24_mine" in help_text
    out = tmp_path / "m.json"
    proc = mjpid(
        "eval", "--task", "hover", "--controller", "h24_mine", "--seconds", "2", "--json", str(out)
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads(out.read_text())
    assert result["controller"] == "my_controller" and result["termination"] == "time_limit"
    # Not installed: the name is unknown, in one line
    plain = subprocess.run(
        [sys.executable, "-m", "mjpid.cli", "eval", "--controller", "h24_mine"],
        capture_output=True, text=True, timeout=300, cwd=tmp_path,
    )  # fmt: skip
    assert plain.returncode == 2 and "unknown controller 'h24_mine'" in plain.stderr


def test_the_template_is_short_and_flies_through_eval(tmp_path):
    assert len((REPO / "examples" / "my_controller.py").read_text().splitlines()) <= 40
    out = tmp_path / "e.json"
    proc = subprocess.run(
        [sys.executable, "-m", "mjpid.cli", "eval", "--task", "square", "--seconds", "12",
         "--controller", EXAMPLE, "--json", str(out)],
        capture_output=True, text=True, timeout=300, cwd=REPO,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    result = json.loads(out.read_text())
    # It tracks the square's first waypoints: a real controller, not a hover-only stub
    assert result["termination"] == "time_limit" and result["headline_cost_m"] < 0.1
