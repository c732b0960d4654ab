"""One writer per output folder (`mjpid.files.one_writer`), and `mjpid matrix` resuming from
its episode log: a second writer is refused in one line, the first one's results survive,
and a re-run flies only the episodes the log lacks, to the same rows."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from mjpid.apps.matrix_log import EPISODES_NAME
from mjpid.errors import ConfigError
from mjpid.files import LOCK_NAME, PROBE_GRACE_S, one_writer, writer_of


def _mjpid(*args, **kwargs):
    return subprocess.run(
        [sys.executable, "-m", "mjpid.cli", *args], capture_output=True, text=True, **kwargs
    )


def _one_line(text: str) -> bool:
    return len(text.strip().splitlines()) == 1


def test_one_writer_refuses_a_second_holder_and_frees_the_folder_after(tmp_path):
    folder = tmp_path / "a" / "b"
    with one_writer(folder, "mjpid matrix") as held:
        assert held == folder and folder.is_dir()  # created
        assert (folder / LOCK_NAME).read_text().strip() == str(os.getpid())
        # Another process holding it: refused, naming the folder, the command and the pid.
        probe = (
            "import sys; from mjpid.files import one_writer; from mjpid.errors import ConfigError\n"
            "try:\n"
            f"    with one_writer({str(folder)!r}, 'mjpid matrix'): sys.exit(0)\n"
            "except ConfigError as e:\n"
            "    print(e); sys.exit(2)\n"
        )
        r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
        assert r.returncode == 2 and _one_line(r.stdout), r.stdout + r.stderr
        assert f"{folder} is in use by another mjpid matrix (pid {os.getpid()})" in r.stdout
        # flock is per open file: a second holder in this process is refused too.
        with (
            pytest.raises(ConfigError, match="in use by another mjpid matrix"),
            one_writer(folder, "mjpid matrix"),
        ):
            pass
    with one_writer(folder, "mjpid matrix"):  # released on leaving
        pass


def test_the_writer_of_a_folder_is_the_process_holding_it_if_any(tmp_path):
    folder = tmp_path / "run"
    assert writer_of(folder) is None  # no folder, no lock file
    with one_writer(folder, "mjpid train"):
        # another process asks: this one holds it
        ask = f"from mjpid.files import writer_of; print(writer_of({str(folder)!r}))"
        r = subprocess.run([sys.executable, "-c", ask], capture_output=True, text=True)
        assert r.stdout.strip() == str(os.getpid()), r.stderr
    assert writer_of(folder) is None  # released: the stale pid in .lock is not a writer
    assert (folder / LOCK_NAME).read_text().strip() == str(os.getpid())
    with one_writer(folder, "mjpid train"):  # asking took nothing away
        pass


def test_a_writer_waits_out_an_instant_probe_and_is_refused_by_a_holder(tmp_path):
    """`writer_of` takes a shared lock for an instant; a writer starting then waits it out
    (PROBE_GRACE_S) rather than being refused; one held longer is still refused."""
    import fcntl
    import threading

    folder = tmp_path / "run"
    with one_writer(folder, "mjpid train"):
        pass
    fd = os.open(folder / LOCK_NAME, os.O_RDONLY)  # a probe's own open file: flock conflicts
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        threading.Timer(0.1, fcntl.flock, (fd, fcntl.LOCK_UN)).start()
        with one_writer(folder, "mjpid train"):  # the probe let go after 0.1 s
            assert writer_of(folder) == str(os.getpid())
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)  # now held past the grace
        t0 = time.monotonic()
        with pytest.raises(ConfigError, match="in use by another"), one_writer(folder, "x"):
            pass
        assert time.monotonic() - t0 >= PROBE_GRACE_S
    finally:
        os.close(fd)


def test_one_writer_on_a_file_is_one_line(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(ConfigError, match="cannot use"), one_writer(tmp_path / "f", "mjpid matrix"):
        pass


MATRIX = ("--tasks", "hover", "--scenarios", "nominal", "--seconds", "2", "--workers", "1")


def _episodes(folder) -> list[dict]:
    return [json.loads(line) for line in (folder / EPISODES_NAME).read_text().splitlines()]


def _rows(folder) -> list[dict]:
    """matrix.json's rows without their wall times (the only field two flights differ in)."""
    runs = json.loads((folder / "matrix.json").read_text())["runs"]
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in runs]


