"""The return objective's value-net options (issue 23: the value net explained none of the
return): running input and return statistics (`ValueNormalizer`, PopArt) and the
tracking-state inputs, each recomputed by hand (SB3-style)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from mjpid.errors import ConfigError
from mjpid.learning import objectives as obj
from mjpid.learning.config import AgentConfig, TrainConfig
from mjpid.learning.nets import (
    DTYPE,
    TRACKING_VALUE_INPUTS,
    VALUE_INPUTS,
    AgentNets,
    ValueNormalizer,
    merge_moments,
)
from tests.test_objectives_return import STATIC, _gae_by_hand, _return_batch


def test_merge_moments_equals_the_moments_of_all_the_data():
    """Merging batch by batch (from the prior mean 0, var 1 of weight 1e-4) gives the
    mean and population variance of everything seen, computed at once with numpy."""
    rng = np.random.default_rng(0)
    parts = [rng.normal(3.0, 2.0, size=(2, n, 5)) for n in (7, 1, 30)]
    mean = torch.zeros(2, 1, 5, dtype=DTYPE)
    var = torch.ones(2, 1, 5, dtype=DTYPE)
    count = torch.tensor(1e-4, dtype=DTYPE)
    for p in parts:
        mean, var, count = merge_moments(mean, var, count, torch.from_numpy(p), 1)
    data = np.concatenate(parts, axis=1)
    # the prior's weight 1e-4 moves the answer by about 1e-4 / 38 of a unit
    np.testing.assert_allclose(mean.numpy()[:, 0], data.mean(1), atol=1e-4)
    np.testing.assert_allclose(var.numpy()[:, 0], data.var(1), rtol=1e-4)
    assert float(count) == pytest.approx(38 + 1e-4)


def test_input_standardisation_and_clip_by_hand():
    norm = ValueNormalizer(axes=1, n_in=2)
    x = torch.tensor([[[1.0, 10.0], [3.0, 10.0], [5.0, 10.0]]], dtype=DTYPE)
    norm.update_inputs(x)
    mean, var = norm.input_mean.numpy()[0, 0], norm.input_var.numpy()[0, 0]
    assert mean[0] == pytest.approx(3.0, abs=1e-3) and var[0] == pytest.approx(8 / 3, rel=1e-3)
    probe = torch.tensor([[[4.0, 10.0 + 1.0]]], dtype=DTYPE)
    z = norm.inputs(probe).numpy()[0, 0]
    assert z[0] == pytest.approx((4.0 - mean[0]) / math.sqrt(var[0] + 1e-8))
    assert z[1] == 10.0  # a constant input's variance is ~0: its departure is clipped at 10


def test_popart_keeps_the_value_when_the_return_statistics_move():
    """V = mu + sigma * net(x) is the same before and after `update_returns`, with new
    (mu, sigma) far from the old; the output layer's weight and bias are rescaled by hand."""
    torch.manual_seed(1)
    config = AgentConfig(objective="return", value_normalization=True)
    nets = AgentNets.for_config(config)
    x = torch.randn(4, 9, VALUE_INPUTS, dtype=DTYPE)
    with torch.no_grad():
        before = nets.value_of(x).clone()
        w0, b0 = nets.value.out.weight.clone(), nets.value.out.bias.clone()
        returns = 40.0 + 25.0 * torch.randn(4, 50, dtype=DTYPE)
        nets.value_norm.update_returns(returns, nets.value.out)
        after = nets.value_of(x)
    np.testing.assert_allclose(after.numpy(), before.numpy(), rtol=1e-10, atol=1e-10)
    sigma1 = np.sqrt(nets.value_norm.return_var.numpy())  # (4, 1); old sigma was 1, mu 0
    mu1 = nets.value_norm.return_mean.numpy()
    np.testing.assert_allclose(
        nets.value.out.weight.detach().numpy(), w0.numpy() / sigma1[:, :, None]
    )
    np.testing.assert_allclose(
        nets.value.out.bias.detach().numpy(), (b0.numpy() - mu1[:, :, None]) / sigma1[:, :, None]
    )
    assert mu1.mean() == pytest.approx(40.0, abs=8.0)  # the returns' mean, about


