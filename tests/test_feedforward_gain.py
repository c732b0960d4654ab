"""The tuner that schedules the observer (issue 23 item 6, `feedforward_gain = "learned"`):
the feed-forward's gain is the tuner's fourth output per axis, rate-limited. Compared
against independent references: at a saturated gain output of 0 the controller is the
one without feed-forward, at 1 today's feed-forward controller (to 1e-12); the rate
limit and its bound on the command's step, by hand; the policy loss and its gradient on
the fourth output, by hand; config errors; checkpoints. Batched (E = 3) against three
single environments: tests/test_batched_agent.py ("return_scheduled")."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from mjpid.errors import CheckpointError, ConfigError
from mjpid.learning import objectives as obj
from mjpid.learning.agent import AdaptivePID
from mjpid.learning.checkpoint import (
    load_checkpoint,
    load_controller,
    save_checkpoint,
    write_payload,
)
from mjpid.learning.config import AgentConfig, TrainConfig
from mjpid.learning.nets import DTYPE, AgentNets
from mjpid.tasks import load
from tests.test_objectives_return import STATIC, _gae_by_hand, _return_batch

SCHEDULED = AgentConfig(objective="return", feedforward="identifier", feedforward_gain="learned")
FIXED = dataclasses.replace(SCHEDULED, feedforward_gain="fixed")
NONE = dataclasses.replace(SCHEDULED, feedforward_gain="fixed", feedforward="none")


def _scheduled_nets(gain_bias: float) -> AgentNets:
    """Random gain outputs and identifier (so gains and feed-forward move); the gain
    head a constant output f_g = gain_bias."""
    torch.manual_seed(7)
    nets = AgentNets.for_config(SCHEDULED)
    with torch.no_grad():
        nets.tuner.mlp.out.weight.normal_(0.0, 0.5)
        nets.tuner.mlp.out.weight[..., 3] = 0.0
        nets.tuner.mlp.out.bias[..., 3] = gain_bias
        nets.actor.mlp.out.weight.normal_(0.0, 0.5)
    return nets


def _same_nets_with_three_outputs(nets: AgentNets, config: AgentConfig) -> AgentNets:
    """A fixed-gain config's nets holding the same weights (the gains' three outputs)."""
    other = AgentNets.for_config(config)
    state = nets.state_dict()
    state["tuner.mlp.out.weight"] = state["tuner.mlp.out.weight"][..., :3]
    state["tuner.mlp.out.bias"] = state["tuner.mlp.out.bias"][..., :3]
    state["log_std"] = state["log_std"][..., :3]
    other.load_state_dict(state)
    return other


def _fly(agent: AdaptivePID, steps: int, reference: AdaptivePID | None = None):
    """Fly `agent` on the square with a payload step; `reference` (if given) acts on
    the same observations. Yields the agent's output (and the reference's) per step."""
    env = load("square", seed=3, scenario="payload_60_step", time_limit=steps * 0.01 + 1)
    ts = env.reset()
    agent.reset()
    if reference is not None:
        reference.reset()
    for _ in range(steps):
        out = agent.act(ts.observation)
        yield out if reference is None else (out, reference.act(ts.observation))
        ts = env.step(out.thrusts)


@pytest.mark.parametrize("level", [0, 1])
def test_a_saturated_gain_is_no_feedforward_or_todays_to_1e_12(level):
    """f_g = -40 gives g = 0 (sigmoid(-80) underflows to 0 in the numpy path): the
    controller without a feed-forward; f_g = +40: g = 1, today's feed-forward."""
    nets = _scheduled_nets(-40.0 if level == 0 else 40.0)
    env = load("square", seed=3)
    params, dt = env.physics.params, env.control_timestep()
    config = NONE if level == 0 else FIXED
    reference = _same_nets_with_three_outputs(nets, config)
    scheduled = AdaptivePID(params, nets, SCHEDULED, dt, record=False)
    other = AdaptivePID(params, reference, config, dt, record=False)
    largest = 0.0
    for out, ref in _fly(scheduled, 300, other):
        np.testing.assert_allclose(out.thrusts, ref.thrusts, rtol=0, atol=1e-12)
        np.testing.assert_allclose(out.commands, ref.commands, rtol=0, atol=1e-12)
        assert np.all(scheduled.ff_gain == level)
        if level == 1:
            np.testing.assert_allclose(out.feedforward, ref.feedforward, rtol=0, atol=1e-12)
        raw = scheduled.residual.feedforward()  # the estimate before its gain
        largest = max(largest, float(np.abs(raw).max()))
    assert largest > 0.1  # the feed-forward it leaves out (level 0) or keeps is not zero


