"""The Ray engine end to end on a local Ray instance (2 CPUs, started once for the module
and shut down after it): A3C workers as actors learn, checkpoint, fly, stop on Ctrl-C,
resume and outlive a killed actor; sweeps as Ray tasks give the runs one by one would."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import torch

from mjpid.errors import TrainingError
from mjpid.learning.checkpoint import load_checkpoint
from mjpid.learning.config import TrainConfig
from mjpid.learning.ray_engine import ACTOR_PREFIX
from mjpid.learning.train import RunJob, config_from_args, saved_config, train, train_runs

ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'mjpid[ray]')")

pytestmark = pytest.mark.slow

TIMING_KEYS = ("charts/wall_s", "charts/realtime_factor", "charts/elapsed_s")


@pytest.fixture(scope="module")
def cluster():
    """The address of a local Ray instance with 2 CPUs (this process is its driver), started
    with SIGINT ignored, as a driver started in the background (`nohup ... &`, a shell
    without job control, perhaps CI) starts it: its workers inherit that."""
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        context = ray.init(num_cpus=2, include_dashboard=False, logging_level="warning")
    finally:
        signal.signal(signal.SIGINT, previous)
    try:
        yield context.address_info["address"]
    finally:
        ray.shutdown()


def a3c(**kw) -> TrainConfig:
    data = {"algo": "a3c", "workers": 2, "episodes": 8, "episode_seconds": 5.0, "seed": 0}
    data.update(kw)
    return TrainConfig.from_dict({**data, "agent": {"objective": "paper"}})


def metrics(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def _wait_for(predicate, timeout: float):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.2)
    return None


def _mjpid(*args, **kw):
    return subprocess.run(
        [sys.executable, "-m", "mjpid.cli", *args], capture_output=True, text=True, **kw
    )


def _worker_actors() -> list[str]:
    return [
        a["name"] for a in ray.util.list_named_actors(all_namespaces=True)
        if a["name"].startswith(ACTOR_PREFIX)
    ]  # fmt: skip


def test_two_worker_actors_lower_the_loss_and_count_every_update(cluster, tmp_path):
    run = tmp_path / "run"
    state = train(a3c(), run, progress=False, engine="ray")
    lines = metrics(run)
    assert [m["episode"] for m in lines] == list(range(1, 9))
    assert {m["worker"] for m in lines} <= {0, 1}  # asynchronous: the scheduler's choice
    first = sum(m["losses/total"] for m in lines[:2]) / 2
    last = sum(m["losses/total"] for m in lines[-2:]) / 2
    assert last < 0.5 * first, (first, last)  # as the mp engine's test
    assert state.updates == lines[-1]["charts/updates_total"] == 80  # 8 x 500 steps / L = 50
    payload = load_checkpoint(run)
    assert payload["progress"]["episodes"] == 8 and payload["progress"]["updates"] == 80
    assert _wait_for(lambda: not _worker_actors(), 10), _worker_actors()  # all killed


def test_ctrl_c_saves_a_checkpoint_that_eval_flies_and_resume_continues(cluster, tmp_path):
    run = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "mjpid.cli", "train", "--engine", "ray", "--address", cluster,
         "--workers", "2", "--episodes", "400", "--seconds", "2", "--out", str(run), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        started = _wait_for(
            lambda: (run / "metrics.jsonl").exists() and len(metrics(run)) >= 2, 120
        )
        assert started, "no episode in 120 s"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "--resume" in err
    done = load_checkpoint(run)["progress"]["episodes"]
    assert done >= 2 and done == len(metrics(run))
    flown = _mjpid("eval", "--controller", str(run), "--task", "square", "--seconds", "2")
    assert flown.returncode == 0, flown.stderr
    assert "rmse" in flown.stdout.lower()
    # Resume on Ray (in this process, the connection already open): the count goes on.
    more = config_from_args(saved_config(run), episodes=done + 2)
    train(more, run, resume=True, progress=False, engine="ray")
    assert [m["episode"] for m in metrics(run)] == list(range(1, done + 3))
    assert load_checkpoint(run)["progress"]["episodes"] == done + 2


def test_workers_of_e_envs_on_ray_train_as_on_mp_and_resume(cluster, tmp_path):
    """One worker of E = 2 lockstep environments: the Ray run gives the mp run's
    networks, optimiser and metrics bit for bit (one worker: nothing asynchronous);
    then two such workers on Ray count every episode of their rounds, and resume."""
    one = a3c(workers=1, envs=2, episodes=4, episode_seconds=2.0)
    train(one, tmp_path / "mp", progress=False)
    train(one, tmp_path / "ray", progress=False, engine="ray")
    a, b = load_checkpoint(tmp_path / "mp"), load_checkpoint(tmp_path / "ray")
    assert a["progress"]["updates"] == b["progress"]["updates"] == 8  # 2 rounds x 200 / 50
    for name, value in a["nets"].items():
        assert torch.equal(value, b["nets"][name]), name
    assert _stripped(tmp_path / "mp") == _stripped(tmp_path / "ray")

    run = tmp_path / "two"
    state = train(a3c(envs=2, episodes=6, episode_seconds=2.0), run, progress=False, engine="ray")
    lines = metrics(run)
    assert [m["episode"] for m in lines] == list(range(1, 7))
    assert {m["worker"] for m in lines} <= {0, 1}
    assert state.updates == lines[-1]["charts/updates_total"] == 12  # 3 rounds of 2
    more = config_from_args(saved_config(run), episodes=8)
    train(more, run, resume=True, progress=False, engine="ray")
    assert [m["episode"] for m in metrics(run)] == list(range(1, 9))
    progress = load_checkpoint(run)["progress"]
    assert progress["episodes"] == 8 and progress["updates"] == 16
    assert _wait_for(lambda: not _worker_actors(), 10), _worker_actors()


def _train_and_kill_one_worker(run: Path, max_restarts: int):
    """Train in a thread; once an episode is logged, ray.kill one worker actor. Returns
    (state or the exception raised, names of the actors killed)."""
    out: dict = {}

    def target():
        try:
            config = a3c(episodes=8, episode_seconds=3.0)
            out["result"] = train(
                config, run, progress=False, engine="ray", max_restarts=max_restarts
            )
        except Exception as exc:
            out["result"] = exc

    thread = threading.Thread(target=target)
    thread.start()
    try:
        assert _wait_for(lambda: (run / "metrics.jsonl").exists(), 120), "no episode in 120 s"
        names = _wait_for(_worker_actors, 10)
        assert names, "no worker actor to kill"
        victim = sorted(names)[0]
        ray.kill(ray.get_actor(victim, namespace=_namespace_of(victim)))
    finally:
        thread.join(timeout=180)
    assert not thread.is_alive(), "the run hung after a worker actor was killed"
    return out["result"], victim


def _namespace_of(name: str) -> str:
    for actor in ray.util.list_named_actors(all_namespaces=True):
        if actor["name"] == name:
            return actor["namespace"]
    raise AssertionError(f"no actor {name}")


def test_a_killed_worker_actor_is_replaced_and_the_run_completes(cluster, tmp_path, capfd):
    state, victim = _train_and_kill_one_worker(tmp_path / "run", max_restarts=1)
    assert not isinstance(state, BaseException), state
    err = capfd.readouterr().err
    worker = victim.rsplit("-w", 1)[1].split("-")[0]
    assert f"A3C worker {worker} lost (" in err and "restart 1 of 1" in err
    lines = metrics(tmp_path / "run")
    assert [m["episode"] for m in lines] == list(range(1, 9))  # the lost episode flown again
    assert state.episodes == 8 and load_checkpoint(tmp_path / "run")["progress"]["episodes"] == 8


def test_a_killed_worker_actor_past_the_restart_budget_ends_the_run_in_one_line(cluster, tmp_path):
    result, _ = _train_and_kill_one_worker(tmp_path / "run", max_restarts=0)
    assert isinstance(result, TrainingError), result
    assert "restart(s) (--max-restarts)" in str(result) and "\n" not in str(result)
    assert load_checkpoint(tmp_path / "run")["progress"]["episodes"] >= 1  # what it learned is kept


def _stripped(run: Path) -> list[dict]:
    return [{k: v for k, v in m.items() if k not in TIMING_KEYS} for m in metrics(run)]


def test_a_sweep_on_ray_gives_the_runs_one_by_one_would(cluster, tmp_path):
    a2c = [
        TrainConfig(algo="a2c", workers=w, episodes=2, episode_seconds=2.0, seed=s)
        for w, s in ((1, 3), (2, 4))
    ]
    configs = [*a2c, a3c(episodes=2, episode_seconds=2.0)]
    one_by_one = [RunJob(c, tmp_path / "seq" / f"r{k}") for k, c in enumerate(configs)]
    swept = [RunJob(c, tmp_path / "ray" / f"r{k}") for k, c in enumerate(configs)]
    seen = []
    for job in one_by_one:
        train(job.config, job.folder, progress=False)
    figures = train_runs(swept, engine="ray", on_done=lambda k, f: seen.append(k))
    assert sorted(seen) == [0, 1, 2]
    for k, (a, b) in enumerate(zip(one_by_one, swept, strict=True)):
        ca, cb = load_checkpoint(a.folder), load_checkpoint(b.folder)
        assert figures[k]["episodes"] == ca["progress"]["episodes"] == cb["progress"]["episodes"]
        assert figures[k]["updates"] == ca["progress"]["updates"] == cb["progress"]["updates"]
        if a.config.algo == "a2c":  # bit for bit: weights, optimiser moments, every metric
            for name, value in ca["nets"].items():
                assert torch.equal(value, cb["nets"][name]), name
            assert _stripped(a.folder) == _stripped(b.folder)
            moments = [s["exp_avg_sq"] for s in ca["optimizer"]["state"].values()]
            others = [s["exp_avg_sq"] for s in cb["optimizer"]["state"].values()]
            assert all(torch.equal(x, y) for x, y in zip(moments, others, strict=True))
    assert not torch.equal(
        load_checkpoint(swept[0].folder)["nets"]["actor.mlp.out.weight"],
        load_checkpoint(swept[1].folder)["nets"]["actor.mlp.out.weight"],
    )  # the runs differ from each other: the comparison can fail


def test_matrix_on_ray_flies_the_same_episodes_as_the_process_pool(cluster, tmp_path):
    from mjpid.apps.matrix import run_matrices

    common = {
        "controllers": ["pid", "pid_dob"],
        "scenarios": ["payload_60_step"],
        "tasks": ["hover"],
        "seeds": 2,
        "seconds": 3.0,
        "backends": ["mujoco"],
    }
    run_matrices(out=tmp_path / "mp", workers=2, **common)
    run_matrices(out=tmp_path / "ray", engine="ray", **common)

    def runs(folder):
        data = json.loads((folder / "matrix.json").read_text())
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in data["runs"]], data["cells"]

    (mp_runs, mp_cells), (ray_runs, ray_cells) = runs(tmp_path / "mp"), runs(tmp_path / "ray")
    assert len(mp_runs) == 4 and mp_runs == ray_runs
    assert mp_cells == ray_cells
    assert os.path.exists(tmp_path / "ray" / "matrix.png")


def test_work_the_cluster_cannot_place_is_refused_in_one_line_not_left_waiting(cluster, tmp_path):
    from mjpid.errors import ConfigError
    from mjpid.learning.ray_engine import map_tasks

    with pytest.raises(ConfigError, match="3 workers needs one") as refused:
        train(a3c(workers=3, episodes=3), tmp_path / "run", progress=False, engine="ray")
    assert "the Ray cluster has 2 CPU(s)" in str(refused.value)
    with pytest.raises(ConfigError, match="a job needs 3 CPUs and the Ray cluster has 2"):
        map_tasks(abs, [-1, -2], cpus=[1, 3])
    assert map_tasks(abs, [-1, -2]) == [1, 2]  # and what fits runs, results in job order


def _saving_sleeper():
    """A sweep job for the stop tests: job(PATH) writes PATH.started, then sleeps for two
    minutes and writes "saved" to PATH on its way out, however it ends (as a run saves its
    checkpoint); job(None) returns at once. Made here so that Ray ships it by value."""

    def job(path):
        import time
        from pathlib import Path

        if path is None:
            return None
        Path(path + ".started").write_text("")
        try:
            for _ in range(1200):  # Ray's interrupt lands between bytecodes, as in training
                time.sleep(0.1)
        finally:
            Path(path).write_text("saved")

    return job


def test_a_sweep_left_early_lets_its_running_tasks_save_on_the_way_out(cluster, tmp_path):
    """The driver leaving map_tasks (an error, Ctrl-C) interrupts the tasks still running as
    Ctrl-C interrupts a run, so their `finally` (a run's checkpoint) runs; Ray's forced
    cancel alone would kill their processes first. The workers ignore SIGINT (`cluster`),
    which would make the interrupt do nothing if the task did not take it back."""
    from mjpid.learning.ray_engine import map_tasks

    job = _saving_sleeper()
    saved = tmp_path / "run"

    def leave(k, result):  # the quick job is back: leave once the slow one is running
        assert _wait_for(lambda: Path(f"{saved}.started").exists(), 60)
        raise RuntimeError("left early")

    t0 = time.monotonic()
    with pytest.raises(RuntimeError, match="left early"):
        map_tasks(job, [None, str(saved)], on_result=leave)
    assert saved.read_text() == "saved"
    assert time.monotonic() - t0 < 100  # interrupted, not slept out


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_stop_signal_during_a_sweep_stops_it_as_outside_ray_and_the_tasks_save(
    cluster, tmp_path, signum
):
    """SIGTERM (under `stop_signals_raise`, as the study and the matrix run) or Ctrl-C while
    the driver waits on its tasks raises Stopped / KeyboardInterrupt in the driver, not a
    SystemError out of Ray's wait, and the running tasks save on the way out."""
    from mjpid.learning.ray_engine import map_tasks
    from mjpid.stopping import Stopped, stop_signals_raise

    job = _saving_sleeper()
    saved = tmp_path / "run"

    def send():
        if _wait_for(lambda: Path(f"{saved}.started").exists(), 60):
            os.kill(os.getpid(), signum)

    threading.Thread(target=send, daemon=True).start()
    expected = Stopped if signum == signal.SIGTERM else KeyboardInterrupt
    # Ctrl-C as in a terminal, whether or not pytest was started with SIGINT ignored
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(expected), stop_signals_raise():
            map_tasks(job, [str(saved)])
    finally:
        signal.signal(signal.SIGINT, previous)
    assert saved.read_text() == "saved"
