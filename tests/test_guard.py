"""The validation guard (`TrainConfig.guard_factor`): a validation worse than the best
by more than the tolerance sends the run back to best.pt's weights and scales every
learning rate down; checked by hand, end to end on a reproducible A2C run (resume
included), and the A3C workers' learning-rate factor."""

from __future__ import annotations

import json

import pytest
import torch

from mjpid.control import CascadeDesign
from mjpid.errors import ConfigError
from mjpid.learning import validation
from mjpid.learning.a3c import apply_gradients
from mjpid.learning.checkpoint import load_checkpoint
from mjpid.learning.config import AgentConfig, TrainConfig
from mjpid.learning.nets import AgentNets
from mjpid.learning.optim import make_optimizer
from mjpid.learning.run_folder import RunState
from mjpid.learning.train import train

SCENARIOS = ("val_inertia_170", "val_lag_sag")


def test_held_steps_by_hand():
    # (steps, mean, restored): 2 is the best; 3 and 5 went back to it; 4 was kept
    history = [(1, 1.0, False), (2, 0.8, False), (3, 0.9, True), (4, 0.81, False), (5, 2.0, True)]
    assert validation.held_steps(history) == [1, 2, 2, 4, 2]
    # a new best after a return is what later returns go back to
    assert validation.held_steps([(1, 1.0, False), (2, 0.5, False), (3, 0.7, True)]) == [1, 2, 2]
    assert validation.held_steps([(1, 1.0, False), (2, 0.5, False), (3, 0.6, True), (4, 0.4, False), (5, 0.9, True)]) == [1, 2, 2, 4, 4]  # fmt: skip


def test_the_guard_config_is_checked_in_one_line():
    with pytest.raises(ConfigError, match="validate_every"):
        TrainConfig(guard_factor=0.5)
    for bad in ({"guard_factor": 1.0}, {"guard_factor": -0.5}, {"guard_tolerance": -0.1}):
        with pytest.raises(ConfigError, match=r"guard_factor must be in \[0, 1\)"):
            TrainConfig(validate_every=100, **bad)
    # the learning-rate schedule and the guard run on A3C too (the workers' shared factor)
    TrainConfig(
        algo="a3c", validate_every=100, guard_factor=0.5, agent=AgentConfig(lr_decay_steps=10)
    )


def test_an_a3c_update_steps_at_the_shared_factor_by_hand():
    """Adam's first step moves each weight by lr g / (|g| + eps) (bias-corrected moments
    m = g, v = g^2); with the factor f the tuner's moves by f lr_tuner, the identification
    nets' by f lr_sysid."""
    agent = AgentConfig(lr_tuner=2e-3, lr_sysid=1e-3)
    nets = AgentNets.for_config(agent)
    optimizer = make_optimizer(nets, agent)
    before = [p.detach().clone() for p in nets.parameters()]
    grads = [torch.full_like(p, 0.5) for p in nets.parameters()]
    apply_gradients(nets, optimizer, grads, (agent, 0.25))
    tuner = {id(p) for p in nets.tuner_parameters(with_value=True)}
    for p, b in zip(nets.parameters(), before, strict=True):
        lr = agent.lr_tuner if id(p) in tuner else agent.lr_sysid
        expected = b - 0.25 * lr * 0.5 / (0.5 + 1e-8)
        torch.testing.assert_close(p.detach(), expected, rtol=0, atol=1e-12)
    assert [g["lr"] for g in optimizer.param_groups] == pytest.approx([5e-4, 2.5e-4])


