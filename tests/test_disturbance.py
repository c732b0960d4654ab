"""The identifier's prediction residual: the "plant" tuner inputs and the identifier-driven
feed-forward, on a synthetic plant where the residual is known, and wired through the
adaptive PID (recomputed independently with the torch identification code)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from mjpid.errors import ConfigError
from mjpid.learning import objectives as obj
from mjpid.learning.agent import AdaptivePID
from mjpid.learning.config import AgentConfig, TrainConfig
from mjpid.learning.disturbance import ResidualFilter, identifier_mean
from mjpid.learning.nets import DTYPE, AgentNets, numpy_layers
from mjpid.tasks import load

DT = 0.01
COMMAND = np.array([30.0, 30.0, 10.0, 5.0])


def test_known_residual_of_a_synthetic_plant_is_estimated_and_fed_back():
    """Double integrator s'' = u + d per axis, identifier exact for d = 0: the residual
    is dt^2 d every step, so d_hat after n observations is d (1 - (1 - alpha)^n)."""
    d = np.array([2.0, -1.0, 0.5, -1.5])  # rad/s^2, ..., m/s^2
    tau_r, tau_f = 0.1, 0.2
    est = ResidualFilter(COMMAND, DT, tau_r, tau_f, limit=1.0)
    s_prev, s = np.zeros(4), np.zeros(4)
    rng = np.random.default_rng(0)
    n = 40
    for _ in range(n + 1):
        est.observe(s)
        u = rng.normal(0.0, 3.0, 4)  # any command: the exact model cancels it
        est.predict(2 * s - s_prev + DT**2 * u)  # the identifier's (nominal) model
        s_prev, s = s, 2 * s - s_prev + DT**2 * (u + d)  # the plant
    a_f = 1 - math.exp(-DT / tau_f)
    a_r = 1 - math.exp(-DT / tau_r)
    np.testing.assert_allclose(est.d_hat, d * (1 - (1 - a_f) ** n), rtol=1e-9)
    np.testing.assert_allclose(est.residual, d / COMMAND * (1 - (1 - a_r) ** n), rtol=1e-9)
    np.testing.assert_allclose(est.feedforward(), -est.d_hat)
    # the clip: +-limit * command_scale
    big = ResidualFilter(COMMAND, DT, tau_r, tau_f, limit=0.01)
    big.d_hat = np.array([10.0, -10.0, 0.0, 10.0])
    np.testing.assert_array_equal(big.feedforward(), [-0.3, 0.3, 0.0, -0.05])


def test_first_observation_has_no_residual():
    est = ResidualFilter(COMMAND, DT, 0.1, 0.2, limit=1.0)
    est.observe(np.ones(4))
    assert np.all(est.d_hat == 0) and np.all(est.residual == 0)


@pytest.mark.parametrize("prior", ["none", "nominal"])
def test_numpy_identifier_mean_equals_the_torch_training_code(prior):
    torch.manual_seed(0)
    nets = AgentNets((8, 8))
    config = AgentConfig(identifier_prior=prior)
    scales = obj.Scales.from_config(config, DT)
    rng = np.random.default_rng(1)
    u, s = rng.normal(0, 3, 4), rng.normal(0, 0.1, 4)
    s_prev = s - rng.normal(0, 0.001, 4)
    numpy_scales = {
        "command": np.array(config.command_scale),
        "state": np.array(config.state_scale),
        "rate": np.array(config.rate_scale),
    }
    nominal = prior == "nominal"
    layers = numpy_layers(nets.actor.mlp.layers())
    mu = identifier_mean(layers, u, s, s_prev, numpy_scales, DT, nominal)
    with torch.no_grad():

        def col(x):
            return torch.tensor(x, dtype=DTYPE).reshape(4, 1)

        head_mu, head_sigma = nets.actor(obj.sysid_features(col(u), col(s), col(s_prev), scales))
        expected, _ = obj.sysid_gaussian(
            head_mu,
            head_sigma,
            col(s),
            col(s_prev),
            scales,
            config.sigma_bounds,
            obj.prior_u(config, col(u)),
        )
    np.testing.assert_allclose(mu, expected.numpy()[:, 0], rtol=1e-13, atol=1e-15)
    # by hand: the prior adds the commanded acceleration's dt^2 u
    plain = identifier_mean(layers, u, s, s_prev, numpy_scales, DT)
    np.testing.assert_allclose(mu - plain, DT**2 * u if nominal else 0.0, rtol=1e-9, atol=1e-16)


def test_a_nominal_prior_identifier_starts_as_the_nominal_plant():
    config = AgentConfig(identifier_prior="nominal")
    torch.manual_seed(0)
    nets = AgentNets.for_config(config)
    rng = np.random.default_rng(2)
    u, s, s_prev = rng.normal(0, 3, 4), rng.normal(0, 0.1, 4), rng.normal(0, 0.1, 4)
    scales = {k: np.array(getattr(config, f"{k}_scale")) for k in ("command", "state", "rate")}
    mu = identifier_mean(numpy_layers(nets.actor.mlp.layers()), u, s, s_prev, scales, DT, True)
    np.testing.assert_allclose(mu, 2 * s - s_prev + DT**2 * u, rtol=1e-14, atol=1e-17)
    # the spread head keeps its random start (only the mean head is zeroed)
    assert nets.actor.mlp.out.weight[..., 1].abs().sum() > 0
    with pytest.raises(ConfigError, match="identifier_prior must be one of none, nominal"):
        AgentConfig(identifier_prior="exact")


@pytest.mark.parametrize("objective", ["tracking", "return"])
def test_adaptive_pid_feeds_back_the_low_passed_identifier_residual(objective):
    config = AgentConfig(
        objective=objective, tuner_inputs="plant", feedforward="identifier", rollout_length=100
    )
    torch.manual_seed(4)
    nets = AgentNets.for_config(config)
    assert nets.tuner.mlp.hidden[0].weight.shape[1] == 9
    env = load("square", seed=0, time_limit=1.0)
    agent = AdaptivePID(env.physics.params, nets, config, seed=0)
    ts = env.reset()
    agent.reset()
    outs = []
    for _ in range(30):
        out = agent.act(ts.observation)
        outs.append(out)
        ts = env.step(out.thrusts)
    batch = agent.take_batch(flush=True)
    scales = obj.Scales.from_config(config, agent.dt)
    with torch.no_grad():  # the identifier's predictions, by the training code
        head_mu, head_sigma = nets.actor(obj.sysid_features(batch.u, batch.s, batch.s_prev, scales))
        mu, _ = obj.sysid_gaussian(
            head_mu, head_sigma, batch.s, batch.s_prev, scales, config.sigma_bounds
        )
    mu, s_next = mu.numpy(), batch.s_next.numpy()
    a_f = 1 - math.exp(-agent.dt / config.feedforward_tau)
    a_r = 1 - math.exp(-agent.dt / config.residual_tau)
    d_hat, res = np.zeros(4), np.zeros(4)
    for k, out in enumerate(outs[:-1]):  # the batch: 29 transitions of the 30 steps
        ff = np.clip(-d_hat, -COMMAND, COMMAND)
        np.testing.assert_allclose(out.feedforward, ff, rtol=1e-10, atol=1e-12)
        pid = (out.gains * out.errors).sum(axis=1)
        np.testing.assert_allclose(out.commands - out.feedforward, pid, rtol=1e-12, atol=1e-12)
        x = batch.tuner_input.numpy()[:, k]
        np.testing.assert_allclose(x[:, 7], res, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(x[:, 8], ff / COMMAND, rtol=1e-10, atol=1e-12)
        # step k+1 sees s(k+1) against the prediction made at k
        error = s_next[:, k] - mu[:, k]
        d_hat = d_hat + a_f * (error / agent.dt**2 - d_hat)
        res = res + a_r * (error / (agent.dt**2 * COMMAND) - res)
    np.testing.assert_allclose(outs[-1].feedforward, np.clip(-d_hat, -COMMAND, COMMAND), rtol=1e-10)
    assert np.abs(outs[-1].feedforward).max() > 0.01  # an untrained identifier: far off


def test_without_feedforward_the_plant_inputs_carry_a_zero_estimate():
    config = AgentConfig(tuner_inputs="plant")
    nets = AgentNets.for_config(config)
    env = load("square", seed=0)
    agent = AdaptivePID(env.physics.params, nets, config, seed=0)
    ts = env.reset()
    for _ in range(5):
        out = agent.act(ts.observation)
        assert out.feedforward is None
        ts = env.step(out.thrusts)
    x = agent.take_batch(flush=True).tuner_input.numpy()
    assert np.all(x[:, :, 8] == 0) and np.abs(x[:, 1:, 7]).max() > 0


def test_config_fields_default_to_the_old_meaning_and_are_checked():
    old = TrainConfig.from_dict({"agent": {"hidden": [16, 16]}}).agent
    assert (old.objective, old.tuner_inputs, old.feedforward) == ("tracking", "paper", "none")
    assert AgentNets.for_config(old).tuner.mlp.hidden[0].weight.shape[1] == 7
    for field, value, needle in (
        ("tuner_inputs", "eyes", "tuner_inputs must be one of paper, plant"),
        ("feedforward", "dob", "feedforward must be one of none, identifier"),
        ("feedforward_tau", 0.0, "feedforward_tau must be positive"),
        ("gae_lambda", 1.5, r"gae_lambda must be in \[0, 1\]"),
    ):
        with pytest.raises(ConfigError, match=needle):
            AgentConfig(**{field: value})


def test_checkpoint_of_a_plant_run_records_and_restores_it(tmp_path):
    from mjpid.learning.checkpoint import load_controller
    from mjpid.learning.train import train

    config = TrainConfig(
        algo="a2c",
        workers=1,
        episodes=1,
        episode_seconds=1.0,
        agent={"tuner_inputs": "plant", "feedforward": "identifier"},
    )
    state = train(config, tmp_path / "run", progress=False)
    env = load("hover", seed=0)
    controller = load_controller(tmp_path / "run", env.physics.params, env.control_timestep())
    assert controller.config.tuner_inputs == "plant"
    assert controller.config.feedforward == "identifier"
    for (name, a), b in zip(
        controller.nets.state_dict().items(), state.nets.state_dict().values(), strict=True
    ):
        assert torch.equal(a, b), name
    out = controller.act(env.reset().observation)
    assert out.feedforward is not None
