"""A2C: W x E environments stepped in lockstep in one process, one update per rollout.

Every L control steps the transitions of all W x E environments form one batch and one
optimiser step; W = E = 1 is the paper's single-agent A2C. The environments are one
batched task on one batched plant (`mjpid.tasks.batched`: MuJoCo's threaded rollout
steps them together); environment i flies the episodes a single environment seeded
seed + episodes + i flies, so W x 1 and 1 x W give the same run. W = E = 1 flies that
single environment itself (the dm_control one: the same episodes, without the batch's
per-call cost at one vehicle). Everything runs with one torch thread and seeded
generators, so a run is bit-for-bit reproducible.
"""

from __future__ import annotations

import torch

from mjpid.learning.agent import AdaptivePID
from mjpid.learning.episodes import episode_summary, learning_episode
from mjpid.learning.lockstep import fly_round
from mjpid.learning.optim import apply_update
from mjpid.learning.run_folder import RunState, make_batched_env, make_env


def train_a2c(state: RunState, *, log, checkpoint, should_stop) -> None:
    """Run rounds of W lockstep episodes until the run's episode budget is spent.

    log(worker, metrics) records one finished episode; checkpoint() saves the run;
    should_stop() is polled after every update.
    """
    config = state.config
    torch.set_num_threads(1)
    lockstep = config.workers * config.envs
    if lockstep == 1:
        _train_single(state, log=log, checkpoint=checkpoint, should_stop=should_stop)
        return
    batch = make_batched_env(config, seed=config.seed + state.episodes, num_envs=lockstep)
    dt = batch.control_timestep
    agent = AdaptivePID(
        batch.params,
        state.nets,
        config.agent,
        dt,
        n_envs=lockstep,
        design=state.design,
        seed=config.seed + state.episodes,
    )
    views = [batch.episode_view(i) for i in range(lockstep)]

    update = _updater(state, agent)

    try:
        while state.episodes < config.episodes:
            n = min(lockstep, config.episodes - state.episodes)
            episodes, stats = fly_round(batch, agent, n, update, should_stop)
            for i in range(n):
                state.episodes += 1
                log(i, episode_summary(episodes[i], views[i], stats))
            if state.episodes - state.last_checkpoint >= config.checkpoint_every:
                checkpoint()
    finally:
        batch.close()


def _train_single(state: RunState, *, log, checkpoint, should_stop) -> None:
    """`train_a2c` with one environment (W = E = 1)."""
    config = state.config
    seed = config.seed + state.episodes
    env = make_env(config, seed=seed)
    agent = AdaptivePID(
        env.physics.params,
        state.nets,
        config.agent,
        env.control_timestep(),
        design=state.design,
        seed=seed,
    )

    update = _updater(state, agent)

    while state.episodes < config.episodes:
        episode, stats = learning_episode(env, agent, update, should_stop=should_stop)
        state.episodes += 1
        log(0, episode_summary(episode, env, stats))
        if state.episodes - state.last_checkpoint >= config.checkpoint_every:
            checkpoint()


def _updater(state: RunState, agent: AdaptivePID):
    """update(flush) for `fly_round`: the agent's next losses (None while no rollout is
    full), one optimiser step on them, counted in `state.updates`."""

    def update(flush: bool):
        terms = agent.next_losses(flush)
        if terms is None:
            return None
        apply_update(state.nets, state.optimizer, terms.total, state.config.agent.grad_clip)
        state.updates += 1
        return terms

    return update
