"""One round of lockstep learning episodes on a batched task: what A2C (W x E
environments) and an A3C worker with E environments both fly.

The first n environments of the batch start an episode together; every control step
the agent acts for the ones still flying (`AdaptivePID.act_batch`), the batch steps
them, and update(False) runs whenever some environment holds a full rollout; an
environment whose episode ends records its last observation (`finish_episodes`) and
waits for the others; at the end update(True) takes the tails.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from mjpid.eval.rollout import BatchRecorder, Episode
from mjpid.learning.episodes import EpisodeStats, Stopped
from mjpid.learning.objectives import LossTerms


def fly_round(
    batch,
    agent,
    n: int,
    update: Callable[[bool], LossTerms | None],
    should_stop: Callable[[], bool],
) -> tuple[list[Episode], EpisodeStats]:
    """Fly one episode on each of environments 0..n-1 of `batch` (a `BatchedTrackingEnv`)
    with `agent` (an `AdaptivePID` over all of the batch's environments). Returns the n
    episodes and the round's update losses. Raises `Stopped` if should_stop() after an
    update."""
    agent.reset()
    stats = EpisodeStats()
    obs = batch.reset(range(n))
    recorder = BatchRecorder(obs["true_position"], capacity=math.ceil(batch.step_limit))
    active = np.zeros(batch.num_envs, dtype=bool)
    active[:n] = True
    episodes: list[Episode | None] = [None] * n
    t0 = time.perf_counter()
    while active.any():
        out = agent.act_batch(obs, active)
        now = batch.plant.time.copy()
        step = batch.step(out.thrusts, active)
        recorder.add(now, obs, out, step.reward, active)
        obs = step.observation
        done = step.done & active
        if done.any():
            rows = np.nonzero(done)[0]
            failed = np.array([batch.termination[i] is not None for i in rows])
            agent.finish_episodes({k: v[rows] for k, v in obs.items()}, rows, failed)
            active[rows] = False
            wall = time.perf_counter() - t0
            for i in rows:
                episodes[i] = recorder.episode(i, batch.termination[i], wall)
        if agent.ready():
            stats.add(update(False))
            if should_stop():
                raise Stopped
    if agent.pending():
        stats.add(update(True))
    return episodes, stats