@pytest.mark.slow  # > 10 s: make test-slow (CI runs it)
def test_a_second_matrix_into_a_folder_in_use_is_refused_and_the_first_survives(tmp_path):
    out = tmp_path / "m"
    first = subprocess.Popen(
        # long enough (16 episodes of 30 s, one at a time: batched they would arrive
        # together at the end) that the second starts while the first flies
        [sys.executable, "-m", "mjpid.cli", "matrix", "--controllers", "pid", "--seeds", "16",
         *MATRIX, "--seconds", "30", "--no-batch", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while not (out / EPISODES_NAME).exists():  # flying, the lock held
            assert first.poll() is None, first.communicate()
            assert time.monotonic() < deadline, "the first matrix flew nothing"
            time.sleep(0.05)
        second = _mjpid("matrix", "--controllers", "pid_band", *MATRIX, "--out", str(out))
        assert second.returncode == 2 and _one_line(second.stderr), second.stderr
        assert f"{out} is in use by another mjpid matrix (pid {first.pid})" in second.stderr
        _, err = first.communicate(timeout=300)
    finally:
        first.kill()
    assert first.returncode == 0, err
    data = json.loads((out / "matrix.json").read_text())
    assert data["controllers"] == ["pid"] and len(data["runs"]) == 16
    assert {e["row"]["controller"] for e in _episodes(out)} == {"pid"}
    assert "pid_band" not in (out / "matrix.md").read_text()


def _matrix(out, **kwargs):
    from mjpid.apps.matrix import run_matrix

    plan = {"controllers": ["pid", "pid_band"], "scenarios": ["nominal"], "tasks": ["hover"],
            "seeds": 2, "seconds": 1.0, "workers": 1, "progress": True}  # fmt: skip
    return run_matrix(out=out, **{**plan, **kwargs})


def test_a_matrix_run_again_flies_only_the_episodes_its_log_lacks(tmp_path, capsys):
    whole = tmp_path / "whole"
    _matrix(whole)
    assert len(_episodes(whole)) == 4

    # A matrix stopped after two episodes, the third torn mid-line.
    part = tmp_path / "part"
    part.mkdir()
    lines = (whole / EPISODES_NAME).read_text().splitlines(keepends=True)
    (part / EPISODES_NAME).write_text("".join(lines[:2]) + lines[2][:40])
    capsys.readouterr()
    _matrix(part)
    assert "2 of 4 episodes already flown" in capsys.readouterr().err
    logged = (part / EPISODES_NAME).read_text().splitlines(keepends=True)
    assert logged[:2] == lines[:2]  # kept as they were
    keys = [e["key"] for e in _episodes(part)]
    assert len(keys) == 4 and len(set(keys)) == 4  # each episode flown once
    assert sorted(keys) == sorted(e["key"] for e in _episodes(whole))
    assert _rows(part) == _rows(whole)
    assert (part / "matrix.md").read_text() == (whole / "matrix.md").read_text()

    # Once more: nothing left to fly, the same results.
    _matrix(part)
    assert "4 of 4 episodes already flown" in capsys.readouterr().err
    assert len(_episodes(part)) == 4 and _rows(part) == _rows(whole)

    # Another plan in the folder: its new episodes flown, the known ones reused.
    _matrix(part, seeds=3)
    assert "4 of 6 episodes already flown" in capsys.readouterr().err
    assert len(_episodes(part)) == 6


def test_a_retrained_checkpoint_is_a_new_controller_to_the_log(tmp_path):
    from mjpid.apps.matrix_log import episode_key

    ckpt = tmp_path / "run" / "checkpoint.pt"
    ckpt.parent.mkdir()
    ckpt.write_bytes(b"first")
    job = {"controller": str(ckpt.parent), "task": "hover", "scenario": "nominal", "seed": 0,
           "backend": "mujoco", "seconds": 2.0, "trace_seed": 0}  # fmt: skip
    before = episode_key(job)
    assert episode_key({**job, "controller": f"online:{ckpt.parent}"}) != before
    ckpt.write_bytes(b"second")
    assert episode_key(job) != before
    assert episode_key({**job, "seed": 1}) != episode_key(job)


def test_a_run_folder_says_whether_a_run_of_a_config_is_finished(tmp_path):
    import dataclasses

    from mjpid.errors import CheckpointError
    from mjpid.learning.run_folder import RunFolder
    from mjpid.learning.train import train

    from .test_train import small

    config = small(algo="a2c", episodes=1, workers=1)
    run = RunFolder(tmp_path / "run")
    assert run.status(config) == "new"
    train(config, run.path, progress=False)
    assert run.status(config) == "finished"  # its checkpoint holds the episodes asked for
    more = dataclasses.replace(config, episodes=2)
    assert run.status(more) == "unfinished"  # train --resume goes on to 2
    with pytest.raises(CheckpointError, match="another config"):
        run.status(dataclasses.replace(config, seed=config.seed + 1))
    # A run stopped before its first checkpoint: config.json only, to be started again.
    run.checkpoint_path.unlink()
    assert run.status(config) == "unfinished"
