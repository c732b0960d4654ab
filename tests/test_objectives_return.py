"""The `return` objective: reward, GAE advantages, Gaussian log-prob and entropy, and its
losses recomputed by hand on tiny batches (as Stable-Baselines3's tests do); the rollout
samples f and frozen evaluation flies the mean."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from mjpid.control import CascadePID
from mjpid.eval.rollout import run_episode
from mjpid.learning import objectives as obj
from mjpid.learning.agent import AdaptivePID
from mjpid.learning.bounds import gain_multiplier
from mjpid.learning.config import AgentConfig, TrainConfig
from mjpid.learning.nets import DTYPE, VALUE_INPUTS, AgentNets
from mjpid.tasks import load

RETURN = AgentConfig(objective="return")


def t(value):
    return torch.full((4, 1), float(value), dtype=DTYPE)


@pytest.fixture()
def scales():
    config = AgentConfig(command_scale=(30.0,) * 4, state_scale=(0.3,) * 4, rate_scale=(2.0,) * 4)
    return obj.Scales.from_config(config, dt=0.01)


def test_return_reward_by_hand(scales):
    # tracking part as in test_learning: -(0.01 + 0.1 * 0.04 + 0.01 * 0.01); du = (3 - 1.5) / 30
    errors_next = torch.tensor([0.03, 0.5, -0.4], dtype=DTYPE).expand(4, 1, 3)
    r = obj.return_reward(errors_next, t(3.0), t(1.5), scales, (1.0, 0.1, 0.01), kappa_du=0.2)
    expected = -(0.01 + 0.004 + 0.0001) - 0.2 * 0.05**2
    assert torch.allclose(r, torch.full_like(r, expected), rtol=1e-12, atol=0)


def _gae_by_hand(rewards, values, next_values, boot, segments, gamma, lam):
    """Plain-Python GAE, one axis, written from the definition."""
    adv = [0.0] * len(rewards)
    end = 0
    for length in segments:
        start, end = end, end + length
        running = 0.0
        for k in reversed(range(start, end)):
            delta = rewards[k] + gamma * boot[k] * next_values[k] - values[k]
            running = delta + gamma * lam * boot[k] * running
            adv[k] = running
    return adv


def test_gae_advantages_by_hand_over_two_segments_with_a_terminal():
    # Segment 1: 3 steps, bootstrapped after its end; segment 2: 2 steps ending in a crash.
    rewards = [-1.0, -0.5, -0.25, -2.0, -3.0]
    values = [0.3, 0.2, 0.1, -0.4, -0.6]
    next_values = [0.2, 0.1, 0.7, -0.6, 5.0]  # 0.7: the state after segment 1; 5.0 unused
    boot = [1.0, 1.0, 1.0, 1.0, 0.0]
    gamma, lam = 0.9, 0.8
    adv, ret = obj.gae_advantages(
        torch.tensor([rewards] * 4, dtype=DTYPE),
        torch.tensor([values] * 4, dtype=DTYPE),
        torch.tensor([next_values] * 4, dtype=DTYPE),
        torch.tensor([boot], dtype=DTYPE),
        (3, 2),
        gamma,
        lam,
    )
    # By hand, segment 1 backwards: d2 = -0.25 + 0.9 * 0.7 - 0.1 = 0.28
    # d1 = -0.5 + 0.09 - 0.2 = -0.61, A1 = -0.61 + 0.72 * 0.28 = -0.4084
    # d0 = -1 + 0.18 - 0.3 = -1.12, A0 = -1.12 + 0.72 * -0.4084 = -1.414048
    # segment 2: d4 = -3 + 0.6 = -2.4 (no bootstrap); d3 = -2 - 0.54 + 0.4 = -2.14,
    # A3 = -2.14 + 0.72 * -2.4 = -3.868
    expected = [-1.414048, -0.4084, 0.28, -3.868, -2.4]
    np.testing.assert_allclose(adv[0].numpy(), expected, rtol=1e-12)
    np.testing.assert_allclose(
        adv[0].numpy(), _gae_by_hand(rewards, values, next_values, boot, (3, 2), gamma, lam)
    )
    np.testing.assert_allclose(ret[0].numpy(), np.array(expected) + values, rtol=1e-12)


def test_gae_limits_are_td_error_and_n_step_return():
    rewards = torch.tensor([[-1.0, -2.0, -3.0]] * 4, dtype=DTYPE)
    values = torch.tensor([[0.5, 0.4, 0.3]] * 4, dtype=DTYPE)
    next_values = torch.tensor([[0.4, 0.3, 1.0]] * 4, dtype=DTYPE)
    boot = torch.ones(1, 3, dtype=DTYPE)
    adv0, _ = obj.gae_advantages(rewards, values, next_values, boot, (3,), 0.9, 0.0)
    delta = obj.td_error(rewards, values, next_values, boot, 0.9)
    torch.testing.assert_close(adv0, delta, rtol=0, atol=1e-15)
    _, g1 = obj.gae_advantages(rewards, values, next_values, boot, (3,), 0.9, 1.0)
    # lambda = 1: G_0 = r0 + g r1 + g^2 r2 + g^3 v(after)
    assert g1[0, 0].item() == pytest.approx(-1 - 1.8 - 0.81 * 3 + 0.729 * 1.0, rel=1e-12)
    with pytest.raises(ValueError, match="segments cover 2 transitions of 3"):
        obj.gae_advantages(rewards, values, next_values, boot, (2,), 0.9, 1.0)


def test_gaussian_log_prob_and_entropy_match_torch_distributions():
    g = torch.Generator().manual_seed(0)
    f = torch.randn(4, 5, 3, generator=g, dtype=DTYPE)
    mean = torch.randn(4, 5, 3, generator=g, dtype=DTYPE)
    log_std = torch.randn(4, 1, 3, generator=g, dtype=DTYPE) * 0.5
    ref = torch.distributions.Normal(mean, log_std.exp())
    torch.testing.assert_close(obj.gaussian_log_prob(f, mean, log_std), ref.log_prob(f).sum(-1))
    torch.testing.assert_close(
        obj.gaussian_entropy(log_std).expand(4, 5), ref.entropy().sum(-1), rtol=1e-12, atol=1e-12
    )
    # by hand, one number: log N(1; 0, e^-1) = -0.5 e^2 + 1 - 0.5 log(2 pi)
    one = obj.gaussian_log_prob(t(1.0)[..., None], t(0.0)[..., None], t(-1.0)[..., None])
    assert one[0, 0].item() == pytest.approx(-0.5 * math.e**2 + 1 - 0.5 * math.log(2 * math.pi))


def _return_batch(n=4, seed=0, segments=(2, 2)):
    g = torch.Generator().manual_seed(seed)

    def r(*shape, scale=1.0):
        return scale * torch.randn(*shape, generator=g, dtype=DTYPE)

    s = r(4, n, scale=0.1)
    boot = torch.ones(1, n, dtype=DTYPE)
    boot[0, -1] = 0.0
    return obj.Batch(
        tuner_input=r(4, n, 7),
        errors=r(4, n, 3, scale=0.1),
        u=r(4, n, scale=3.0),
        s=s,
        s_prev=s - r(4, n, scale=0.001),
        s_next=s + r(4, n, scale=0.001),
        rate_next=r(4, n, scale=0.1),
        errors_next=r(4, n, 3, scale=0.1),
        reference_next=s + r(4, n, scale=0.01),
        u_next=r(4, n, scale=3.0),
        bootstrap=boot,
        noise=r(4, n),
        action=r(4, n, 3, scale=0.3),
        value_input=r(4, n, VALUE_INPUTS),
        value_input_next=r(4, n, VALUE_INPUTS),
        u_prev=r(4, n, scale=3.0),
        segments=segments,
    )


STATIC = torch.tensor([[200.0, 400.0, 25.0]] * 3 + [[6.0, 2.0, 4.0]], dtype=DTYPE)


def test_return_losses_recomputed_by_hand(scales):
    torch.manual_seed(2)
    config = AgentConfig(objective="return", entropy_weight=0.01, value_coef=0.7, kappa_du=0.3)
    nets = AgentNets.for_config(config)
    with torch.no_grad():
        nets.tuner.mlp.out.weight.normal_(0, 0.3)
        nets.log_std.copy_(torch.tensor([-1.0, -1.5, -2.0], dtype=DTYPE).expand(4, 1, 3))
    batch = _return_batch()
    terms = obj.compute_losses(nets, batch, config, scales, STATIC)

    with torch.no_grad():  # independent recomputation, step by step
        reward = obj.tracking_reward(batch.errors_next, batch.u, scales, config.kappa)
        reward = reward - 0.3 * ((batch.u - batch.u_prev) / scales.command) ** 2
        v = nets.value(batch.value_input)[..., 0].numpy()
        v_next = nets.value(batch.value_input_next)[..., 0].numpy()
        mean = nets.tuner.mlp(batch.tuner_input).numpy()
        std = np.exp(nets.log_std.numpy())
    f = batch.action.numpy()
    logp = (-0.5 * ((f - mean) / std) ** 2 - np.log(std) - 0.5 * math.log(2 * math.pi)).sum(-1)
    entropy = (0.5 * math.log(2 * math.pi * math.e) + np.log(std)).sum(-1)
    boot = batch.bootstrap.numpy()[0]
    adv = np.stack(
        [
            _gae_by_hand(reward[a].tolist(), v[a], v_next[a], boot, (2, 2), config.gamma, 0.95)
            for a in range(4)
        ]
    )
    policy = -logp * adv - 0.01 * entropy
    value = 0.7 * (v - (adv + v)) ** 2
    np.testing.assert_allclose(terms.tuner.numpy(), (policy + value).mean(1), rtol=1e-10)
    np.testing.assert_allclose(terms.value.numpy(), value.mean(1), rtol=1e-10)
    np.testing.assert_allclose(terms.reward.numpy(), reward.numpy().mean(1), rtol=1e-12)
    np.testing.assert_allclose(terms.entropy.numpy(), entropy.mean(1), rtol=1e-12)
    applied = STATIC.numpy()[:, None, :] * gain_multiplier(np.tanh(f), config.gain_bounds)
    np.testing.assert_allclose(terms.gains.numpy(), applied.mean(1), rtol=1e-12)


def _grad_norms(nets, loss):
    nets.zero_grad(set_to_none=True)
    loss.backward(retain_graph=True)

    def total(params):
        return sum(p.grad.abs().sum().item() for p in params if p.grad is not None)

    return {
        "tuner": total(nets.tuner.parameters()),
        "log_std": total([nets.log_std]),
        "value": total(nets.value.parameters()),
        "sysid": total(nets.sysid_parameters()),
    }


def test_return_gradients_reach_policy_value_and_sysid_separately(scales):
    torch.manual_seed(3)
    nets = AgentNets.for_config(RETURN)
    with torch.no_grad():
        nets.tuner.mlp.out.weight.normal_(0, 0.3)
    terms = obj.compute_losses(nets, _return_batch(), RETURN, scales, STATIC)
    tuner = _grad_norms(nets, terms.tuner_total)
    assert tuner["tuner"] > 0 and tuner["log_std"] > 0 and tuner["value"] > 0
    assert tuner["sysid"] == 0.0
    sysid = _grad_norms(nets, terms.sysid_total)
    assert sysid["sysid"] > 0 and sysid["tuner"] == sysid["log_std"] == sysid["value"] == 0.0
    # the policy-gradient direction: a positive advantage raises log pi of the taken f
    batch = _return_batch()
    mean = nets.tuner.mlp(batch.tuner_input).detach()
    log_std = nets.log_std.detach().clone().requires_grad_()
    loss = -(obj.gaussian_log_prob(batch.action, mean, log_std) * 1.0).sum()
    loss.backward()
    z2 = (((batch.action - mean) / log_std.detach().exp()) ** 2).sum(1, keepdim=True)
    torch.testing.assert_close(log_std.grad, batch.action.shape[1] - z2)  # d(-logp)/dlogstd


def test_old_objectives_need_no_policy_nets_and_return_refuses_without_them(scales):
    assert AgentNets.for_config(AgentConfig()).log_std is None
    assert set(AgentNets.for_config(AgentConfig()).state_dict()) == set(
        AgentNets((16, 16)).state_dict()
    )
    env = load("hover", seed=0)
    with pytest.raises(Exception, match="policy log-std"):
        AdaptivePID(env.physics.params, AgentNets((16, 16)), RETURN)


def test_rollout_samples_f_and_records_what_it_applied_frozen_flies_the_mean():
    env = load("square", seed=0, time_limit=1.0)
    params = env.physics.params
    config = AgentConfig(objective="return", rollout_length=10)
    torch.manual_seed(0)
    nets = AgentNets.for_config(config)
    # Frozen (record=False): the mean, which for an untrained tuner is the static PID.
    static = run_episode(env, CascadePID(params))
    frozen = run_episode(env, AdaptivePID(params, nets, config, record=False))
    np.testing.assert_array_equal(frozen.trajectory.position, static.trajectory.position)
    # Training rollout: sampled f, recorded, and the gains applied are K^s m(tanh f).
    agent = AdaptivePID(params, nets, config, seed=5)
    ts = env.reset()
    agent.reset()
    gains = []
    for _ in range(11):
        out = agent.act(ts.observation)
        gains.append(out.gains.copy())
        ts = env.step(out.thrusts)
    batch = agent.take_batch()
    assert batch.segments == (10,)
    f = batch.action.numpy()  # (4, 10, 3)
    assert 0.1 < f.std() < 0.35  # exp(-1.6) = 0.2
    expected = agent.static_gains.numpy()[:, None, :] * gain_multiplier(np.tanh(f), (0.5, 1.5))
    np.testing.assert_allclose(np.swapaxes(np.array(gains[:10]), 0, 1), expected, rtol=1e-13)
    # the value input at t+1 is the one recorded with step t+1
    np.testing.assert_array_equal(
        batch.value_input_next.numpy()[:, :-1], batch.value_input.numpy()[:, 1:]
    )
    assert np.all(batch.u_prev.numpy()[:, 0] == 0) and np.array_equal(
        batch.u_prev.numpy()[:, 1:], batch.u.numpy()[:, :-1]
    )


def test_a2c_return_run_is_reproducible_and_its_checkpoint_loads(tmp_path):
    from mjpid.learning.checkpoint import load_controller
    from mjpid.learning.train import train

    def config(seed):
        return TrainConfig(
            algo="a2c",
            workers=2,
            episodes=2,
            episode_seconds=2.0,
            seed=seed,
            agent={"objective": "return", "rollout_length": 20},
        )

    a = train(config(3), tmp_path / "a", progress=False)
    b = train(config(3), tmp_path / "b", progress=False)
    for (name, x), y in zip(a.nets.state_dict().items(), b.nets.state_dict().values(), strict=True):
        assert torch.equal(x, y), name
    assert not torch.equal(a.nets.log_std, torch.full_like(a.nets.log_std, -1.6))  # it learned
    env = load("hover", seed=0)
    controller = load_controller(tmp_path / "a", env.physics.params, env.control_timestep())
    assert torch.equal(controller.nets.log_std, a.nets.log_std)
    assert controller.record is False  # frozen: flies the mean
