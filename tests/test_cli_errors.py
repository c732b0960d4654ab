"""One-line errors (exit 2, no traceback) for bad outputs, configs, seeds, models, run files.

The sweep calls `mjpid.cli.main` in-process with each command's work function replaced
by one that fails the test, so "refused before any work" is checked directly.
"""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from mjpid import cli
from mjpid.errors import ConfigError, ModelError, OutputError
from mjpid.files import check_output_dir, check_output_file, write_json
from mjpid.learning.config import TrainConfig
from mjpid.sim.vehicle import load_model
from mjpid.viz.report import ReportError, load_run

from .mjcf_factory import write_quadrotor

#: command -> its output options: (option, "file" or "dir", the extension a good name has)
OUTPUTS = {
    "eval": [("--json", "file", ".json"), ("--plot", "file", ".png"), ("--trajectory", "file", ".npz")],
    "validate": [("--json", "file", ".json"), ("--plot", "file", ".png")],
    "bench": [("--json", "file", ".json")],
    "render": [("--out", "file", ".mp4")],
    "train": [("--out", "dir", "")],
    "report": [("--out", "dir", "")],
    "matrix": [("--out", "dir", "")],
    "check-controller": [],
    "benchmark": [("--out", "dir", "")],
    "leaderboard": [("--out", "file", ".md")],
}  # fmt: skip
#: command -> the functions that do its work (fly, train, render, read runs): none may run.
WORK = {
    "eval": [("mjpid.apps.evaluate", "evaluate")],
    "validate": [("mjpid.apps.validate", "run_validation")],
    "bench": [("mjpid.apps.bench", "run_bench")],
    "render": [("mjpid.viz.gl", "choose_gl"), ("mjpid.apps.render", "render_rollout")],
    "train": [("mjpid.learning.train", "train")],
    "report": [("mjpid.viz.report", "load_run")],
    "matrix": [("mjpid.apps.matrix", "run_matrix")],
    "check-controller": [("mjpid.apps.check", "check_controller")],
    "benchmark": [("mjpid.apps.benchmark", "run_benchmark")],
    "leaderboard": [("mjpid.apps.leaderboard", "write_leaderboard")],
}
BAD = ("under_a_file", "wrong_kind", "unwritable")


def _unwritable_folder(tmp_path: Path) -> Path:
    """A folder in which no file can be created (root may write anywhere chmod allows)."""
    if os.geteuid() != 0:
        folder = tmp_path / "read_only"
        folder.mkdir()
        folder.chmod(0o500)
        return folder
    for candidate in (Path("/sys"), Path("/proc")):
        try:
            fd, probe = tempfile.mkstemp(dir=candidate)
        except OSError:
            return candidate
        os.close(fd)
        os.unlink(probe)
    pytest.skip("running as root with no unwritable folder (/sys and /proc are writable here)")


def _bad_path(kind: str, option_kind: str, ext: str, tmp_path: Path) -> Path:
    if kind == "under_a_file":
        blocker = tmp_path / "a_file"
        blocker.write_text("not a folder\n")
        return blocker / "sub" / f"out{ext}"
    if kind == "wrong_kind":  # a directory where a file goes, a file where a folder goes
        wrong = tmp_path / f"wrong{ext}"
        if option_kind == "file":
            wrong.mkdir()
        else:
            wrong.write_text("a file\n")
        return wrong
    return _unwritable_folder(tmp_path) / f"mjpid-test-out{ext}"


def _args(command: str, option: str, path: Path, tmp_path: Path) -> list[str]:
    args = [command]
    if command == "report":
        args.append(str(tmp_path))
    if command == "benchmark":
        args.append("pid")
    if command == "leaderboard":
        args.append(str(tmp_path / "scorecard.json"))
    return [*args, option, str(path)]


@pytest.mark.parametrize("kind", BAD)
@pytest.mark.parametrize(
    ("command", "option", "option_kind", "ext"),
    [(c, *o) for c, options in OUTPUTS.items() for o in options],
)
def test_every_bad_output_is_refused_in_one_line_before_any_work(
    command, option, option_kind, ext, kind, tmp_path, monkeypatch, capsys
):
    def forbidden(*args, **kwargs):
        raise AssertionError(f"{command} started its work before checking {option}")

    for module, name in WORK[command]:
        monkeypatch.setattr(f"{module}.{name}", forbidden)
    path = _bad_path(kind, option_kind, ext, tmp_path)
    try:
        status = cli.main(_args(command, option, path, tmp_path))
    finally:
        if os.geteuid() != 0 and (tmp_path / "read_only").exists():
            (tmp_path / "read_only").chmod(0o700)
    err = capsys.readouterr().err
    assert status == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"mjpid {command}: error: {option} "), lines[0]
    assert "Traceback" not in err
    assert not path.exists() or kind == "wrong_kind"  # nothing was created at the bad path


