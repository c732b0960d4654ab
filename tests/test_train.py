"""Training runs end to end: A2C determinism, A3C learning and failure handling, run
folders, resume, Ctrl-C, corrupt checkpoints, and flying a checkpoint."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from mjpid.control import CascadeDesign
from mjpid.errors import CheckpointError, ConfigError, TrainingError
from mjpid.learning.a3c import make_shared_optimizer, train_a3c
from mjpid.learning.checkpoint import load_checkpoint, read_payload, write_payload
from mjpid.learning.config import TrainConfig
from mjpid.learning.nets import AgentNets
from mjpid.learning.run_folder import RunState
from mjpid.learning.train import train

TIMING_KEYS = ("charts/wall_s", "charts/realtime_factor", "charts/elapsed_s")


def small(**kw) -> TrainConfig:
    base = {
        "algo": "a2c",
        "workers": 2,
        "episodes": 2,
        "episode_seconds": 2.0,
        "task": "square",
        "seed": 3,
    }
    base.update(kw)
    return TrainConfig(**base)


def metrics(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def _mjpid(*args, **kw):
    return subprocess.run(
        [sys.executable, "-m", "mjpid.cli", *args], capture_output=True, text=True, **kw
    )


def test_a2c_is_bit_for_bit_deterministic(tmp_path):
    a = train(small(), tmp_path / "a", progress=False)
    b = train(small(), tmp_path / "b", progress=False)
    for (name, x), y in zip(a.nets.state_dict().items(), b.nets.state_dict().values(), strict=True):
        assert torch.equal(x, y), name
    strip = [{k: v for k, v in m.items() if k not in TIMING_KEYS} for m in metrics(tmp_path / "a")]
    assert strip == [
        {k: v for k, v in m.items() if k not in TIMING_KEYS} for m in metrics(tmp_path / "b")
    ]
    c = train(small(seed=4), tmp_path / "c", progress=False)
    assert not torch.equal(
        a.nets.state_dict()["actor.mlp.out.weight"], c.nets.state_dict()["actor.mlp.out.weight"]
    )


def test_run_folder_holds_config_metrics_and_checkpoint(tmp_path):
    state = train(small(episodes=3, workers=2), tmp_path / "run", progress=False)
    run = tmp_path / "run"
    config = json.loads((run / "config.json").read_text())
    assert config["train"]["algo"] == "a2c" and config["train"]["episodes"] == 3
    assert "roll_pitch" in config["static_pid"]
    lines = metrics(run)
    assert [m["episode"] for m in lines] == [1, 2, 3]
    assert sorted({m["worker"] for m in lines}) == [0, 1]
    for key in (
        "reward/roll",
        "losses/actor/z",
        "losses/critic/yaw",
        "losses/total/pitch",
        "gains/roll/kp",
        "charts/rmse_xyz",
    ):
        assert key in lines[0], key
    payload = load_checkpoint(run)
    assert payload["progress"]["episodes"] == 3
    assert payload["progress"]["updates"] == state.updates > 0


def test_short_a3c_run_with_two_workers_lowers_the_loss(tmp_path):
    config = small(
        algo="a3c", workers=2, episodes=8, episode_seconds=5.0, seed=0, agent={"objective": "paper"}
    )
    config = TrainConfig.from_dict({**config.to_dict(), "agent": {"objective": "paper"}})
    state = train(config, tmp_path / "a3c", progress=False)
    lines = metrics(tmp_path / "a3c")
    # A3C is asynchronous: which worker flies which episode is the scheduler's choice.
    assert len(lines) == 8 and {m["worker"] for m in lines} <= {0, 1}
    first = sum(m["losses/total"] for m in lines[:2]) / 2
    last = sum(m["losses/total"] for m in lines[-2:]) / 2
    assert last < 0.5 * first  # measured: 974 -> 198
    assert state.updates == lines[-1]["charts/updates_total"] == 80  # 8 x 500 steps / L = 50
    # The shared optimiser's step count is the number of updates.
    assert load_checkpoint(tmp_path / "a3c")["progress"]["updates"] == 80


def test_a3c_worker_exception_stops_the_run_with_its_traceback(tmp_path):
    config = small(algo="a3c", workers=2, task="no_such_task")
    nets = AgentNets(config.agent.hidden)
    state = RunState(
        config=config,
        design=CascadeDesign.load(),
        nets=nets,
        optimizer=make_shared_optimizer(nets, config),
    )
    t0 = time.time()
    with pytest.raises(TrainingError, match="unknown task 'no_such_task'") as info:
        train_a3c(state, log=lambda *a: None, checkpoint=lambda: None, should_stop=lambda: False)
    assert "Traceback" in str(info.value)
    assert time.time() - t0 < 60


def _spawned_workers(parent: int) -> list[int]:
    out = subprocess.run(
        ["pgrep", "-P", str(parent)], capture_output=True, text=True
    ).stdout.split()
    pids = []
    for pid in out:
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        if "spawn_main" in cmd:
            pids.append(int(pid))
    return pids


def _wait_for(predicate, timeout):
    end = time.time() + timeout
    while time.time() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.2)
    return None


def _start_training(run: Path, *extra):
    return subprocess.Popen(
        [sys.executable, "-m", "mjpid.cli", "train", "--algo", "a3c", "--workers", "2", "--episodes", "400",
         "--seconds", "2", "--out", str(run), "--quiet", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip


@pytest.mark.slow  # > 10 s: make test-slow (CI runs it)
def test_killed_a3c_worker_ends_the_run_with_an_error_not_a_hang(tmp_path):
    proc = _start_training(tmp_path / "run")
    try:
        workers = _wait_for(
            lambda: len(_spawned_workers(proc.pid)) == 2 and _spawned_workers(proc.pid), 90
        )
        assert workers, "workers did not start"
        _wait_for(lambda: (tmp_path / "run" / "metrics.jsonl").exists(), 90)
        os.kill(workers[0], signal.SIGKILL)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 2
    assert "died (signal 9)" in err
    assert len(err.strip().splitlines()) == 1
    assert load_checkpoint(tmp_path / "run")["progress"]["episodes"] >= 1  # what it learned is kept


@pytest.mark.slow  # > 10 s: make test-slow (CI runs it)
def test_ctrl_c_saves_a_checkpoint_that_resume_continues(tmp_path):
    run = tmp_path / "run"
    proc = _start_training(run)
    try:
        assert _wait_for(lambda: (run / "metrics.jsonl").exists() and len(metrics(run)) >= 2, 120)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130
    assert "--resume" in err
    done = load_checkpoint(run)["progress"]["episodes"]
    assert done >= 2 and done == len(metrics(run))
    # Resume and finish a few more: the episode count continues.
    r = _mjpid(
        "train",
        "--algo",
        "a3c",
        "--workers",
        "2",
        "--episodes",
        str(done + 2),
        "--seconds",
        "2",
        "--out",
        str(run),
        "--resume",
        "--quiet",
    )
    assert r.returncode == 0, r.stderr
    episodes = [m["episode"] for m in metrics(run)]
    assert episodes == list(range(1, done + 3))
    assert load_checkpoint(run)["progress"]["episodes"] == done + 2


def test_an_episode_whose_log_line_fails_is_not_counted_so_the_run_resumes(tmp_path, monkeypatch):
    """An error while logging episode 3 (here: writing its line) ends the run with that
    error; the checkpoint written on the way out counts the two logged episodes, so the
    log and the checkpoint agree and the run resumes (before, it counted three)."""
    from mjpid.learning.run_folder import RunFolder

    real = RunFolder.append_metrics
    calls = []

    def failing(self, line):
        calls.append(line["episode"])
        if len(calls) == 3:
            raise OSError("disk full")
        real(self, line)

    monkeypatch.setattr(RunFolder, "append_metrics", failing)
    run = tmp_path / "run"
    config = small(workers=1, episodes=4, episode_seconds=1.0, checkpoint_every=10)
    with pytest.raises(OSError, match="disk full"):
        train(config, run, progress=False)
    assert load_checkpoint(run)["progress"]["episodes"] == 2 == len(metrics(run))
    monkeypatch.setattr(RunFolder, "append_metrics", real)
    train(config, run, resume=True, progress=False)
    assert [m["episode"] for m in metrics(run)] == [1, 2, 3, 4]
    sims = [m["charts/sim_seconds_total"] for m in metrics(run)]
    assert sims == pytest.approx([1.0, 2.0, 3.0, 4.0])  # the failed episode's time not counted


def test_resume_refuses_a_changed_config_and_an_existing_run(tmp_path):
    run = tmp_path / "run"
    train(small(), run, progress=False)
    with pytest.raises(ConfigError, match="already holds a run"):
        train(small(), run, progress=False)
    with pytest.raises(CheckpointError, match=r"different config .*objective"):
        other = TrainConfig.from_dict(
            {**small(episodes=4).to_dict(), "agent": {"objective": "paper"}}
        )
        train(other, run, resume=True, progress=False)
    with pytest.raises(ConfigError, match="already has 2 episodes"):
        train(small(), run, resume=True, progress=False)
    state = train(small(episodes=4), run, resume=True, progress=False)
    assert state.episodes == 4
    assert [m["episode"] for m in metrics(run)] == [1, 2, 3, 4]


def test_corrupt_or_foreign_checkpoints_are_refused(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="corrupt or unreadable"):
        load_checkpoint(bad)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    with pytest.raises(CheckpointError, match="not an mjpid checkpoint"):
        load_checkpoint(foreign)
    run = tmp_path / "run"
    train(small(), run, progress=False)
    payload, _ = read_payload(run / "checkpoint.pt")
    payload["nets"]["tuner.mlp.out.weight"] = torch.zeros(2, 2, dtype=torch.float64)
    write_payload(tmp_path / "mismatch.pt", payload)  # intact checksum, wrong shapes
    r = _mjpid("eval", "--controller", str(tmp_path / "mismatch.pt"), "--seconds", "1")
    assert (
        r.returncode == 2 and "do not match" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    )
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes((run / "checkpoint.pt").read_bytes()[:500])
    r = _mjpid("eval", "--controller", str(truncated), "--seconds", "1")
    assert r.returncode == 2 and "corrupt or unreadable" in r.stderr
    # A run whose checkpoint was cut short (a crash mid-copy) is refused on resume.
    (run / "checkpoint.pt").write_bytes(truncated.read_bytes())
    with pytest.raises(CheckpointError, match="corrupt or unreadable"):
        train(small(episodes=3), run, resume=True, progress=False)


def test_bad_train_arguments_are_one_line_errors(tmp_path, capsys):
    from mjpid import cli

    # in this process (each subprocess would spend seconds importing torch) ...
    for args, needle in (
        (("--episodes", "0"), "episodes must be >= 1"),
        (("--task", "nope"), "unknown task 'nope'"),
        (("--config", str(tmp_path / "missing.json")), "config file not found"),
    ):
        assert cli.main(["train", "--out", str(tmp_path / "x"), *args]) == 2, args
        err = capsys.readouterr().err
        assert needle in err and len(err.strip().splitlines()) == 1, err
    # ... and once as the command itself
    r = _mjpid("train", "--out", str(tmp_path / "x"), "--workers", "0")
    assert r.returncode == 2
    assert "workers must be >= 1" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


@pytest.mark.slow  # > 10 s: make test-slow (CI runs it)
def test_a_checkpoint_flies_frozen_online_and_on_the_analytic_backends(tmp_path):
    run = tmp_path / "run"
    train(small(episodes=2, episode_seconds=3.0), run, progress=False)
    for extra in ((), ("--online",), ("--backend", "eq1"), ("--backend", "rigid_body")):
        out = tmp_path / "eval.json"
        r = _mjpid(
            "eval",
            "--task",
            "square",
            "--controller",
            str(run),
            "--seconds",
            "5",
            "--json",
            str(out),
            *extra,
        )
        assert r.returncode == 0, r.stderr
        result = json.loads(out.read_text())
        assert result["crashed"] is False
        assert result["learning"] == ("online" if "--online" in extra else "frozen")
        assert result["controller"].startswith("a2c-pid")