def test_a_gain_change_is_rate_limited_and_the_command_step_bounded_by_hand():
    """The target g jumps from sigmoid(2 f_a) to sigmoid(2 f_b) (init 0.5: b = 0); the
    applied gain follows by feedforward_gain_rate dt = 0.02 a step, and the command's
    step due to the gain change, (g(t) - g(t-1)) ff(t), stays within 0.02 |ff(t)|."""
    f_a, f_b = -1.0986122886681098, 1.0986122886681098  # 2 f = -+log 9: g = 0.1, 0.9
    nets = _scheduled_nets(f_a)
    env = load("square", seed=3)
    agent = AdaptivePID(env.physics.params, nets, SCHEDULED, env.control_timestep(), record=False)
    step = SCHEDULED.feedforward_gain_rate * agent.dt
    assert step == pytest.approx(0.02)
    g_a, g_b = 1 / (1 + math.exp(-2 * f_a)), 1 / (1 + math.exp(-2 * f_b))
    assert (g_a, g_b) == (pytest.approx(0.1), pytest.approx(0.9))
    by_hand, last_out, last_raw, last_gain, moving, stepped = g_a, None, None, None, 0, 0.0
    for k, out in enumerate(_fly(agent, 80)):
        if k == 10:  # acts from step 11 (the agent reads the live weights)
            with torch.no_grad():
                nets.tuner.mlp.out.bias[..., 3] = f_b
        target = g_a if k <= 10 else g_b
        by_hand = by_hand + min(max(target - by_hand, -0.02), 0.02) if k else target
        np.testing.assert_allclose(agent.ff_gain[:, 0], by_hand, rtol=0, atol=1e-12)
        raw = agent.residual.feedforward()[:, 0]
        np.testing.assert_allclose(out.feedforward, by_hand * raw, rtol=0, atol=1e-12)
        if last_out is not None:
            # u(t) - u(t-1) = PID step + g(t-1) (ff(t) - ff(t-1)) + (g(t) - g(t-1)) ff(t)
            pid_step = (out.commands - out.feedforward) - (last_out.commands - last_out.feedforward)
            rest = out.commands - last_out.commands - pid_step - last_gain * (raw - last_raw)
            np.testing.assert_allclose(rest, (agent.ff_gain[:, 0] - last_gain) * raw, atol=1e-12)
            assert np.all(np.abs(rest) <= 0.02 * np.abs(raw) + 1e-12)
            moving += bool(agent.ff_gain[0, 0] != last_gain[0])
            stepped = max(stepped, float(np.abs(rest).max()))
        last_out, last_raw, last_gain = out, raw, agent.ff_gain[:, 0].copy()
    assert moving == 40  # 0.1 -> 0.9 at 0.02 a step (a jump would have stepped 0.8 |ff|)
    np.testing.assert_allclose(agent.ff_gain[:, 0], 0.9, atol=1e-12)
    assert stepped > 1e-3  # the gain change did move the command (within its bound)