def test_the_normalised_value_loss_by_hand():
    """With value_normalization an update merges the batch's inputs, computes V and the
    GAE returns G, merges G (the output layer rescaled) and prices c_v ((V - G) / sigma)^2;
    recomputed with numpy from the statistics' definitions."""
    torch.manual_seed(3)
    config = AgentConfig(objective="return", value_normalization=True)
    scales = obj.Scales.from_config(config, dt=0.01)
    nets = AgentNets.for_config(config)
    batch = _return_batch(n=6, segments=(3, 3))
    batch = dataclasses.replace(batch, value_input=5.0 + 3.0 * batch.value_input)
    x, x_next = batch.value_input.numpy(), batch.value_input_next.numpy()
    layers = [
        (w.detach().numpy().copy(), b.detach().numpy().copy()) for w, b in nets.value.layers()
    ]

    def net(z):
        for w, b in layers[:-1]:
            z = 1.0 / (1.0 + np.exp(-(z @ w + b)))
        return (z @ layers[-1][0] + layers[-1][1])[..., 0]

    # inputs: the prior (0, 1, 1e-4) merged with this batch
    n = x.shape[1]
    c = 1e-4
    bm, bv = x.mean(1, keepdims=True), x.var(1, keepdims=True)
    mean = bm * n / (c + n)
    var = (1.0 * c + bv * n + bm**2 * c * n / (c + n)) / (c + n)

    def value(z):  # mu = 0, sigma = 1 before the returns' merge
        return net(np.clip((z - mean) / np.sqrt(var + 1e-8), -10, 10))

    v, v_next = value(x), value(x_next)
    reward = obj.return_reward(
        batch.errors_next, batch.u, batch.u_prev, scales, config.kappa, config.kappa_du
    ).numpy()
    boot = batch.bootstrap.numpy()[0]
    adv = np.stack(
        [
            _gae_by_hand(reward[a].tolist(), v[a], v_next[a], boot, (3, 3), 0.99, 0.95)
            for a in range(4)
        ]
    )
    g = adv + v
    sigma = np.sqrt((c + g.var(1) * n + g.mean(1) ** 2 * c * n / (c + n)) / (c + n))
    expected_value = config.value_coef * ((v - g) / sigma[:, None]) ** 2

    terms = obj.compute_losses(nets, batch, config, scales, STATIC)
    np.testing.assert_allclose(terms.value.numpy(), expected_value.mean(1), rtol=1e-8)
    np.testing.assert_allclose(
        nets.value_norm.input_mean.numpy(), mean, rtol=1e-10
    )  # the update merged the batch
    # explained variance, on the value before the update (as before the option)
    ev = 1.0 - (g - v).var(1) / g.var(1)
    np.testing.assert_allclose(terms.diag["value_explained_var"].numpy(), ev, rtol=1e-8)
    # a frozen copy (eval mode) merges nothing
    nets.eval()
    frozen = nets.value_norm.input_mean.clone()
    obj.compute_losses(nets, batch, config, scales, STATIC)
    assert torch.equal(frozen, nets.value_norm.input_mean)


def test_without_the_option_the_value_loss_is_unchanged():
    """value_normalization off: c_v (V - G)^2 with V the plain net (today's learner)."""
    torch.manual_seed(4)
    config = AgentConfig(objective="return")
    scales = obj.Scales.from_config(config, dt=0.01)
    nets = AgentNets.for_config(config)
    assert nets.value_norm is None
    assert "value_norm.input_mean" not in nets.state_dict()  # old checkpoints still load
    batch = _return_batch(n=4)
    terms = obj.compute_losses(nets, batch, config, scales, STATIC)
    with torch.no_grad():
        v = nets.value(batch.value_input)[..., 0].numpy()
        v_next = nets.value(batch.value_input_next)[..., 0].numpy()
    reward = obj.return_reward(
        batch.errors_next, batch.u, batch.u_prev, scales, config.kappa, config.kappa_du
    ).numpy()
    boot = batch.bootstrap.numpy()[0]
    adv = np.stack(
        [
            _gae_by_hand(reward[a].tolist(), v[a], v_next[a], boot, (2, 2), 0.99, 0.95)
            for a in range(4)
        ]
    )
    np.testing.assert_allclose(terms.value.numpy(), (0.5 * adv**2).mean(1), rtol=1e-10)


def test_tracking_value_inputs_are_the_vehicles_errors():
    """value_inputs "tracking": every axis's value input ends with the observation's
    position error and reference minus measured velocity (m, m/s)."""
    from mjpid.learning.agent import AdaptivePID
    from mjpid.learning.run_folder import make_env

    config = TrainConfig(
        scenario="nominal",
        agent=AgentConfig(objective="return", value_inputs="tracking"),
    )
    env = make_env(config, seed=0)
    nets = AgentNets.for_config(config.agent)
    assert nets.value.hidden[0].weight.shape[1] == VALUE_INPUTS + TRACKING_VALUE_INPUTS
    agent = AdaptivePID(env.physics.params, nets, config.agent, env.control_timestep(), seed=0)
    ts = env.reset()
    seen = []
    for _ in range(30):
        seen.append(
            np.concatenate(
                [
                    ts.observation["position_error"],
                    ts.observation["reference_velocity"] - ts.observation["velocity"],
                ]
            )
        )
        ts = env.step(agent.act(ts.observation).thrusts)
    recorded = agent._records.buf["value_input"][:, 0, :30]  # (A, T, 12), environment 0
    for a in range(4):
        np.testing.assert_allclose(recorded[a, :, VALUE_INPUTS:], np.array(seen))
    # the axis's own six are today's (scaled); an all-axis tracking state is shared
    assert not np.allclose(recorded[0, :, :VALUE_INPUTS], recorded[3, :, :VALUE_INPUTS])


