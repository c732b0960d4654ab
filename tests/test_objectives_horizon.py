"""The horizon objective: the H-step unroll of the frozen identifier with the PID in the
loop, recomputed by hand (a linear identifier in closed form, and a general one in
numpy) with its gradient by finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from mjpid.eval.rollout import run_episode
from mjpid.learning import objectives as obj
from mjpid.learning.agent import AdaptivePID
from mjpid.learning.config import AgentConfig
from mjpid.learning.disturbance import identifier_mean
from mjpid.learning.nets import DTYPE, AgentNets, numpy_layers
from mjpid.learning.optim import make_optimizer
from mjpid.tasks import load

DT = 0.01
KAPPA = (1.0, 0.1, 0.01)
GAINS = np.array([[200.0, 400.0, 25.0], [180.0, 300.0, 20.0], [50.0, 50.0, 12.0], [6.0, 2.0, 4.0]])


def _batch(seed=0, n=2):
    rng = np.random.default_rng(seed)
    s = 0.1 * rng.standard_normal((4, n))
    errors = 0.05 * rng.standard_normal((4, n, 3))
    ff = 0.3 * rng.standard_normal((4, n))
    u = (GAINS[:, None, :] * errors).sum(-1) + ff  # as applied: PID plus a feed-forward
    z = np.zeros((4, n))

    def t(a):
        return torch.tensor(a, dtype=DTYPE)

    batch = obj.Batch(
        tuner_input=t(np.zeros((4, n, 7))),
        errors=t(errors),
        u=t(u),
        s=t(s),
        s_prev=t(s - 0.002 * rng.standard_normal((4, n))),
        s_next=t(s),
        rate_next=t(z),
        errors_next=t(np.zeros((4, n, 3))),
        reference_next=t(s + 0.03 * rng.standard_normal((4, n))),
        u_next=t(z),
        bootstrap=torch.ones(1, n, dtype=DTYPE),
        noise=t(z),
    )
    return batch


def _unroll_by_hand(gains, b, config, mean, feedforward):
    """The docstring's recursion, in numpy, one transition at a time; mean(u, s, s_prev)
    -> the identifier's prediction of the next s (4,); feedforward (4, n): data."""
    errors = b.errors.numpy()
    cs, ss, rs = (np.array(config.axis_scales(n))[:, None] for n in ("command", "state", "rate"))
    n = errors.shape[1]
    out = np.zeros((4, n))
    for j in range(n):
        e = errors[:, j]
        k = gains[:, j]
        f = feedforward[:, j]
        s, sp = b.s.numpy()[:, j].copy(), b.s_prev.numpy()[:, j].copy()
        rw = s + e[:, 0]
        r = b.reference_next.numpy()[:, j]
        integral = e[:, 1].copy()
        total, norm = np.zeros(4), 0.0
        for step in range(config.horizon):
            if step == 0:
                u = (k * e).sum(-1) + f
            else:
                u = k[:, 0] * (rw - s) + k[:, 1] * integral - k[:, 2] * (s - sp) / DT + f
            nxt = mean(u, s, sp)
            miss = r - nxt
            miss[2] = (miss[2] + math.pi) % (2 * math.pi) - math.pi
            c = (
                KAPPA[0] * (miss / ss[:, 0]) ** 2
                + KAPPA[1] * ((nxt - s) / (DT * rs[:, 0])) ** 2
                + KAPPA[2] * (u / cs[:, 0]) ** 2
            )
            total += config.gamma**step * c
            norm += config.gamma**step
            integral = integral + DT * (rw - s)
            sp, s = s, nxt
        out[:, j] = total / norm
    return out


def _check(config, nets, mean, seed):
    batch = _batch(seed)
    scales = obj.Scales.from_config(config, DT)
    gains0 = np.repeat(GAINS[:, None, :], batch.u.shape[1], axis=1) * (
        1.0 + 0.1 * np.random.default_rng(seed + 1).standard_normal((4, 2, 3))
    )
    gains = torch.tensor(gains0, dtype=DTYPE, requires_grad=True)
    loss = obj.horizon_tuner_loss(nets, gains, batch, scales, config)
    # the applied u beyond the PID at these gains: data, held over the horizon
    ff = batch.u.numpy() - (gains0 * batch.errors.numpy()).sum(-1)
    hand = _unroll_by_hand(gains0, batch, config, mean, ff)
    np.testing.assert_allclose(loss.detach().numpy(), hand, rtol=1e-10)
    loss.sum().backward()
    # gradient: central differences of the hand recursion, one gain at a time
    numeric = np.zeros_like(gains0)
    for idx in np.ndindex(*gains0.shape):
        h = 1e-6 * max(1.0, abs(gains0[idx]))
        up, down = gains0.copy(), gains0.copy()
        up[idx] += h
        down[idx] -= h
        a, j = idx[0], idx[1]
        numeric[idx] = (
            _unroll_by_hand(up, batch, config, mean, ff)[a, j]
            - _unroll_by_hand(down, batch, config, mean, ff)[a, j]
        ) / (2 * h)
    np.testing.assert_allclose(gains.grad.numpy(), numeric, rtol=1e-5, atol=1e-9)
    assert np.abs(numeric).min() > 0  # every gain matters over the horizon


