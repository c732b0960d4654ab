"""A2C: W environments stepped in lockstep in one process, one update per rollout.

Every L control steps the transitions of all W environments form one batch and one
optimiser step; W = 1 is the paper's single-agent A2C. Everything runs in one process
with one torch thread and seeded generators, so a run is bit-for-bit reproducible.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from mjpid.eval.rollout import EpisodeRecorder
from mjpid.learning.agent import AdaptivePID, apply_update
from mjpid.learning.episodes import EpisodeStats, Stopped, episode_summary
from mjpid.learning.run_folder import RunState, make_env


def train_a2c(state: RunState, *, log, checkpoint, should_stop) -> None:
    """Run rounds of W lockstep episodes until the run's episode budget is spent.

    log(worker, metrics) records one finished episode; checkpoint() saves the run;
    should_stop() is polled after every update.
    """
    config = state.config
    torch.set_num_threads(1)
    envs = [make_env(config, seed=config.seed + state.episodes + i) for i in range(config.workers)]
    dt = envs[0].control_timestep()
    agent = AdaptivePID(
        envs[0].physics.params,
        state.nets,
        config.agent,
        dt,
        n_envs=config.workers,
        design=state.design,
        seed=config.seed + state.episodes,
    )

    def update(flush: bool):
        terms = agent.next_losses(flush)
        if terms is None:
            return None
        apply_update(state.nets, state.optimizer, terms.total, config.agent.grad_clip)
        state.updates += 1
        return terms

    while state.episodes < config.episodes:
        n = min(config.workers, config.episodes - state.episodes)
        agent.reset()
        stats = EpisodeStats()
        timesteps = [env.reset() for env in envs[:n]]
        recorders = [EpisodeRecorder(ts.observation["position"]) for ts in timesteps]
        active = np.zeros(config.workers, dtype=bool)
        active[:n] = True
        episodes = [None] * n
        t0 = time.perf_counter()
        while active.any():
            obs = [ts.observation for ts in timesteps] + [None] * (config.workers - n)
            outs = agent.act_batch(obs, active)
            for i in np.nonzero(active)[0]:
                now = envs[i].physics.time()
                timesteps[i] = envs[i].step(outs[i].thrusts)
                recorders[i].add(now, obs[i], outs[i], timesteps[i].reward)
                if timesteps[i].last():
                    failed = envs[i].task.termination is not None
                    agent.finish_episode(i, timesteps[i].observation, failed)
                    active[i] = False
                    episodes[i] = recorders[i].episode(
                        envs[i].task.termination, time.perf_counter() - t0
                    )
            if agent.ready():
                stats.add(update(False))
                if should_stop():
                    raise Stopped
        if agent.pending():
            stats.add(update(True))
        for i in range(n):
            state.episodes += 1
            log(i, episode_summary(episodes[i], envs[i], stats))
        if state.episodes - state.last_checkpoint >= config.checkpoint_every:
            checkpoint()