def test_the_policy_loss_covers_the_gain_output_by_hand():
    """The fourth output is a fourth component of the Gaussian policy: log pi and the
    entropy sum over four, and the gradient on the gain head's bias is, by hand,
    mean_B(-A (f_g - mean_g) / sigma_g^2)."""
    torch.manual_seed(2)
    config = dataclasses.replace(SCHEDULED, entropy_weight=0.01, value_coef=0.7, kappa_du=0.3)
    nets = AgentNets.for_config(config)
    with torch.no_grad():
        nets.tuner.mlp.out.weight.normal_(0, 0.3)
        nets.log_std.copy_(torch.tensor([-1.0, -1.5, -2.0, -0.7], dtype=DTYPE).expand(4, 1, 4))
    batch = _return_batch()
    g = torch.Generator().manual_seed(9)
    action = torch.cat([batch.action, 0.3 * torch.randn(4, 4, 1, generator=g, dtype=DTYPE)], -1)
    batch = dataclasses.replace(batch, action=action)
    scales = obj.Scales.from_config(
        AgentConfig(command_scale=(30.0,) * 4, state_scale=(0.3,) * 4, rate_scale=(2.0,) * 4),
        dt=0.01,
    )
    terms = obj.compute_losses(nets, batch, config, scales, STATIC)
    nets.zero_grad()
    terms.tuner_total.backward()
    with torch.no_grad():
        reward = obj.tracking_reward(batch.errors_next, batch.u, scales, config.kappa)
        reward = reward - 0.3 * ((batch.u - batch.u_prev) / scales.command) ** 2
        v = nets.value(batch.value_input)[..., 0].numpy()
        v_next = nets.value(batch.value_input_next)[..., 0].numpy()
        mean = nets.tuner.mlp(batch.tuner_input).numpy()
    std = np.exp(nets.log_std.detach().numpy())
    f = action.numpy()
    logp = (-0.5 * ((f - mean) / std) ** 2 - np.log(std) - 0.5 * math.log(2 * math.pi)).sum(-1)
    entropy = (0.5 * math.log(2 * math.pi * math.e) + np.log(std)).sum(-1)
    boot = batch.bootstrap.numpy()[0]
    adv = np.stack(
        [
            _gae_by_hand(reward[a].tolist(), v[a], v_next[a], boot, (2, 2), config.gamma, 0.95)
            for a in range(4)
        ]
    )
    value = 0.7 * (v - (adv + v)) ** 2
    np.testing.assert_allclose(
        terms.tuner.numpy(), (-logp * adv - 0.01 * entropy + value).mean(1), rtol=1e-10
    )
    grad = (-adv * (f[..., 3] - mean[..., 3]) / std[..., 3] ** 2).mean(1)
    np.testing.assert_allclose(nets.tuner.mlp.out.bias.grad[:, 0, 3].numpy(), grad, rtol=1e-10)
    expected = (1 / (1 + np.exp(-2 * mean[..., 3]))).mean(1)  # init 0.5: b = 0
    np.testing.assert_allclose(terms.diag["ff_gain"].numpy(), expected, rtol=1e-12)


@pytest.mark.parametrize(
    ("fields", "needle"),
    [
        ({"feedforward_gain": "adaptive"}, "feedforward_gain must be one of fixed, learned"),
        (
            {"feedforward_gain": "learned", "objective": "return"},
            "feedforward_gain 'learned' schedules a feed-forward: set feedforward",
        ),
        (
            {"feedforward_gain": "learned", "feedforward": "identifier"},
            "implemented for the return objective only",
        ),
        ({"feedforward_gain_init": 0.0}, r"feedforward_gain_init must be in \(0, 1\)"),
        ({"feedforward_gain_init": 1.0}, r"feedforward_gain_init must be in \(0, 1\)"),
        ({"feedforward_gain_rate": 0.0}, "feedforward_gain_rate must be positive"),
    ],
)
def test_config_errors_are_one_line(fields, needle):
    with pytest.raises(ConfigError, match=needle) as info:
        TrainConfig.from_dict({"agent": fields})
    assert "\n" not in str(info.value)


def test_checkpoints_carry_the_gain_head_and_old_ones_load(tmp_path):
    env = load("hover", seed=0)
    params, dt = env.physics.params, env.control_timestep()
    nets = _scheduled_nets(0.3)
    config = TrainConfig(algo="a2c", workers=1, agent=SCHEDULED)
    design = AdaptivePID(params, nets, SCHEDULED, dt).design
    save_checkpoint(
        tmp_path / "new.pt", config=config, design=design, nets=nets, optimizer_state=None,
        progress={"episodes": 1, "updates": 1, "wall_s": 1.0},
    )  # fmt: skip
    loaded = load_controller(tmp_path / "new.pt", params, dt)
    assert loaded.config.feedforward_gain == "learned"
    for (name, a), b in zip(
        loaded.nets.state_dict().items(), nets.state_dict().values(), strict=True
    ):
        assert torch.equal(a, b), name
    # a config from before the field (no feedforward_gain*): today's fixed gain
    payload = load_checkpoint(tmp_path / "new.pt")
    old = payload["config"].to_dict()
    for key in ("feedforward_gain", "feedforward_gain_init", "feedforward_gain_rate"):
        del old["agent"][key]
    old["agent"]["feedforward"] = "identifier"
    three = _same_nets_with_three_outputs(nets, FIXED)
    write_payload(
        tmp_path / "old.pt",
        {**payload, "config": old, "design": design.to_dict(), "nets": three.state_dict()},
    )
    assert load_controller(tmp_path / "old.pt", params, dt).config.feedforward_gain == "fixed"
    # a learned-gain config over three-output weights: refused in one line
    write_payload(
        tmp_path / "bad.pt",
        {
            **payload,
            "config": config.to_dict(),
            "design": design.to_dict(),
            "nets": three.state_dict(),
        },
    )
    with pytest.raises(CheckpointError, match="network weights do not match its config") as info:
        load_controller(tmp_path / "bad.pt", params, dt)
    assert "\n" not in str(info.value)
