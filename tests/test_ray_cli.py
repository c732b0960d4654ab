"""The Ray engine without starting Ray: the one-line errors of --engine / --address (and
the install hint where Ray is missing), and the worker actor's message protocol driven
in-process against the `mp` engine's update."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest
import torch

from mjpid import cli
from mjpid.control import CascadeDesign
from mjpid.learning import ray_engine
from mjpid.learning.a3c import A3CWorker, apply_gradients, make_shared_optimizer, pull_weights
from mjpid.learning.config import TrainConfig
from mjpid.learning.nets import AgentNets


def _one_line_error(capsys, argv) -> str:
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    return err


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["train", "--engine", "ray", "--out", "r"], "pip install 'mjpid[ray]'"),
        (["matrix", "--engine", "ray", "--out", "m"], "pip install 'mjpid[ray]'"),
    ],
)
def test_engine_ray_without_ray_says_how_to_install_it(capsys, monkeypatch, tmp_path, argv, needle):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    monkeypatch.chdir(tmp_path)
    err = _one_line_error(capsys, argv)
    assert err.startswith(f"mjpid {argv[0]}: error: --engine ray needs Ray") and needle in err
    assert not (tmp_path / "r").exists() and not (tmp_path / "m").exists()


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["train", "--address", "10.0.0.1:6379", "--out", "r"], "--address names a Ray cluster"),
        (["matrix", "--address", "auto", "--out", "m"], "--address names a Ray cluster"),
        (["train", "--engine", "ray", "--algo", "a2c", "--out", "r"], "A2C steps its environments"),
        (["train", "--engine", "ray", "--max-restarts", "-1", "--out", "r"], "--max-restarts"),
    ],
)
def test_bad_engine_arguments_are_one_line_errors(capsys, monkeypatch, tmp_path, argv, needle):
    monkeypatch.chdir(tmp_path)
    err = _one_line_error(capsys, argv)
    assert needle in err
    assert not (tmp_path / "r" / "checkpoint.pt").exists()


def test_flat_gradients_and_weights_round_trip_in_parameter_order():
    torch.manual_seed(0)
    nets = AgentNets((4,))
    for k, p in enumerate(nets.parameters()):
        p.grad = None if k == 1 else torch.randn_like(p)
    flat = ray_engine.flat_gradients(nets)
    assert flat.dtype == np.float64 and flat.size == sum(p.numel() for p in nets.parameters())
    for k, (p, g) in enumerate(
        zip(nets.parameters(), ray_engine.unflatten(nets, flat), strict=True)
    ):
        assert torch.equal(g, torch.zeros_like(p) if k == 1 else p.grad)
    other = AgentNets((4,))
    ray_engine.load_flat(other, ray_engine.flat_weights(nets))
    for a, b in zip(nets.parameters(), other.parameters(), strict=True):
        assert torch.equal(a, b)
    with pytest.raises(Exception, match="sent 3 values"):
        ray_engine.unflatten(nets, np.zeros(3))


def _fresh(config):
    """The global nets and optimiser both engines start from (seeded)."""
    torch.manual_seed(1)
    nets = AgentNets.for_config(config.agent)
    return nets, make_shared_optimizer(nets, config)


def _mp_exchange(mp_nets, mp_opt):
    """The mp engine's in-process exchange of a worker's local nets with the global ones."""

    def exchange(local):
        apply_gradients(mp_nets, mp_opt, [p.grad for p in local.parameters()])
        pull_weights(local, mp_nets)

    return exchange


def test_worker_actor_protocol_gives_the_mp_engines_update_bit_for_bit():
    """One worker's episode through the actor's messages (claim, gradient ... claim),
    applied by a driver as `train_ray` does, against the same worker flown with the `mp`
    engine's exchange: the same global weights and optimiser steps, bit for bit."""
    config = TrainConfig(algo="a3c", workers=1, episodes=1, episode_seconds=1.0, seed=5)
    design = CascadeDesign.load()

    # mp: the worker's local nets exchange with the global ones in-process.
    mp_nets, mp_opt = _fresh(config)
    worker = A3CWorker(0, config, design, first_episode=0)
    pull_weights(worker.local, mp_nets)

    exchange = _mp_exchange(mp_nets, mp_opt)
    mp_summary = worker.episode(exchange)

    # ray: the actor class driven by hand, as the driver does.
    nets, opt = _fresh(config)
    actor = ray_engine.WorkerActor(0, config, design, 0, ray_engine.flat_weights(nets))
    kinds = []
    message = actor.start()
    while True:
        kind, payload = message
        kinds.append(kind)
        if kind == "gradient":
            apply_gradients(nets, opt, ray_engine.unflatten(nets, payload))
            message = actor.reply(ray_engine.flat_weights(nets))
        elif kind == "claim":
            summaries = payload
            message = actor.reply(1 if payload is None else 0)  # one episode
        else:
            break
    assert kinds == ["claim", "gradient", "gradient", "claim", "done"]  # 100 steps, L = 50
    for a, b in zip(mp_nets.parameters(), nets.parameters(), strict=True):
        assert torch.equal(a, b)
    assert mp_opt.steps() == opt.steps() == [2] * len(opt.steps())
    assert [s["losses/total"] for s in summaries] == [mp_summary["losses/total"]]