def test_linear_identifier_unroll_and_gradient_by_hand():
    # Nominal prior with a zero head: the identifier is exactly s+ = 2 s - s- + dt^2 u.
    config = AgentConfig(identifier_prior="nominal", objective="horizon", horizon=3, gamma=0.9)
    torch.manual_seed(0)
    nets = AgentNets.for_config(config)

    def mean(u, s, sp):
        return 2 * s - sp + DT * DT * u

    _check(config, nets, mean, seed=0)


def test_learned_identifier_unroll_and_gradient_by_hand():
    config = AgentConfig(objective="horizon", horizon=5, gamma=0.95, hidden=(6,))
    torch.manual_seed(3)
    nets = AgentNets.for_config(config)
    layers = numpy_layers(nets.actor.mlp.layers())
    sc = {n: np.array(config.axis_scales(n)) for n in ("command", "state", "rate")}

    def mean(u, s, sp):  # the rollout's numpy identifier (mjpid.learning.disturbance)
        return identifier_mean(layers, u, s, sp, sc, DT)

    _check(config, nets, mean, seed=4)


def test_one_step_horizon_is_the_tracking_tuner_loss():
    config = AgentConfig(objective="horizon", horizon=1, kappa=(1.0, 0.0, 0.0))
    torch.manual_seed(1)
    nets = AgentNets.for_config(config)
    batch = _batch(2)
    scales = obj.Scales.from_config(config, DT)
    gains = torch.tensor(np.repeat(GAINS[:, None, :], 2, axis=1), dtype=DTYPE)
    u = batch.u + (obj.pid_output(gains, batch.errors) - obj.pid_output(gains, batch.errors))
    tracking = obj.tuner_tracking_loss(nets, u, batch, scales, config)
    horizon = obj.horizon_tuner_loss(nets, gains, batch, scales, config)
    np.testing.assert_allclose(horizon.numpy(), tracking.numpy(), rtol=1e-12)


def test_compute_losses_horizon_learns_the_identifier_as_tracking_does():
    batch = _batch(5, n=4)
    scales = obj.Scales.from_config(AgentConfig(), DT)
    static = torch.tensor(GAINS, dtype=DTYPE)
    torch.manual_seed(2)
    nets = AgentNets.for_config(AgentConfig(objective="horizon", horizon=10))
    with torch.no_grad():
        nets.tuner.mlp.out.weight.normal_(0, 0.3)
    config = AgentConfig(objective="horizon", horizon=10)
    horizon = obj.compute_losses(nets, batch, config, scales, static)
    tracking = obj.compute_losses(nets, batch, AgentConfig(objective="tracking"), scales, static)
    assert torch.equal(horizon.sysid_total, tracking.sysid_total)
    assert not torch.allclose(horizon.tuner, tracking.tuner)
    nets.zero_grad()
    horizon.tuner_total.backward()
    assert nets.tuner.mlp.out.weight.grad.abs().min() > 0
    assert nets.actor.mlp.out.weight.grad is None  # the identifier is frozen in the unroll


def test_horizon_agent_learns_online_and_bad_horizon_is_refused():
    from mjpid.errors import ConfigError

    with pytest.raises(ConfigError, match="horizon must be >= 1"):
        AgentConfig(horizon=0)
    config = AgentConfig(objective="horizon", horizon=10, rollout_length=20)
    torch.manual_seed(0)
    nets = AgentNets.for_config(config)
    before = nets.tuner.mlp.out.weight.detach().clone()
    env = load("square", seed=0, random_init=True, init_position_noise=0.3, time_limit=0.5)
    agent = AdaptivePID(
        env.physics.params, nets, config, optimizer=make_optimizer(nets, config), seed=0
    )
    episode = run_episode(env, agent)
    assert len(episode.trajectory.position) == 50
    assert not torch.equal(nets.tuner.mlp.out.weight.detach(), before)
