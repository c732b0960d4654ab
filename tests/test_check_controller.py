"""`check_controller` and `mjpid check-controller`: the template passes; each broken
controller (tests/broken_controllers.py) is caught by the check it breaks, in one line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from mjpid.apps.check import check_controller

from . import broken_controllers as bc

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = "examples/my_controller.py:make"
SECONDS = 3.0  # long enough for the hover tail (2 s), short for the tests


def _verdicts(checks) -> dict:
    return {c.name: c.ok for c in checks}


def test_the_template_and_the_static_pid_pass_every_check(monkeypatch):
    monkeypatch.chdir(REPO)
    for spec in (EXAMPLE, "pid"):
        checks = check_controller(spec, seconds=SECONDS)
        assert _verdicts(checks) == {
            "outputs": True, "hover": True, "deterministic": True, "reset": True
        }, [c.line() for c in checks]  # fmt: skip


@pytest.mark.parametrize(
    ("factory", "failed", "needle"),
    [
        (bc.NaNThrust, "outputs", "ControlOutput.thrusts is not finite"),
        (bc.OverLimit, "outputs", "thrust"),
        (bc.WrongShape, "outputs", "ControlOutput.gains has shape (3, 3), expected (4, 3)"),
        (bc.Raises, "outputs", "act() raised ZeroDivisionError: my bug at step 9"),
        (bc.NotAnOutput, "outputs", "act() returned a dict, not a ControlOutput"),
        (bc.Falls, "hover", "ended early (crash)"),
        (bc.Offset, "hover", "m from the hover point"),
        (bc.Noisy, "deterministic", "two fresh controllers flew one episode differently"),
        (bc.KeepsState, "reset", "after another episode and reset() it flew differently"),
    ],
)
def test_each_broken_controller_fails_its_check_in_one_line(factory, failed, needle):
    checks = check_controller(factory, seconds=SECONDS)
    bad = [c for c in checks if c.ok is False]
    assert [c.name for c in bad] == [failed], [c.line() for c in checks]
    line = bad[0].line()
    assert needle in line and "\n" not in line, line
    assert line.startswith(f"FAIL  {failed}: ")
    # the checks after a failed one they depend on are skipped, not passed
    after = {"outputs": 3, "hover": 0, "deterministic": 1, "reset": 0}[failed]
    names = [c.name for c in checks]
    skipped = [c for c in checks[names.index(failed) + 1 :] if c.ok is None]
    assert len(skipped) == after


def test_over_limit_names_the_rotor_and_its_limits():
    line = next(c for c in check_controller(bc.OverLimit, seconds=SECONDS) if not c.ok).line()
    assert "rotor 1 thrust" in line and "is outside its limits [0, " in line


def _mjpid(*args):
    return subprocess.run(
        [sys.executable, "-m", "mjpid.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=REPO,
    )


def test_the_command_exits_1_on_a_failed_check_and_0_on_a_pass():
    good = _mjpid("check-controller", EXAMPLE, "--seconds", str(SECONDS))
    assert good.returncode == 0, good.stderr
    assert good.stdout.count("\nok  ") + good.stdout.startswith("ok  ") == 4
    assert good.stdout.strip().endswith(f"{EXAMPLE}: passes every check")
    bad = _mjpid("check-controller", "tests/broken_controllers.py:Noisy", "--seconds", "3")
    assert bad.returncode == 1, bad.stderr
    fails = [line for line in bad.stdout.splitlines() if line.startswith("FAIL")]
    assert len(fails) == 1 and fails[0].startswith("FAIL  deterministic: ")
    assert "Traceback" not in bad.stderr


@pytest.mark.parametrize(
    ("spec", "needle"),
    [
        (
            "tests/broken_controllers.py:make_bad_return",
            "which is not a Controller (no reset() method",
        ),
        ("tests/broken_controllers.py:make_raises", "the factory raised RuntimeError: no licence"),
    ],
)
def test_a_factory_that_raises_or_returns_junk_is_one_line_exit_2(spec, needle):
    proc = _mjpid("check-controller", spec)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and needle in proc.stderr, proc.stderr
    assert proc.stdout == ""