def test_missing_parent_folders_are_created(tmp_path):
    target = tmp_path / "a" / "b" / "out.json"
    assert check_output_file(target, "--json") == target
    assert target.parent.is_dir() and not target.exists()
    assert list(target.parent.iterdir()) == []  # the writability probe is gone
    assert check_output_dir(tmp_path / "c" / "run") == tmp_path / "c" / "run"
    assert (tmp_path / "c" / "run").is_dir()


def test_a_plot_path_without_extension_gets_png_and_that_path_is_printed(tmp_path, capsys):
    name = tmp_path / "track"
    status = cli.main(["eval", "--task", "hover", "--seconds", "0.3", "--plot", str(name)])
    out = capsys.readouterr().out
    assert status == 0
    assert (tmp_path / "track.png").stat().st_size > 1000 and not name.exists()
    assert f"wrote {tmp_path / 'track.png'}\n" in out


def test_a_plot_path_naming_an_existing_folder_is_refused(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr("mjpid.apps.evaluate.evaluate", lambda **kw: pytest.fail("flew first"))
    folder = tmp_path / "figures"
    folder.mkdir()
    assert cli.main(["eval", "--plot", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err == f"mjpid eval: error: --plot {folder} is a directory; give a file name\n"
    assert not (tmp_path / "figures.png").exists()


def test_an_oserror_while_writing_later_is_one_line(tmp_path, monkeypatch, capsys):
    def disk_full(path, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr("mjpid.files.atomic_write_bytes", disk_full)
    with pytest.raises(OutputError, match=r"cannot write .*x\.json: No space left on device"):
        write_json(tmp_path / "x.json", {"a": 1})
    status = cli.main(
        ["eval", "--task", "hover", "--seconds", "0.3", "--json", str(tmp_path / "m.json")]
    )
    err = capsys.readouterr().err
    assert status == 2
    assert (
        err == f"mjpid eval: error: cannot write {tmp_path / 'm.json'}: No space left on device\n"
    )


def test_an_oserror_while_saving_a_figure_is_one_line(tmp_path, monkeypatch, capsys):
    def read_only_fs(fig, path):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))

    monkeypatch.setattr("mjpid.viz.plots._save", read_only_fs)
    plot = tmp_path / "p.png"
    status = cli.main(["eval", "--task", "hover", "--seconds", "0.3", "--plot", str(plot)])
    err = capsys.readouterr().err
    assert status == 2
    assert err == f"mjpid eval: error: cannot write {plot}: Read-only file system\n"


# --- configs --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[1, 2]", "a config must be a JSON object of fields, got a list"),
        ('{"workers": 1.5}', "workers must be an integer, got 1.5"),
        ('{"workers": true}', "workers must be an integer, got true"),
        ('{"episodes": "10"}', 'episodes must be an integer, got "10"'),
        ('{"episode_seconds": Infinity}', "episode_seconds must be a finite number or null, got inf"),
        ('{"episode_seconds": NaN}', "episode_seconds must be a finite number or null, got nan"),
        ('{"seed": -5}', "seed must be >= 0, got -5"),
        ('{"random_init": 1}', "random_init must be true or false, got 1"),
        ('{"agent": [1]}', "agent must be a JSON object of fields, got a list"),
        ('{"agent": {"hidden": [16, "a"]}}', 'agent.hidden must be a non-empty list of integers, got [16, "a"]'),
        ('{"agent": {"kappa": [1, 2]}}', "agent.kappa must be a list of 3 finite numbers, got [1, 2]"),
        ('{"agent": {"lr_tuner": 0}}', "lr_tuner must be positive, got 0"),
        ('{"agent": {"rollout_length": "50"}}', 'agent.rollout_length must be an integer, got "50"'),
    ],
)  # fmt: skip
def test_bad_config_types_and_values_are_config_errors(text, needle, tmp_path):
    path = tmp_path / "config.json"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        TrainConfig.load(path)
    assert needle in str(info.value)


def test_binary_config_file_is_a_config_error(tmp_path):
    path = tmp_path / "config.json"
    path.write_bytes(b'{"workers": \xff\xfe}')
    with pytest.raises(ConfigError, match="is not text"):
        TrainConfig.load(path)


def test_a_bad_config_leaves_no_run_folder(tmp_path, capsys):
    config, out = tmp_path / "c.json", tmp_path / "run"
    config.write_text('{"workers": 1.5, "episodes": 2}')
    status = cli.main(["train", "--config", str(config), "--out", str(out)])
    assert status == 2
    assert capsys.readouterr().err == "mjpid train: error: workers must be an integer, got 1.5\n"
    assert not out.exists()  # nothing blocks the next run


@pytest.mark.parametrize("command", ["eval", "render", "validate", "train"])
@pytest.mark.parametrize("value", ["-5", "4294967296", "1.5"])
def test_bad_seeds_are_one_line(command, value, capsys):
    args = [command, "--seed", value]
    if command in ("render", "train"):
        args += ["--out", "unused.mp4" if command == "render" else "unused"]
    with pytest.raises(SystemExit) as info:
        cli.main(args)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "seed must be" in err, err