def test_worker_actor_with_e_envs_flies_the_mp_engines_round_bit_for_bit():
    """A worker of E = 3 environments through the actor's messages, granted 3 then 2
    episodes (two lockstep rounds, updates over all its environments), against the
    same worker's rounds with the `mp` engine's exchange: the same global weights,
    optimiser steps and episode summaries, bit for bit."""
    config = TrainConfig(algo="a3c", workers=2, envs=3, episodes=5, episode_seconds=1.0, seed=5)
    design = CascadeDesign.load()

    mp_nets, mp_opt = _fresh(config)
    worker = A3CWorker(1, config, design, first_episode=0, nthread=0)
    pull_weights(worker.local, mp_nets)

    exchange = _mp_exchange(mp_nets, mp_opt)
    mp_rounds = [worker.episodes(exchange, 3), worker.episodes(exchange, 2)]

    nets, opt = _fresh(config)
    actor = ray_engine.WorkerActor(1, config, design, 0, ray_engine.flat_weights(nets))
    grants, rounds, gradients = [3, 2, 0], [], 0
    message = actor.start()
    while message[0] != "done":
        kind, payload = message
        assert kind != "error", payload
        if kind == "gradient":
            gradients += 1
            apply_gradients(nets, opt, ray_engine.unflatten(nets, payload))
            message = actor.reply(ray_engine.flat_weights(nets))
        else:  # claim
            if payload is not None:
                rounds.append(payload)
            message = actor.reply(grants.pop(0))
    assert [len(r) for r in rounds] == [3, 2] and not grants
    # each update is over the round's environments: 100 steps, L = 50 -> 2 per round
    assert gradients == 4 and opt.steps() == mp_opt.steps() == [4] * len(opt.steps())
    for a, b in zip(mp_nets.parameters(), nets.parameters(), strict=True):
        assert torch.equal(a, b)
    timing = ("charts/wall_s", "charts/realtime_factor", "charts/elapsed_s")

    def untimed(r):
        return [{k: v for k, v in s.items() if k not in timing} for s in r]

    assert [untimed(r) for r in rounds] == [untimed(r) for r in mp_rounds]
    assert len({s["charts/rmse_xyz"] for s in rounds[0]}) == 3  # three different episodes


def test_a_worker_actor_that_raises_sends_its_traceback():
    config = TrainConfig(algo="a3c", workers=1, episodes=1, episode_seconds=1.0, seed=5)
    nets = AgentNets.for_config(config.agent)
    actor = ray_engine.WorkerActor(
        0, config, CascadeDesign.load(), 0, ray_engine.flat_weights(nets)
    )
    assert actor.start() == ("claim", None)
    kind, _ = actor.reply(1)
    assert kind == "gradient"
    kind, payload = actor.reply(np.zeros(3))  # weights that do not fit: the worker raises
    assert kind == "error"
    assert "Traceback" in payload and "sent 3 values for" in payload


def test_a_cluster_address_nothing_answers_at_is_refused_before_the_folder_is_made(
    capsys, monkeypatch, tmp_path
):
    pytest.importorskip("ray", reason="ray is not installed (pip install 'mjpid[ray]')")
    monkeypatch.chdir(tmp_path)
    argv = ["train", "--engine", "ray", "--address", "127.0.0.1:1", "--out", "r"]
    err = _one_line_error(capsys, argv)
    assert "no Ray cluster answers at 127.0.0.1:1" in err and "ray start --head" in err
    assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_a_local_ray_instances_workers_run_at_the_drivers_niceness(tmp_path):
    """Ray makes its workers 15 nicer than the driver by default; `connected` starts a local
    instance whose tasks run at the driver's niceness, and leaves the environment as it was."""
    import subprocess

    pytest.importorskip("ray", reason="ray is not installed (pip install 'mjpid[ray]')")
    script = (
        "import os\n"
        "from mjpid.learning.ray_engine import connected\n"
        "os.nice(3)\n"
        "with connected(num_cpus=1) as ray:\n"
        "    task = ray.remote(lambda: os.nice(0))\n"
        "    print(os.nice(0), ray.get(task.remote()), 'RAY_worker_niceness' in os.environ)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "RAY_worker_niceness"}
    r = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120
    )
    driver, worker, leaked = r.stdout.split()[-3:]
    assert worker == driver and int(driver) >= 3 and leaked == "False", r.stdout + r.stderr


def test_a_sweep_task_takes_ctrl_c_back_where_its_worker_ignores_it():
    """Ray's soft cancel interrupts a task as Ctrl-C would (`_thread.interrupt_main`), which
    does nothing where SIGINT is ignored: the workers of a driver started in the background
    inherit that. A task raises KeyboardInterrupt all the same, and the worker's
    disposition is put back after it; a handler already in place is kept."""
    import _thread
    import signal
    import time

    def job(seconds):
        _thread.interrupt_main()  # what ray.cancel(force=False) does in the worker
        time.sleep(seconds)  # the interrupt lands here, as between a run's bytecodes
        return "slept out"

    threads = torch.get_num_threads()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with pytest.raises(KeyboardInterrupt):
            ray_engine._one_thread_call(job, 1.0)
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
        caught = []
        signal.signal(signal.SIGINT, lambda n, frame: caught.append(n))
        assert ray_engine._one_thread_call(job, 0.2) == "slept out" and caught == [signal.SIGINT]
    finally:
        signal.signal(signal.SIGINT, previous)
        torch.set_num_threads(threads)