def test_the_guard_goes_back_to_the_best_weights_by_hand(tmp_path, monkeypatch):
    """Flights replaced by set costs (the static PID's are all 1 m), so each mean ratio is
    known: 1.0, 0.8 (best), 0.85 (6 % worse: back to 0.8's weights, rates x 0.5), 0.81
    (1 % worse: within the 2 % tolerance, kept), 2.0 (back again, x 0.25)."""
    config = TrainConfig(
        validate_every=100,
        validation_scenarios=SCENARIOS,
        guard_factor=0.5,
        guard_tolerance=0.02,
        agent=AgentConfig(objective="return"),
    )
    nets = AgentNets.for_config(config.agent)
    state = RunState(config, CascadeDesign.load(), nets, make_optimizer(nets, config.agent))
    means = iter([1.0, 0.8, 0.85, 0.81, 2.0])
    monkeypatch.setattr(validation, "pid_costs", lambda *a, **k: dict.fromkeys(SCENARIOS, 1.0))

    def flights(*args, **kwargs):
        m = next(means)
        return {s: {"cost_m": m, "terminated": False} for s in SCENARIOS}

    monkeypatch.setattr(validation, "frozen_costs", flights)
    validator = validation.Validator(tmp_path, config, state.design)
    weights = {}
    logged = []
    for k in range(1, 6):
        with torch.no_grad():  # a stretch of "learning": every weight moves
            for p in nets.parameters():
                p.add_(0.01 * k)
        weights[k] = {n: v.clone() for n, v in nets.state_dict().items()}
        logged.append(validator.step(state, 100 * k))
    assert [line["validation/restored"] for line in logged] == [0, 0, 1, 0, 1]
    assert [line["validation/best_steps"] for line in logged] == [100, 200, 200, 200, 200]
    assert validator.guard_scale == 0.25 and validator.restores == 2
    # the run went on from validation 2's weights, and each validation kept its own
    now = nets.state_dict()
    assert all(torch.equal(now[n], weights[2][n]) for n in now)
    measured = load_checkpoint(validation.snapshot_path(tmp_path, 500))["nets"]
    assert all(torch.equal(measured[n], weights[5][n]) for n in measured)
    steps = [(100 * k, m, bool(line["validation/restored"])) for k, (m, line) in enumerate(zip([1.0, 0.8, 0.85, 0.81, 2.0], logged, strict=True), 1)]  # fmt: skip
    assert validation.held_steps(steps) == [100, 200, 200, 400, 200]
    # a resumed run counts the returns back from its log
    again = validation.Validator(tmp_path, config, state.design)
    again.resume([{**line, "validation/mean_ratio": m} for line, m in zip(logged, [1.0, 0.8, 0.85, 0.81, 2.0], strict=True)])  # fmt: skip
    assert again.guard_scale == 0.25 and again.best_steps == 200


def tiny(**kw) -> TrainConfig:
    base = {
        "algo": "a2c",
        "workers": 1,
        "envs": 2,
        "episodes": 8,
        "episode_seconds": 1.0,
        "scenario": "randomized",
        "seed": 1,
        "validate_every": 100,
        "validation_scenarios": SCENARIOS,
        "validation_seconds": 3.5,
        "guard_factor": 0.5,
        "guard_tolerance": 0.0,
        "checkpoint_every": 2,
        "agent": AgentConfig(objective="return", lr_tuner=0.05),
    }
    base.update(kw)
    return TrainConfig(**base)


def lines(run) -> list[dict]:
    return [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]


def test_a_guarded_a2c_run_goes_back_and_a_resumed_one_keeps_its_scale(tmp_path):
    """Two lockstep environments: each round logs two episodes, both validated (100 steps
    each), so the second validation of a round flies the weights the first left. Where the
    first went back, the second measures the best weights again: the best mean exactly.
    Stopped at 4 episodes (after a return) and resumed to 8, the run counts its scale back
    from the log (its later episodes are seeded afresh: docs/trust.md)."""
    run = tmp_path / "run"
    train(tiny(episodes=4), run, progress=False)
    first = lines(run)
    assert any(line["validation/restored"] for line in first), "the guard never acted"
    train(tiny(), run, resume=True, progress=False)
    logged = lines(run)
    assert len(logged) == 8 and logged[:4] == first
    paired = 0
    for k, line in enumerate(logged):
        returns = sum(x["validation/restored"] for x in logged[: k + 1])
        assert line["charts/lr_factor"] == 0.5**returns
        if line["validation/restored"] and k % 2 == 0:  # the round's second flies the best
            assert logged[k + 1]["validation/mean_ratio"] == line["validation/best_mean_ratio"]
            paired += 1
    assert paired
