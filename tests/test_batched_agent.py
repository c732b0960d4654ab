"""The adaptive PID over E environments (issue 22): one `AdaptivePID` acting for E
environments of a batched task equals E agents each flying its environment alone (the
single dm_control environment, the scalar cascade PID), step by step and in what it
learns from; and A2C over E lockstep environments equals a per-environment reference
loop written out here, to round-off."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from mjpid.learning.agent import AdaptivePID
from mjpid.learning.config import AgentConfig, TrainConfig
from mjpid.learning.nets import AgentNets
from mjpid.learning.objectives import Batch
from mjpid.learning.optim import apply_update, make_optimizer
from mjpid.tasks import load
from mjpid.tasks.batched import BatchedTrackingEnv

TOL = 1e-10
CONFIGS = {
    # the x/y agents, the identifier's residual as tuner input and its feed-forward
    "tracking_outer_plant": AgentConfig(
        rollout_length=25, outer_agents=True, tuner_inputs="plant", feedforward="identifier"
    ),
    "paper": AgentConfig(rollout_length=25, objective="paper"),
    # the policy's spread set to 0 below: the sampled action is the mean, so every
    # environment's draws are the same alone and in the batch
    "return": AgentConfig(rollout_length=25, objective="return", feedforward="identifier"),
    # the tuner's fourth output schedules the feed-forward (rate-limited gain per env)
    "return_scheduled": AgentConfig(
        rollout_length=25,
        objective="return",
        feedforward="identifier",
        feedforward_gain="learned",
    ),
}


def _nets(config: AgentConfig) -> AgentNets:
    torch.manual_seed(1)
    nets = AgentNets.for_config(config)
    with torch.no_grad():  # tuner outputs that move the gains (they start at zero)
        nets.tuner.mlp.out.weight.normal_(0.0, 0.5)
        if nets.log_std is not None:
            nets.log_std.fill_(-1e4)  # exp(-1e4) == 0.0
    return nets


def _cat(batches: list[Batch], noise: torch.Tensor) -> Batch:
    """The environments' batches one after another (the batched agent's order)."""
    fields = {}
    for f in dataclasses.fields(Batch):
        values = [getattr(b, f.name) for b in batches]
        if f.name == "segments":
            fields[f.name] = sum(values, ())
        elif values[0] is not None:
            fields[f.name] = torch.cat(values, dim=1)
    return Batch(**{**fields, "noise": noise})


def _assert_batches_equal(batched: Batch, reference: Batch) -> None:
    assert batched.segments == reference.segments
    for f in dataclasses.fields(Batch):
        a, b = getattr(batched, f.name), getattr(reference, f.name)
        if isinstance(a, torch.Tensor) and f.name != "noise":
            assert a.shape == b.shape, f.name
            assert torch.allclose(a, b, rtol=0, atol=TOL), f.name


def _losses(agent: AdaptivePID, batch: Batch, nets: AgentNets):
    """The losses, with the policy's spread (if any) at e^-0.5 meanwhile: the log-density
    of the recorded (mean) actions is finite there."""
    if nets.log_std is None:
        return agent.losses(batch)
    with torch.no_grad():
        nets.log_std.fill_(-0.5)
    try:
        return agent.losses(batch)
    finally:
        with torch.no_grad():
            nets.log_std.fill_(-1e4)


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_batched_agent_equals_each_environment_flown_alone(name):
    """Three environments (randomized scenario, each its own draw), one of which ends at
    step 40 while the others fly on: thrusts and gains every step, every recorded
    transition and the losses on them to 1e-10."""
    config, seed, steps, ends = CONFIGS[name], 11, 110, {1: 40}
    nets = _nets(config)
    kwargs = {"scenario": "randomized", "time_limit": 5.0}
    batch_env = BatchedTrackingEnv("square", 3, seed=seed, **kwargs)
    dt = batch_env.control_timestep
    batched = AdaptivePID(batch_env.params, nets, config, dt, n_envs=3, seed=0)
    alone_envs = [load("square", seed=seed + i, **kwargs) for i in range(3)]
    alone = [AdaptivePID(e.physics.params, nets, config, dt, seed=0) for e in alone_envs]
    obs = batch_env.reset()
    alone_obs = [e.reset().observation for e in alone_envs]
    batched.reset()
    for agent in alone:
        agent.reset()
    active = np.ones(3, dtype=bool)
    taken = 0
    for t in range(steps):
        out = batched.act_batch(obs, active)
        obs = batch_env.step(out.thrusts, active).observation
        for i in np.nonzero(active)[0]:
            single = alone[i].act(alone_obs[i])
            np.testing.assert_allclose(out.thrusts[i], single.thrusts, rtol=0, atol=TOL)
            np.testing.assert_allclose(out.gains[i], single.gains, rtol=0, atol=TOL)
            if batched.ff_gain is not None:
                np.testing.assert_allclose(batched.ff_gain[:, i], alone[i].ff_gain[:, 0], atol=TOL)
            alone_obs[i] = alone_envs[i].step(single.thrusts).observation
            if ends.get(i) == t:
                active[i] = False
                batched.finish_episodes({k: v[[i]] for k, v in obs.items()}, [i], [True])
                alone[i].finish_episode(0, alone_obs[i], True)
        assert batched.ready() == any(a.ready() for a in alone)
        if batched.ready() or t == steps - 1:
            flush = t == steps - 1
            b = batched.take_batch(flush=flush)
            parts = [a.take_batch(flush=flush) for a in alone]
            ref = _cat([p for p in parts if p is not None], b.noise)
            _assert_batches_equal(b, ref)
            lb, lr = _losses(batched, b, nets), _losses(alone[0], ref, nets)
            for term in ("total", "reward", "actor", "critic", "tuner", "gains"):  # rel. 1e-12
                assert torch.allclose(getattr(lb, term), getattr(lr, term), rtol=1e-12, atol=TOL)
            taken += 1
    assert taken >= 4  # full rollouts at 25, 50, 75, 100 and the flush
    assert not active[1] and active[0] and active[2]


def test_a2c_envs_equal_the_per_environment_reference(tmp_path):
    """`train --algo a2c --envs 3` against A2C written out per environment: three single
    environments, an agent each, their transitions joined into one update every L steps
    (and the tails at the end): the same networks to 1e-10."""
    from mjpid.learning.train import train

    config = TrainConfig(
        algo="a2c",
        workers=1,
        envs=3,
        episodes=3,
        episode_seconds=1.2,
        seed=5,
        agent=AgentConfig(rollout_length=30, outer_agents=True, feedforward="identifier"),
    )
    state = train(config, tmp_path / "run", progress=False)

    torch.manual_seed(config.seed)  # what `train` builds the nets with
    nets = AgentNets.for_config(config.agent)
    optimizer = make_optimizer(nets, config.agent)
    envs = [
        load("square", seed=config.seed + i, time_limit=1.2, random_init=True) for i in range(3)
    ]
    dt = envs[0].control_timestep()
    agents = [AdaptivePID(e.physics.params, nets, config.agent, dt, seed=0) for e in envs]
    generator = torch.Generator().manual_seed(config.seed)  # the batched agent's noise
    steps = [e.reset() for e in envs]
    updates = 0

    def update(flush: bool) -> None:
        nonlocal updates
        parts = [a.take_batch(flush=flush) for a in agents]
        parts = [p for p in parts if p is not None]
        n = sum(p.u.shape[1] for p in parts)
        noise = torch.randn((config.agent.n_axes, n), generator=generator, dtype=torch.float64)
        terms = agents[0].losses(_cat(parts, noise))
        apply_update(nets, optimizer, terms.total, config.agent.grad_clip)
        updates += 1

    while not all(ts.last() for ts in steps):
        for i, (env, agent) in enumerate(zip(envs, agents, strict=True)):
            if steps[i].last():
                continue
            steps[i] = env.step(agent.act(steps[i].observation).thrusts)
            if steps[i].last():
                agent.finish_episode(0, steps[i].observation, env.task.termination is not None)
        if any(a.ready() for a in agents):
            update(False)
    if any(a.pending() for a in agents):
        update(True)
    assert updates == state.updates > 2
    for (key, x), y in zip(
        nets.state_dict().items(), state.nets.state_dict().values(), strict=True
    ):
        assert torch.allclose(x, y, rtol=0, atol=TOL), key
