"""Gain bounds: the one mapping from tuner output to gain multiplier, its legacy reading,
and its uses (rollout, objectives, gym action, CLI)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from mjpid import cli
from mjpid.errors import ConfigError
from mjpid.learning.bounds import WIDE_BOUNDS, gain_multiplier
from mjpid.learning.config import AgentConfig, TrainConfig
from mjpid.learning.nets import DTYPE, AgentNets
from mjpid.learning.objectives import dynamic_gains

F = np.linspace(-4.0, 4.0, 81)


def sigmoid_form(f, lo, hi):
    """The definition, computed independently: lo + (hi - lo) sigmoid(2 f + b)."""
    b = math.log((1.0 - lo) / (hi - 1.0))  # logit((1 - lo) / (hi - lo))
    return lo + (hi - lo) / (1.0 + np.exp(-(2.0 * f + b)))


@pytest.mark.parametrize("r", [0.1, 0.3, 0.5, 0.9])
def test_symmetric_bounds_are_one_plus_r_tanh(r):
    m = gain_multiplier(np.tanh(F), (1.0 - r, 1.0 + r))
    np.testing.assert_allclose(m, 1.0 + r * np.tanh(F), rtol=0, atol=1e-15)
    np.testing.assert_allclose(m, sigmoid_form(F, 1.0 - r, 1.0 + r), rtol=0, atol=1e-14)


def test_default_bounds_are_bit_for_bit_todays_mapping():
    np.testing.assert_array_equal(gain_multiplier(np.tanh(F), (0.5, 1.5)), 1.0 + 0.5 * np.tanh(F))


@pytest.mark.parametrize("bounds", [WIDE_BOUNDS, (0.8, 1.1), (0.1, 10.0)])
def test_asymmetric_bounds_follow_the_sigmoid_definition(bounds):
    lo, hi = bounds
    m = gain_multiplier(np.tanh(F), bounds)
    np.testing.assert_allclose(m, sigmoid_form(F, lo, hi), rtol=1e-12, atol=1e-13)
    assert gain_multiplier(np.zeros(3), bounds).tolist() == [1.0, 1.0, 1.0]  # exactly
    assert gain_multiplier(np.array([-1.0, 1.0]), bounds) == pytest.approx([lo, hi], rel=1e-13)
    assert np.all(np.diff(m) > 0) and np.all((m > lo) & (m < hi))


def test_torch_and_numpy_agree_and_gradients_pass():
    a = torch.tensor(np.tanh(F), dtype=DTYPE, requires_grad=True)
    m = gain_multiplier(a, WIDE_BOUNDS)
    np.testing.assert_array_equal(m.detach().numpy(), gain_multiplier(np.tanh(F), WIDE_BOUNDS))
    m.sum().backward()
    # dm/da by hand: k (1 + t0 a)^-2 with t0 = (2 - lo - hi) / (hi - lo), k = h (1 - t0^2)
    lo, hi = WIDE_BOUNDS
    t0 = (2 - lo - hi) / (hi - lo)
    k = 0.5 * (hi - lo) * (1 - t0**2)
    np.testing.assert_allclose(a.grad.numpy(), k / (1 + t0 * np.tanh(F)) ** 2, rtol=1e-12)


def test_dynamic_gains_scale_the_static_gains():
    nets = AgentNets((4,))
    with torch.no_grad():
        nets.tuner.mlp.out.bias.fill_(0.7)  # f = 0.7 for every input
    static = torch.tensor([[1.0, 2.0, 3.0]] * 4, dtype=DTYPE)
    gains = dynamic_gains(nets, torch.zeros(4, 2, 7, dtype=DTYPE), static, WIDE_BOUNDS)
    expected = sigmoid_form(0.7, *WIDE_BOUNDS) * static.numpy()[:, None, :]
    np.testing.assert_allclose(gains.detach().numpy(), np.broadcast_to(expected, (4, 2, 3)))


def test_legacy_gain_range_reads_as_symmetric_bounds():
    config = TrainConfig.from_dict({"agent": {"gain_range": 0.3}})
    assert config.agent.gain_bounds == pytest.approx((0.7, 1.3))
    assert TrainConfig.from_dict({"agent": {}}).agent.gain_bounds == (0.5, 1.5)
    # the file written from a legacy config records the new field
    assert "gain_range" not in config.to_dict()["agent"]
    with pytest.raises(ConfigError, match="give one of them"):
        TrainConfig.from_dict({"agent": {"gain_range": 0.3, "gain_bounds": [0.5, 2]}})
    with pytest.raises(ConfigError, match=r"gain_range must be a number in \[0, 1\)"):
        TrainConfig.from_dict({"agent": {"gain_range": 1.2}})


@pytest.mark.parametrize("bounds", [(1.0, 2.0), (0.5, 1.0), (0.0, 2.0), (2.0, 0.5), (-1.0, 2.0)])
def test_bad_bounds_are_refused(bounds):
    with pytest.raises(ConfigError, match="0 < low < 1 < high"):
        AgentConfig(gain_bounds=bounds)


def test_gym_action_maps_through_the_same_bounds():
    from mjpid.gym.envs import GainTuningCore
    from mjpid.tasks import load

    env = load("hover", seed=0)
    core = GainTuningCore(env.physics.params, 0.01, config=AgentConfig(gain_bounds=WIDE_BOUNDS))
    k = core.static_gains
    np.testing.assert_allclose(core.gains(np.full(12, -1.0)), 0.25 * k, rtol=1e-13)
    np.testing.assert_array_equal(core.gains(np.zeros(12)), k)
    np.testing.assert_allclose(core.gains(np.full(12, 1.0)), 3.0 * k, rtol=1e-13)
    f = 0.4
    np.testing.assert_allclose(
        core.gains(np.full(12, np.tanh(f))), sigmoid_form(f, *WIDE_BOUNDS) * k, rtol=1e-12
    )
    # a float32 action (what SB3 policies give) is mapped in float64
    a32 = np.full(12, 0.3, dtype=np.float32)
    assert core.gains(a32).dtype == np.float64
    np.testing.assert_array_equal(core.gains(a32), core.gains(a32.astype(np.float64)))


def test_cli_agent_flags_reach_the_config_and_bad_bounds_are_one_line(
    tmp_path, monkeypatch, capsys
):
    seen = {}

    def fake_train(config, out, **kwargs):
        seen["config"] = config
        raise SystemExit(0)

    monkeypatch.setattr("mjpid.learning.train.train", fake_train)
    with pytest.raises(SystemExit):
        args = ["--objective", "return", "--tuner-inputs", "plant", "--feedforward", "identifier"]
        cli.main(["train", "--gain-bounds", "0.25", "3", *args, "--out", str(tmp_path / "r")])
    agent = seen["config"].agent
    assert agent.gain_bounds == (0.25, 3.0) and agent.objective == "return"
    assert (agent.tuner_inputs, agent.feedforward) == ("plant", "identifier")
    status = cli.main(["train", "--gain-bounds", "1.5", "3", "--out", str(tmp_path / "s")])
    err = capsys.readouterr().err
    assert status == 2
    assert err.startswith("mjpid train: error: ") and "0 < low < 1 < high" in err
    assert len(err.strip().splitlines()) == 1


def test_a_checkpoint_written_before_gain_bounds_loads_with_its_old_meaning(tmp_path):
    from mjpid.control import CascadeDesign
    from mjpid.learning.checkpoint import load_checkpoint, nets_from_checkpoint, write_payload

    nets = AgentNets((16, 16))
    config = TrainConfig().to_dict()
    del config["agent"]["gain_bounds"]  # as an older mjpid wrote it
    config["agent"]["gain_range"] = 0.5
    write_payload(
        tmp_path / "old.pt",
        {
            "format": "mjpid-adaptive-pid",
            "version": 2,
            "config": config,
            "design": CascadeDesign.load().to_dict(),
            "nets": nets.state_dict(),
            "optimizer": None,
            "progress": {"episodes": 1, "updates": 1, "wall_s": 1.0},
        },
    )
    payload = load_checkpoint(tmp_path / "old.pt")
    assert payload["config"].agent.gain_bounds == (0.5, 1.5)
    loaded = nets_from_checkpoint(payload)
    assert torch.equal(loaded.tuner.mlp.out.weight, nets.tuner.mlp.out.weight)
