"""`mjpid bench`'s training figures: A3C with 1 and 2 workers and A2C (per-worker rate,
aggregate, scaling), and on Ray the worker actors beside the `mp` engine and the parameter
server's update rate with no environment work (docs/ray.md)."""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from mjpid.apps.bench_timing import (
    CONTROL_DT,
)
from mjpid.learning.config import AgentConfig, TrainConfig
from mjpid.learning.nets import AgentNets
from mjpid.learning.run_folder import read_metrics_log
from mjpid.learning.train import train


def bench_training(
    algo: str, workers: int, episodes: int, seconds: float, engine: str = "mp"
) -> dict:
    """Train for real (temporary folder) and read the per-episode rates from its log.

    per_worker: mean over episodes of simulated / wall seconds of that episode (measured
    while the other workers ran too); aggregate: per_worker x workers; end_to_end: all
    simulated seconds over the whole run's wall time, start-up included.
    """
    config = TrainConfig(
        algo=algo,
        workers=workers,
        episodes=episodes,
        episode_seconds=seconds,
        seed=0,
        checkpoint_every=episodes,
    )
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        train(config, Path(tmp) / "run", progress=False, engine=engine)
        wall = time.perf_counter() - t0
        lines = read_metrics_log(Path(tmp) / "run" / "metrics.jsonl")
    rates = [m["charts/realtime_factor"] for m in lines]
    # Skip each worker's first episode (imports, allocations) when there are more.
    seen, steady = set(), []
    for m in lines:
        if m["worker"] in seen or len(lines) <= workers:
            steady.append(m["charts/realtime_factor"])
        seen.add(m["worker"])
    per_worker = statistics.median(steady or rates)
    sim = sum(m["charts/sim_seconds"] for m in lines)
    return {
        "per_worker_realtime_factor": per_worker,
        "aggregate_realtime_factor": per_worker * (workers if algo == "a3c" else 1),
        "end_to_end_realtime_factor": sim / wall,
        "episodes": episodes,
        "episode_seconds": seconds,
    }


class _EchoWorker:
    """A worker actor with no environment: answers every weights message at once with
    the same gradient, so the driver's loop is all that is timed."""

    def __init__(self, gradient):
        self.gradient = gradient

    def reply(self, weights):
        return self.gradient


def bench_parameter_server(workers: int, seconds: float) -> dict:
    """The parameter server's update rate with no environment work, updates/s: in process
    (`apply_gradients` on a flat gradient and the flat weights out, as `train_ray` does
    per update), and through Ray with `workers` echo actors (ray.wait, ray.get, apply,
    weights back: the driver loop of `train_ray`). Ray must be connected."""
    import ray

    from mjpid.learning.a3c import apply_gradients, make_shared_optimizer
    from mjpid.learning.ray_engine import flat_gradients, flat_weights, unflatten

    config = TrainConfig(algo="a3c", workers=workers)
    nets = AgentNets.for_config(config.agent)
    optimizer = make_shared_optimizer(nets, config)
    for p in nets.parameters():
        p.grad = torch.randn_like(p) * 1e-3
    gradient = flat_gradients(nets)

    def update(flat) -> np.ndarray:
        apply_gradients(nets, optimizer, unflatten(nets, flat))
        return flat_weights(nets)

    t0, done = time.perf_counter(), 0
    while time.perf_counter() - t0 < seconds / 4:
        update(gradient)
        done += 1
    in_process = done / (time.perf_counter() - t0)

    actors = [ray.remote(num_cpus=1)(_EchoWorker).remote(gradient) for _ in range(workers)]
    try:
        pending = {a.reply.remote(None): a for a in actors}
        ray.get(list(pending))  # the actors are up
        pending = {a.reply.remote(None): a for a in actors}
        t0, done = time.perf_counter(), 0
        while time.perf_counter() - t0 < seconds:
            ready, _ = ray.wait(list(pending), num_returns=1)
            actor = pending.pop(ready[0])
            weights = update(ray.get(ready[0]))
            pending[actor.reply.remote(weights)] = actor
            done += 1
        through_ray = done / (time.perf_counter() - t0)
    finally:
        for a in actors:
            ray.kill(a)
    return {
        "in_process_updates_per_s": in_process,
        "ray_updates_per_s": through_ray,
        "echo_workers": workers,
        "gradient_bytes": gradient.nbytes,
        "weights_bytes": flat_weights(nets).nbytes,
    }


def bench_ray(seconds: float, episodes: int, mp_a3c2: dict) -> dict:
    """The Ray engine on a local instance: A3C with 2 worker actors (as `bench_training`),
    its per-worker rate against the `mp` engine's (`mp_a3c2`, measured just before), the
    parameter server's rate, and the worker count at which it would saturate: its Ray
    update rate over one worker's update rate in training (per-worker real-time factor x
    control steps per second / L)."""
    from mjpid.learning.ray_engine import connected

    with connected(None, num_cpus=2):
        ray2 = bench_training("a3c", 2, episodes, seconds, engine="ray")
        ps = bench_parameter_server(2, 3.0)
    per_worker_updates = (
        ray2["per_worker_realtime_factor"] / CONTROL_DT / AgentConfig().rollout_length
    )
    return {
        "workers_2_per_worker_realtime_factor": ray2["per_worker_realtime_factor"],
        "workers_2_realtime_factor": ray2["aggregate_realtime_factor"],
        "workers_2_end_to_end_realtime_factor": ray2["end_to_end_realtime_factor"],
        "per_worker_ratio_to_mp": ray2["per_worker_realtime_factor"]
        / mp_a3c2["per_worker_realtime_factor"],
        "parameter_server": ps,
        "per_worker_updates_per_s": per_worker_updates,
        "saturation_workers": ps["ray_updates_per_s"] / per_worker_updates,
    }