def test_a_seed_whose_derived_seeds_overflow_is_refused():
    with pytest.raises(ConfigError, match="derives seeds up to seed"):
        TrainConfig(seed=2**32 - 10, episodes=10, workers=2)
    assert TrainConfig(seed=2**32 - 1 - 2 - 1000 * 10, episodes=10, workers=2).seed > 0


# --- models and run files -------------------------------------------------------------


@pytest.mark.parametrize("timestep", ["nan", "inf", "-0.001", "0"])
def test_a_model_with_a_non_finite_or_non_positive_timestep_is_a_model_error(timestep, tmp_path):
    path = tmp_path / "bad.xml"
    write_quadrotor(path, timestep=timestep)
    with pytest.raises(ModelError, match="<option timestep> must be a finite positive number"):
        load_model(path)


def test_eval_with_a_nan_timestep_model_ends_in_one_error_line(tmp_path):
    path = tmp_path / "nan.xml"
    write_quadrotor(path, timestep="nan")
    proc = subprocess.run(
        [sys.executable, "-m", "mjpid.cli", "eval", "--model", str(path), "--seconds", "1"],
        capture_output=True,
        text=True,
        cwd=tmp_path,  # MuJoCo writes its warning log (MUJOCO_LOG.TXT) into the cwd
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    # MuJoCo's own compiler warning about the NaN may come first; ours is the last line.
    assert proc.stderr.strip().splitlines()[-1] == (
        f"mjpid eval: error: {path}: <option timestep> must be a finite positive number of "
        "seconds, is nan"
    )


def _run_folder(tmp_path: Path, metrics: bytes) -> Path:
    run = tmp_path / "run"
    run.mkdir()
    config = {"train": {"algo": "a2c", "workers": 1, "seed": 0, "agent": {"objective": "paper"}}}
    (run / "config.json").write_text(json.dumps(config))
    (run / "metrics.jsonl").write_bytes(metrics)
    return run


def _line(episode: int) -> bytes:
    return json.dumps({"episode": episode, "losses/total": 1.0 / episode}).encode() + b"\n"


def test_report_refuses_binary_bytes_inside_metrics_in_one_line(tmp_path, capsys):
    run = _run_folder(tmp_path, _line(1) + b"\x00\xff\xfe garbage\n" + _line(3))
    with pytest.raises(ReportError, match=r"metrics.jsonl line 2 is not a JSON record"):
        load_run(run)
    status = cli.main(["report", str(run), "--out", str(tmp_path / "report")])
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1 and "line 2" in err, err


def test_report_drops_only_a_torn_last_line(tmp_path):
    run = _run_folder(tmp_path, _line(1) + _line(2) + b'{"episode": 3, "loss\xff')
    assert [m["episode"] for m in load_run(run).metrics] == [1, 2]


def test_report_refuses_a_binary_config_in_one_line(tmp_path):
    run = _run_folder(tmp_path, _line(1))
    (run / "config.json").write_bytes(b"\x89PNG\r\n\x1a\n")
    with pytest.raises(ReportError, match=r"config.json is not text \(byte 0 is not UTF-8\)"):
        load_run(run)


def test_report_refuses_a_corrupt_trajectory_in_one_line(tmp_path):
    run = _run_folder(tmp_path, _line(1))
    (run / "eval").mkdir()
    (run / "eval" / "square_mujoco.npz").write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(ReportError, match="is not a readable trajectory"):
        load_run(run).trajectory("square_mujoco")


def test_the_sweep_covers_every_command():
    # A command added later must say what it writes (or that it writes nothing).
    assert set(OUTPUTS) == set(cli.COMMANDS) == set(WORK)
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for command, options in OUTPUTS.items():
        declared = {o for a in sub.choices[command]._actions for o in a.option_strings}
        writers = {"--json", "--plot", "--trajectory", "--out"} & declared
        assert writers == {o for o, _, _ in options}, command


def test_building_the_command_line_imports_no_mujoco_torch_or_ray():
    # MuJoCo picks its GL backend once, on import: `mjpid render` must choose it first.
    code = (
        "import sys; from mjpid import cli; cli.build_parser(); "
        "print(sorted(m for m in ('mujoco', 'dm_control', 'torch', 'ray') if m in sys.modules))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_help_lists_the_registries_choices():
    from mjpid.apps.controllers import CONTROLLER_NAMES
    from mjpid.tasks import task_names
    from mjpid.tasks.scenarios import scenario_names

    text = " ".join(
        cli.build_parser()._subparsers._group_actions[0].choices["eval"].format_help().split()
    )
    assert "{" not in text.replace("{egl,osmesa}", "")  # every placeholder was filled
    for name in (*CONTROLLER_NAMES, *task_names(), *scenario_names()):
        assert name in text
