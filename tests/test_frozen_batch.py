"""Frozen learned controllers over E environments (`mjpid.learning.frozen`): one
`AdaptivePID` acting for a batch flies, in every environment, the episode that
environment's own controller flies alone on the single dm_control environment
(`mjpid.tasks.load`, `run_episode`): positions, thrusts, gains and feed-forward every
step, to <= 1e-12 (bit for bit here). Checked for the shipped return-objective
checkpoint and for untrained nets with perturbed weights in the feed-forward variants
(the identifier feed-forward with a learned gain and the plant inputs; the x/y agents),
with one environment crashing mid-batch. And training's validation, its scenarios flown
as one batch, gives the costs it gives flown one after another."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from mjpid.apps.controllers import make_controller, shipped_checkpoints
from mjpid.control import CascadeDesign, CascadePID
from mjpid.control.batched import BatchedCascadePID, ControllerRows
from mjpid.eval.rollout import run_batch, run_episode
from mjpid.learning import validation
from mjpid.learning.agent import AdaptivePID
from mjpid.learning.checkpoint import load_checkpoint, nets_from_checkpoint
from mjpid.learning.config import AgentConfig, TrainConfig
from mjpid.learning.frozen import FrozenAgents, batch_of
from mjpid.learning.nets import AgentNets
from mjpid.tasks import load
from mjpid.tasks.batched import BatchedTrackingEnv

TOL = 1e-12
SECONDS = 4.0
# A payload heavier than the rotors can lift, picked up at 1 s: that vehicle comes down
# (its episode ends mid-batch, the others fly on).
CRASH = {"name": "too_heavy", "effects": [{"type": "payload", "mass_fraction": 2.5, "at": 1.0}]}


def _scenarios(tmp_path):
    crash = tmp_path / "too_heavy.json"
    crash.write_text(json.dumps(CRASH))
    return ["nominal", "wind_dryden", str(crash), "sensor_noise"]


def _perturbed(config: AgentConfig, seed: int) -> AgentNets:
    """Untrained nets with every weight moved (the output layers start at zero, which
    would fly the static gains and the nominal identifier exactly)."""
    torch.manual_seed(seed)
    nets = AgentNets.for_config(config)
    with torch.no_grad():
        for p in nets.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return nets


def _shipped():
    payload = load_checkpoint(shipped_checkpoints()["a2c16_return"])
    return nets_from_checkpoint(payload), payload["config"].agent, payload["design"]


VARIANTS = {
    "a2c16_return": _shipped,
    "feedforward_learned_gain_plant_inputs": lambda: (
        _perturbed(
            c := AgentConfig(
                objective="return",
                feedforward="identifier",
                identifier_prior="nominal",
                feedforward_gain="learned",
                tuner_inputs="plant",
            ),
            1,
        ),
        c,
        None,
    ),
    "outer_agents_tracking": lambda: (
        _perturbed(c := AgentConfig(objective="tracking", outer_agents=True), 2),
        c,
        None,
    ),
}


def _columns(episode):
    t = episode.trajectory
    return {
        "position": t.position,
        "thrusts": t.thrusts,
        "gains": t.gains,
        "feedforward": t.feedforward,
        "reward": t.reward,
    }


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_frozen_agents_fly_what_each_flies_alone(tmp_path, variant):
    nets, config, design = VARIANTS[variant]()
    scenarios = _scenarios(tmp_path)
    seeds = [0, 1, 0, 1]
    common = dict(backend="mujoco", random_init=True, time_limit=SECONDS)

    def agent(params, dt):
        return AdaptivePID(params, nets, config, dt, design=design, record=False)

    batch = BatchedTrackingEnv(
        "square", len(seeds), seeds=seeds, scenarios=scenarios, nthread=0, **common
    )
    ctrls = [agent(batch.params, batch.control_timestep) for _ in seeds]
    controller = batch_of(ctrls, batch.params, batch.control_timestep)
    assert isinstance(controller, FrozenAgents) and controller.num_envs == len(seeds)
    batched = run_batch(batch, controller)
    batch.close()
    ended = 0
    for i, (seed, scenario) in enumerate(zip(seeds, scenarios, strict=True)):
        env = load("square", seed=seed, scenario=scenario, **common)
        alone = run_episode(env, agent(env.physics.params, env.control_timestep()))
        assert batched[i].termination == alone.termination
        assert len(batched[i].trajectory.time) == len(alone.trajectory.time)
        for key, value in _columns(alone).items():
            worst = np.max(np.abs(_columns(batched[i])[key] - value))
            assert worst <= TOL, (variant, i, key, worst)
        ended += alone.terminated
    # the heavy payload's vehicle ended mid-batch; the others flew the whole episode
    assert ended == 1 and batched[2].terminated
    assert len(batched[2].trajectory.time) < len(batched[0].trajectory.time)
    if config.feedforward == "identifier":  # the feed-forward was on and moved
        assert np.ptp(batched[1].trajectory.feedforward) > 0


def test_batch_of_routes_each_kind_of_controller():
    env = load("square", seed=0)
    params, dt = env.physics.params, env.control_timestep()
    frozen = [make_controller("a2c16_return", params, dt, seed=k) for k in range(3)]
    assert isinstance(batch_of(frozen, params, dt), FrozenAgents)
    # learning online: each keeps its own nets -> row by row
    online = [make_controller("a2c16_return", params, dt, online=True) for _ in range(2)]
    assert isinstance(batch_of(online, params, dt), ControllerRows)
    # different weights -> row by row
    config = AgentConfig()
    other = [AdaptivePID(params, _perturbed(config, k), config, dt, record=False) for k in (3, 4)]
    assert isinstance(batch_of(other, params, dt), ControllerRows)
    assert isinstance(batch_of([CascadePID(params, dt=dt)] * 2, params, dt), BatchedCascadePID)
    assert isinstance(batch_of(frozen[:1], params, dt), ControllerRows)  # one: as alone
    with pytest.raises(Exception, match="frozen"):
        FrozenAgents(online[0])


@pytest.mark.parametrize(
    "variant",
    [
        "a2c16_return",
        # ~10 s; the same batch path as above with the feed-forward and plant inputs
        pytest.param("feedforward_learned_gain_plant_inputs", marks=pytest.mark.slow),
    ],
)
def test_validation_flown_as_one_batch_gives_the_single_path_costs(tmp_path, variant):
    nets, agent, design = VARIANTS[variant]()
    design = design or CascadeDesign.load()
    crash = tmp_path / "too_heavy.json"
    crash.write_text(json.dumps(CRASH))
    config = TrainConfig(
        agent=agent,
        validation_seconds=SECONDS,
        validation_scenarios=(*TrainConfig().validation_scenarios, str(crash)),
    )
    pid = validation.pid_costs(config, design)
    pid_single = validation.pid_costs(config, design, batch=False)
    assert list(pid) == list(pid_single) == list(config.validation_scenarios)
    assert all(_close(pid[s], pid_single[s]) for s in pid), (pid, pid_single)
    batched = validation.frozen_costs(config, design, nets)
    single = validation.frozen_costs(config, design, nets, batch=False)
    assert list(batched) == list(single) == list(config.validation_scenarios)
    for s in single:
        assert batched[s]["terminated"] == single[s]["terminated"]
        assert _close(batched[s]["cost_m"], single[s]["cost_m"]), s
    # the heavy payload ends its flight before the settled window (no cost: NaN); the
    # others flew to the end and have one
    assert single[str(crash)]["terminated"] and np.isnan(single[str(crash)]["cost_m"])
    flown = [r for s, r in single.items() if s != str(crash)]
    assert not any(r["terminated"] for r in flown) and all(r["cost_m"] > 0 for r in flown)


def _close(a: float, b: float) -> bool:
    return (np.isnan(a) and np.isnan(b)) or abs(a - b) <= TOL