def test_value_options_are_checked():
    with pytest.raises(ConfigError, match="value_inputs must be one of axis, tracking"):
        AgentConfig(value_inputs="full")
    with pytest.raises(ConfigError, match=r"value_normalization .* A2C only"):
        TrainConfig(algo="a3c", agent=AgentConfig(objective="return", value_normalization=True))


def test_lr_value_is_the_value_nets_own_group_and_is_scheduled():
    from mjpid.learning.lr_schedule import set_learning_rates
    from mjpid.learning.optim import make_optimizer

    config = AgentConfig(
        objective="return", lr_value=0.02, lr_decay_steps=100, lr_final_fraction=0.1
    )
    nets = AgentNets.for_config(config)
    opt = make_optimizer(nets, config, fused=False)
    assert [g["lr"] for g in opt.param_groups] == [1e-3, 1e-3, 0.02]
    value = {id(p) for p in nets.value.parameters()}
    assert {id(p) for p in opt.param_groups[2]["params"]} == value
    assert not value & {id(p) for p in opt.param_groups[0]["params"]}
    n_all = sum(len(g["params"]) for g in opt.param_groups)
    assert n_all == len(list(nets.parameters()))  # every parameter, once
    assert set_learning_rates(opt, config, 50) == 0.5
    assert [g["lr"] for g in opt.param_groups] == pytest.approx([5e-4, 5e-4, 0.01])
    # without it: today's two groups, the value net in the tuner's
    plain = make_optimizer(
        AgentNets.for_config(AgentConfig(objective="return")), AgentConfig(), fused=False
    )
    assert len(plain.param_groups) == 2


def test_second_order_washout_by_hand_and_its_bias_integrates_to_zero():
    """feedforward_washout_order 2: -(h - LP(h)), h = d_hat - LP(d_hat), the three
    first-order lags recomputed by hand; over a flight with a standing bias B the mean
    feed-forward of the first order is tau_w B / T (the high-pass's area), of the second
    about 0, and a new deficit is still fed forward at once."""
    from mjpid.learning.disturbance import ResidualFilter

    dt, tau_f, tau_w, bias, steps = 0.01, 0.2, 2.0, 0.5, 4000  # 40 s
    scale = [30.0, 30.0, 10.0, 5.0]
    first = ResidualFilter(scale, dt, 0.1, tau_f, 10.0, washout_tau=tau_w)
    second = ResidualFilter(scale, dt, 0.1, tau_f, 10.0, washout_tau=tau_w, washout_order=2)
    a_f, a_w = 1 - math.exp(-dt / tau_f), 1 - math.exp(-dt / tau_w)
    d = slow = h_slow = 0.0
    sums = {1: 0.0, 2: 0.0}
    for f in (first, second):
        f.predict(np.zeros(4))
    for _ in range(steps):
        for f in (first, second):
            f.observe(np.array([0.0, 0.0, 0.0, bias * dt * dt]))
            f.predict(np.zeros(4))
        d += a_f * (bias - d)
        slow += a_w * (d - slow)
        h_slow += a_w * (d - slow - h_slow)
        assert second.feedforward()[3] == pytest.approx(-(d - slow - h_slow), rel=1e-9, abs=1e-15)
        sums[1] += first.feedforward()[3]
        sums[2] += second.feedforward()[3]
    mean1, mean2 = sums[1] / steps, sums[2] / steps
    assert mean1 == pytest.approx(-tau_w * bias / 40.0, rel=0.05)  # 1st order: tau_w / T of B
    assert abs(mean2) < 0.01 * abs(mean1)
    for _ in range(50):  # a new 1 m/s^2 deficit: 0.5 s later about 2/3 of it fed forward
        second.observe(np.array([0.0, 0.0, 0.0, (bias + 1.0) * dt * dt]))
        second.predict(np.zeros(4))
        d += a_f * (bias + 1.0 - d)
        slow += a_w * (d - slow)
        h_slow += a_w * (d - slow - h_slow)
    assert second.feedforward()[3] == pytest.approx(-(d - slow - h_slow), rel=1e-9)
    assert 0.5 < -second.feedforward()[3] < 1.0
    with pytest.raises(ConfigError, match="feedforward_washout_order must be 1 or 2"):
        AgentConfig(feedforward_washout_order=3)
