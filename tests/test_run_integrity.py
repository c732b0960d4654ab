"""Run folders that never mix, duplicate or lose data (issue 10): one writer per folder,
a metrics log that agrees with the checkpoint, checksummed checkpoints, signals handled
like Ctrl-C, and A3C workers that never outlive the main process.

Each test reproduces one row of the issue's table; the ones that need a real process
(signals, kill -9, two trains at once) run the CLI as a subprocess with short episodes.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from mjpid.control import CascadeDesign
from mjpid.errors import CheckpointError, ConfigError, TrainingError
from mjpid.learning import train as train_module
from mjpid.learning.checkpoint import load_checkpoint
from mjpid.learning.nets import AgentNets
from mjpid.learning.train import train

from .test_train import _mjpid, _spawned_workers, metrics, small


def _train_one_episode(out):
    """`mjpid train` of one 1 s A2C episode into `out`, in a subprocess."""
    return _mjpid(
        "train", "--algo", "a2c", "--workers", "1", "--episodes", "1", "--seconds", "1",
        "--out", str(out),
    )  # fmt: skip


def episodes_in(run: Path) -> list[int]:
    return [m["episode"] for m in metrics(run)]


def one_line(text: str) -> bool:
    return len(text.strip().splitlines()) == 1 and "Traceback" not in text


def wait_until(predicate, timeout: float, step: float = 0.05):
    """Poll `predicate` until it returns something true or `timeout` s pass."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(step)
    return None


def logged(run: Path) -> int:
    """Complete lines in run/metrics.jsonl (0 if there is none yet)."""
    try:
        return (run / "metrics.jsonl").read_bytes().count(b"\n")
    except FileNotFoundError:
        return 0


def start(run: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "mjpid.cli", "train", "--out", str(run), "--quiet", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def open_files(pid: int) -> set[str]:
    """What the process's file descriptors point at."""
    return {os.path.realpath(fd) for fd in Path(f"/proc/{pid}/fd").iterdir()}


def gone(pid: int) -> bool:
    """The process no longer runs (no such pid, or a zombie nobody has reaped yet)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return True
    return fields[0] in ("Z", "X")


# --------------------------------------------------------------------------------------
# One writer per folder; folders mjpid did not write are refused


def test_a_folder_locked_by_a_running_train_is_refused_with_one_line(tmp_path):
    from mjpid.learning.run_folder import RunFolder

    run = tmp_path / "run"
    holder = RunFolder(run)
    holder.lock()  # what a running train holds for its whole life
    try:
        with pytest.raises(
            ConfigError, match=rf"in use by another mjpid train \(pid {os.getpid()}\)"
        ):
            train(small(), run, progress=False)
        r = _train_one_episode(run)
        assert r.returncode == 2 and one_line(r.stderr), r.stderr
        assert f"is in use by another mjpid train (pid {os.getpid()})" in r.stderr
        assert not (run / "config.json").exists() and not (run / "metrics.jsonl").exists()
    finally:
        holder.unlock()
    # Released (as the kernel does when the holder dies): the folder can be used.
    train(small(episodes=1, workers=1), run, progress=False)
    assert episodes_in(run) == [1]


def test_a_folder_holding_another_tools_files_is_refused_not_overwritten(tmp_path):
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    (theirs / "config.json").write_text('{"learning_rate": 0.1}\n')
    r = _train_one_episode(theirs)
    assert r.returncode == 2 and one_line(r.stderr), r.stderr
    assert "was not written by mjpid train" in r.stderr
    assert (theirs / "config.json").read_text() == '{"learning_rate": 0.1}\n'
    assert sorted(p.name for p in theirs.iterdir()) == ["config.json"]
    # Any non-empty folder without mjpid's marker, e.g. a home directory given by mistake.
    home = tmp_path / "home"
    home.mkdir()
    (home / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match=r"holds files mjpid train did not write \(notes.txt\)"):
        train(small(), home, progress=False)
    assert sorted(p.name for p in home.iterdir()) == ["notes.txt"]
    # An empty folder that already exists is fine.
    empty = tmp_path / "empty"
    empty.mkdir()
    train(small(episodes=1, workers=1), empty, progress=False)
    assert json.loads((empty / "config.json").read_text())["format"] == "mjpid-run"


# --------------------------------------------------------------------------------------
# The metrics log and the checkpoint agree


def test_a_torn_last_line_is_dropped_on_resume(tmp_path):
    run = tmp_path / "run"
    train(small(episodes=2), run, progress=False)
    with (run / "metrics.jsonl").open("a") as f:
        f.write('{"episode": 3, "worker": 0, "reward/ro')  # the crash cut it here
    train(small(episodes=3), run, resume=True, progress=False)
    assert episodes_in(run) == [1, 2, 3]  # every line parses; episode 3 is the new one
    assert metrics(run)[2]["charts/updates_total"] > 0


def test_resume_cuts_the_log_back_to_the_checkpoints_episodes(tmp_path):
    run = tmp_path / "run"
    train(small(episodes=2), run, progress=False)
    first_two = (run / "metrics.jsonl").read_text()
    # Episodes logged after the last checkpoint by a run that was then killed (kill -9).
    with (run / "metrics.jsonl").open("a") as f:
        for episode in (3, 4):
            f.write(json.dumps({"episode": episode, "worker": 0, "stale": True}) + "\n")
    train(small(episodes=4), run, resume=True, progress=False)
    assert episodes_in(run) == [1, 2, 3, 4]
    assert not any("stale" in m for m in metrics(run))
    assert (run / "metrics.jsonl").read_text().startswith(first_two)  # kept byte for byte
    # A log that lacks episodes the checkpoint holds cannot be made to agree: refused.
    lines = (run / "metrics.jsonl").read_text().splitlines(keepends=True)
    (run / "metrics.jsonl").write_text("".join(lines[:2]))
    with pytest.raises(ConfigError, match=r"lacks episodes 3\.\.4 of the checkpoint"):
        train(small(episodes=5), run, resume=True, progress=False)


# --------------------------------------------------------------------------------------
# Checksummed checkpoints


def test_a_checkpoint_with_64_flipped_bytes_is_refused_by_eval_and_resume(tmp_path, cli):
    run = tmp_path / "run"
    train(small(episodes=2), run, progress=False)
    data = bytearray((run / "checkpoint.pt").read_bytes())
    middle = len(data) // 2  # the tensors' bytes: a bare torch file loads them changed
    for i in range(middle, middle + 64):
        data[i] ^= 0xFF
    (run / "checkpoint.pt").write_bytes(bytes(data))
    r = cli("eval", "--controller", str(run), "--seconds", "1")
    assert r.returncode == 2 and one_line(r.stderr), r.stderr
    assert "corrupt or unreadable checkpoint" in r.stderr
    with pytest.raises(CheckpointError, match="corrupt or unreadable"):
        train(small(episodes=3), run, resume=True, progress=False)
    assert episodes_in(run) == [1, 2]  # nothing was touched


def test_one_flipped_byte_anywhere_in_a_checkpoint_is_refused(tmp_path):
    run = tmp_path / "run"
    train(small(episodes=1, workers=1), run, progress=False)
    good = (run / "checkpoint.pt").read_bytes()
    load_checkpoint(run)  # the intact file loads
    bad = tmp_path / "bad.pt"
    positions = sorted({0, 10, 50, 100, len(good) - 1, *range(0, len(good), len(good) // 40)})
    for i in positions:
        data = bytearray(good)
        data[i] ^= 0x01
        bad.write_bytes(bytes(data))
        with pytest.raises(CheckpointError):
            load_checkpoint(bad)


def _v1_payload(**drop) -> dict:
    """A version-1 checkpoint payload (a bare torch file, as mjpid wrote before checksums)."""
    config = small()
    payload = {
        "format": "mjpid-adaptive-pid",
        "version": 1,
        "config": config.to_dict(),
        "design": CascadeDesign.load().to_dict(),
        "nets": AgentNets(config.agent.hidden).state_dict(),
        "optimizer": None,
        "progress": {"episodes": 3, "updates": 6, "wall_s": 1.5, "sim_seconds": 6.0},
    }
    for key in drop:
        del payload[key]
    return payload


def test_a_checkpoint_without_its_progress_is_a_one_line_error(tmp_path, cli):
    old = tmp_path / "old.pt"
    torch.save(_v1_payload(progress=True), old)
    r = cli("eval", "--controller", str(old), "--seconds", "1")
    assert r.returncode == 2 and one_line(r.stderr), r.stderr
    assert "incomplete checkpoint (no progress)" in r.stderr

    from mjpid.learning.checkpoint import write_payload

    new = tmp_path / "new.pt"
    write_payload(new, {**_v1_payload(progress=True), "version": 2})
    r = cli("eval", "--controller", str(new), "--seconds", "1")
    assert r.returncode == 2 and one_line(r.stderr), r.stderr
    assert "incomplete checkpoint (no progress)" in r.stderr
    run = tmp_path / "run"
    train(small(episodes=1, workers=1), run, progress=False)
    (run / "checkpoint.pt").write_bytes(new.read_bytes())
    with pytest.raises(CheckpointError, match=r"incomplete checkpoint \(no progress\)"):
        train(small(episodes=3), run, resume=True, progress=False)


def test_a_version_1_checkpoint_still_flies(tmp_path, cli):
    old = tmp_path / "old.pt"
    torch.save(_v1_payload(), old)
    assert load_checkpoint(old)["progress"]["episodes"] == 3
    r = cli("eval", "--controller", str(old), "--seconds", "1")
    assert r.returncode == 0, r.stderr


# --------------------------------------------------------------------------------------
# Runs that end early leave a folder the next run can use


def test_a_run_that_fails_before_its_first_episode_does_not_block_the_next(tmp_path, monkeypatch):
    def broken(state, **kw):
        raise TrainingError("the trainer failed before any episode")

    run = tmp_path / "run"
    monkeypatch.setattr(train_module, "train_a2c", broken)
    with pytest.raises(TrainingError):
        train(small(), run, progress=False)
    assert not (run / "checkpoint.pt").exists()  # no 0-episode checkpoint that blocks a start
    monkeypatch.undo()
    train(small(episodes=1, workers=1), run, progress=False)  # a fresh start reuses the folder
    assert episodes_in(run) == [1]


def test_resume_of_a_run_without_checkpoint_starts_from_zero(tmp_path, cli):
    run = tmp_path / "run"
    train(small(episodes=1, workers=1), run, progress=False)
    (run / "checkpoint.pt").unlink()  # as if it ended before its first checkpoint
    r = cli("train", "--out", str(run), "--resume", "--quiet")
    assert r.returncode == 0, r.stderr
    assert "no checkpoint yet: starting from episode 0" in r.stderr
    assert "dropped 1 line(s)" in r.stderr
    assert episodes_in(run) == [1]  # the unsaved episode's line was replaced, not kept


def test_nothing_to_resume_in_an_empty_or_missing_folder(tmp_path, cli):
    for run in (tmp_path / "missing", tmp_path):
        r = cli("train", "--out", str(run), "--resume")
        assert r.returncode == 2 and one_line(r.stderr), r.stderr
        assert "nothing to resume" in r.stderr


# --------------------------------------------------------------------------------------
# Permissions, and --resume without repeating the flags


def test_run_folder_files_follow_the_umask(tmp_path):
    previous = os.umask(0o022)
    try:
        train(small(episodes=1, workers=1), tmp_path / "a", progress=False)
        os.umask(0o077)
        train(small(episodes=1, workers=1), tmp_path / "b", progress=False)
    finally:
        os.umask(previous)
    for name, mode in (("a", 0o644), ("b", 0o600)):
        for file in ("config.json", "metrics.jsonl", "checkpoint.pt"):
            got = stat.S_IMODE((tmp_path / name / file).stat().st_mode)
            assert got == mode, (name, file, oct(got))


@pytest.mark.slow  # > 10 s: make test-slow (CI runs it)
def test_resume_takes_the_saved_config(tmp_path):
    run = tmp_path / "run"
    args = ("--algo", "a2c", "--workers", "1", "--episodes", "1", "--seconds", "1", "--seed", "7")
    assert _mjpid("train", "--out", str(run), "--quiet", *args).returncode == 0
    r = _mjpid("train", "--out", str(run), "--resume", "--episodes", "2", "--quiet")
    assert r.returncode == 0, r.stderr
    assert episodes_in(run) == [1, 2]
    saved = json.loads((run / "config.json").read_text())["train"]
    assert (saved["algo"], saved["workers"], saved["seed"], saved["episodes"]) == ("a2c", 1, 7, 2)
    # A flag that disagrees with the checkpoint is still refused, in one line.
    r = _mjpid("train", "--out", str(run), "--resume", "--episodes", "3", "--seed", "8")
    assert r.returncode == 2 and one_line(r.stderr), r.stderr
    assert "different config (seed: 7 in the checkpoint, 8 now)" in r.stderr


# --------------------------------------------------------------------------------------
# Signals (subprocesses)


@pytest.mark.slow  # > 10 s: make test-slow (CI runs it)
def test_sigterm_before_the_first_checkpoint_saves_and_resume_continues(tmp_path):
    run = tmp_path / "run"
    proc = start(run, "--algo", "a2c", "--workers", "1", "--episodes", "1000", "--seconds", "1",
                 "--checkpoint-every", "1000")  # fmt: skip
    try:
        assert wait_until(lambda: logged(run) >= 2, 120), "no episodes logged"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 143, err
    assert one_line(err) and "interrupted by SIGTERM" in err and "--resume" in err, err
    done = load_checkpoint(run)["progress"]["episodes"]
    assert done >= 2 and episodes_in(run) == list(range(1, done + 1))
    r = _mjpid("train", "--out", str(run), "--resume", "--episodes", str(done + 1), "--quiet")
    assert r.returncode == 0, r.stderr
    assert episodes_in(run) == list(range(1, done + 2))


@pytest.mark.slow  # > 10 s: make test-slow (CI runs it)
def test_sigterm_before_the_first_episode_leaves_a_folder_that_starts_again(tmp_path):
    run = tmp_path / "run"
    # 100 s episodes: the signal comes long before the first one ends.
    proc = start(run, "--algo", "a2c", "--workers", "1", "--episodes", "5", "--seconds", "100")
    try:
        assert wait_until(lambda: (run / "config.json").exists(), 120), "the run did not start"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 143, err
    assert one_line(err) and "before the first episode ended; nothing saved" in err, err
    assert not (run / "checkpoint.pt").exists()
    # Neither a dead end for --resume (starts from zero) ...
    r = _mjpid("train", "--out", str(run), "--resume", "--episodes", "1", "--seconds", "1")
    assert r.returncode == 0, r.stderr
    assert episodes_in(run) == [1]
    # ... nor, for a folder left the same way, for a fresh start.
    (run / "checkpoint.pt").unlink()
    r = _train_one_episode(run)
    assert r.returncode == 0, r.stderr
    assert episodes_in(run) == [1]


@pytest.mark.slow  # > 10 s: make test-slow (CI runs it)
def test_sighup_stops_an_a3c_run_like_ctrl_c(tmp_path):
    run = tmp_path / "run"
    proc = start(run, "--algo", "a3c", "--workers", "2", "--episodes", "1000", "--seconds", "1",
                 "--checkpoint-every", "1000")  # fmt: skip
    try:
        assert wait_until(lambda: logged(run) >= 1, 120), "no episodes logged"
        workers = _spawned_workers(proc.pid)
        assert len(workers) == 2
        lock = str((run / ".lock").resolve())
        assert lock in open_files(proc.pid)
        for w in workers:  # spawned, not forked: the lock stays with the main process
            assert lock not in open_files(w)
        proc.send_signal(signal.SIGHUP)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 129, err
    assert one_line(err) and "interrupted by SIGHUP" in err, err
    done = load_checkpoint(run)["progress"]["episodes"]
    assert done >= 1 and episodes_in(run) == list(range(1, done + 1))


def test_stop_signals_raise_once_and_restore_the_handlers():
    from mjpid.stopping import Stopped, stop_signals_raise

    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(Stopped) as stopped, stop_signals_raise():
        os.kill(os.getpid(), signal.SIGHUP)
        time.sleep(1.0)  # the handler runs at the next bytecode; never reached
    assert stopped.value.signum == signal.SIGHUP and stopped.value.exit_code == 129
    assert str(stopped.value) == "SIGHUP" and signal.getsignal(signal.SIGTERM) is before


def _matrix_lines(log: Path) -> list[str]:
    """The finished episodes of a matrix log (whole lines)."""
    if not log.exists():
        return []
    return [line for line in log.read_text().splitlines(keepends=True) if line.endswith("\n")]


@pytest.mark.slow  # three matrix runs: > 20 s
def test_a_stopped_matrix_says_so_in_one_line_and_the_same_command_finishes_it(tmp_path):
    out = tmp_path / "m"
    log = out / "episodes.jsonl"
    command = [sys.executable, "-m", "mjpid.cli", "matrix", "--controllers", "pid,pid_band",
               "--scenarios", "nominal,sensor_noise", "--tasks", "hover", "--seeds", "3",
               "--seconds", "20", "--workers", "2", "--no-batch", "--out", str(out)]  # fmt: skip
    # --no-batch: twelve one-episode units to stop between (batched, these twelve
    # episodes are two units that finish together).

    def as_in_a_terminal() -> None:
        # A shell without job control starts background jobs with SIGINT ignored, and
        # Python then keeps it ignored (as `nohup` wants): CI may run us so.
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    def stop_after(n: int, stop) -> tuple[int, str]:
        proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, start_new_session=True,
                                preexec_fn=as_in_a_terminal)  # fmt: skip
        try:
            assert wait_until(lambda: len(_matrix_lines(log)) >= n, 300), "nothing flown"
            stop(proc)
            _, err = proc.communicate(timeout=60)
        finally:
            proc.kill()
        return proc.returncode, err

    # Ctrl-C in a terminal reaches the whole process group: the pool's workers leave it
    # to the parent, so nothing prints a traceback.
    code, err = stop_after(1, lambda p: os.killpg(p.pid, signal.SIGINT))
    assert code == 130 and "Traceback" not in err, err
    assert "mjpid matrix: interrupted; every finished episode is kept" in err, err
    first = _matrix_lines(log)
    # A scheduler's SIGTERM to the main process.
    code, err = stop_after(len(first) + 1, lambda p: p.send_signal(signal.SIGTERM))
    assert code == 143 and "Traceback" not in err, err
    assert "mjpid matrix: stopped by SIGTERM" in err and "run the same command to resume" in err
    second = _matrix_lines(log)
    assert second[: len(first)] == first and len(first) < len(second) < 12
    r = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert f"{len(second)} of 12 episodes already flown" in r.stderr
    final = _matrix_lines(log)
    assert final[: len(second)] == second and len(final) == 12  # each episode flown once


# --------------------------------------------------------------------------------------
# A3C processes: no orphans, dead workers noticed, two trains never mix


def test_a_worker_whose_parent_is_gone_exits_on_its_own():
    # The portable watch (the kernel's parent-death signal aside): told that its parent
    # is a pid that is not its parent, the process ends within the poll interval.
    code = (
        "from mjpid.learning.a3c import exit_with_parent; import time; "
        "exit_with_parent(-1); time.sleep(60)"
    )
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    from mjpid.learning.a3c import ORPHAN_EXIT, POLL_S

    assert r.returncode == ORPHAN_EXIT, r.stderr
    assert time.monotonic() - t0 < 30  # not the 60 s sleep (the import of torch is the rest)
    assert POLL_S <= 0.5


@pytest.mark.slow
def test_kill_9_of_the_main_process_leaves_no_workers_and_resume_does_not_duplicate(tmp_path):
    run = tmp_path / "run"
    proc = start(run, "--algo", "a3c", "--workers", "2", "--episodes", "1000", "--seconds", "3",
                 "--checkpoint-every", "3")  # fmt: skip
    try:
        workers = wait_until(
            lambda: len(_spawned_workers(proc.pid)) == 2 and _spawned_workers(proc.pid), 90
        )
        assert workers, "workers did not start"

        def log_ahead_of_checkpoint():
            n = logged(run)
            return n > 3 and n % 3 != 0 and (run / "checkpoint.pt").exists()

        assert wait_until(log_ahead_of_checkpoint, 120), "no checkpoint followed by episodes"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        t0 = time.monotonic()
        assert wait_until(lambda: all(gone(w) for w in workers), 10), "workers outlived main"
        print(f"workers gone {time.monotonic() - t0:.2f} s after kill -9 of the main process")
    finally:
        proc.kill()
        for w in _spawned_workers(proc.pid):
            os.kill(w, signal.SIGKILL)
    saved = load_checkpoint(run)["progress"]["episodes"]
    assert logged(run) > saved  # the log ran ahead of the checkpoint when the run died
    # The kernel dropped the dead run's lock: a new train takes the folder, and the log
    # is cut back to the checkpoint before it goes on: episodes 1..N, each once.
    r = _mjpid("train", "--out", str(run), "--resume", "--episodes", str(saved + 3), "--quiet")
    assert r.returncode == 0, r.stderr
    assert f"that no checkpoint holds (past episode {saved})" in r.stderr
    assert episodes_in(run) == list(range(1, saved + 4))


def test_a_dead_a3c_worker_is_noticed_while_the_other_keeps_reporting(tmp_path):
    run = tmp_path / "run"
    # 0.5 s episodes: the live worker reports far more often than the 0.5 s poll.
    proc = start(run, "--algo", "a3c", "--workers", "2", "--episodes", "100000", "--seconds",
                 "0.5", "--checkpoint-every", "5")  # fmt: skip
    try:
        workers = wait_until(
            lambda: len(_spawned_workers(proc.pid)) == 2 and _spawned_workers(proc.pid), 90
        )
        assert workers, "workers did not start"
        assert wait_until(lambda: logged(run) >= 5, 120), "no episodes logged"
        os.kill(workers[0], signal.SIGKILL)
        t0 = time.monotonic()
        _, err = proc.communicate(timeout=60)
        stopped = time.monotonic() - t0
        print(f"the run stopped {stopped:.2f} s after a worker was killed")
    finally:
        proc.kill()
    assert proc.returncode == 2 and one_line(err), err
    assert "A3C worker" in err and "died (signal 9)" in err
    # It stops, not runs on for 100,000 episodes: the rest is the other worker's last update
    # and the checkpoint (11 s on a loaded 2-core machine). That the death is noticed
    # within the 0.5 s poll is the next test's, without wall-clock noise.
    assert stopped < 30, stopped
    done = load_checkpoint(run)["progress"]["episodes"]
    assert episodes_in(run) == list(range(1, done + 1))


def test_a_dead_worker_is_noticed_within_the_poll_interval(monkeypatch):
    from mjpid.learning import a3c
    from mjpid.learning.run_folder import RunState

    config = small(algo="a3c", workers=2, episodes=300, episode_seconds=0.5)
    nets = AgentNets(config.agent.hidden)
    state = RunState(
        config=config,
        design=CascadeDesign.load(),
        nets=nets,
        optimizer=a3c.make_shared_optimizer(nets, config),
    )
    reported, killed, noticed = [], [], []

    def log(worker, metrics):
        reported.append(time.monotonic())
        if len(reported) == 10:
            victim = next(
                p for p in multiprocessing.active_children() if p.name == "mjpid-a3c-worker-0"
            )
            os.kill(victim.pid, signal.SIGKILL)
            killed.append(time.monotonic())

    def spy(*args):
        noticed.append(time.monotonic())
        original(*args)

    original = a3c._raise_for_dead_worker
    monkeypatch.setattr(a3c, "_raise_for_dead_worker", spy)
    with pytest.raises(TrainingError, match="A3C worker 0 died"):
        a3c.train_a3c(state, log=log, checkpoint=lambda: None, should_stop=lambda: False)
    gaps = np.diff(reported[2:10])
    assert np.median(gaps) < a3c.POLL_S / 2  # the queue is never idle for a whole poll
    print(
        f"noticed {noticed[0] - killed[0]:.3f} s after the kill; reports every {np.median(gaps):.3f} s"
    )
    assert noticed[0] - killed[0] <= a3c.POLL_S + 0.2


def _hold_forever(lock, ready) -> None:
    lock.acquire()
    ready.set()
    time.sleep(600)


def test_a_lock_whose_holder_was_killed_does_not_hang_the_others():
    # A worker killed inside an optimiser step never releases the shared lock: the
    # others (and the main process, to checkpoint) wait for it in POLL_S slices, asking
    # each time whether to give up, instead of blocking forever.
    from mjpid.learning.a3c import POLL_S, holding

    ctx = multiprocessing.get_context("spawn")
    lock, ready = ctx.Lock(), ctx.Event()
    holder = ctx.Process(target=_hold_forever, args=(lock, ready), daemon=True)
    holder.start()
    assert ready.wait(60), "the holder did not start"
    holder.kill()
    holder.join(10)
    asked = []

    def give_up():
        asked.append(time.monotonic())
        if len(asked) == 2:
            raise TrainingError("stop waiting")

    t0 = time.monotonic()
    with pytest.raises(TrainingError, match="stop waiting"), holding(lock, give_up):
        pytest.fail("the lock of a dead process was taken")
    assert asked[0] - t0 == pytest.approx(POLL_S, abs=0.2)
    assert asked[1] - asked[0] == pytest.approx(POLL_S, abs=0.2)


def test_two_trains_into_one_folder_at_once(tmp_path):
    run = tmp_path / "run"
    args = ("--algo", "a2c", "--workers", "1", "--episodes", "1000", "--seconds", "1")
    procs = {seed: start(run, *args, "--seed", str(seed)) for seed in (1, 2)}  # at once
    try:
        loser = wait_until(
            lambda: next((s for s, p in procs.items() if p.poll() is not None), None), 120
        )
        assert loser, "neither train was refused"
        winner = 3 - loser
        _, err = procs[loser].communicate(timeout=10)
        assert procs[loser].returncode == 2 and one_line(err), err
        assert f"{run} is in use by another mjpid train (pid {procs[winner].pid})" in err
        assert wait_until(lambda: logged(run) >= 2, 120), "the other train did not go on"
        procs[winner].send_signal(signal.SIGTERM)
        _, err = procs[winner].communicate(timeout=60)
        assert procs[winner].returncode == 143, err
    finally:
        for p in procs.values():
            p.kill()
    assert json.loads((run / "config.json").read_text())["train"]["seed"] == winner
    done = load_checkpoint(run)["progress"]["episodes"]
    assert episodes_in(run) == list(range(1, done + 1))  # one run's episodes, each once
