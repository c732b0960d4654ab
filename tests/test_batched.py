"""Batched experience: an episode flown in a batch equals the same episode flown alone.

Two independent references: (1) the same batched code at E = 1, vehicle by vehicle, and
(2) the single dm_control environment (`mjpid.tasks.load`) with the scalar `CascadePID`,
a separate implementation of the task, scenario plumbing and controller. Both to
<= 1e-12 on every backend, under scenarios with per-vehicle draws and events at their
own times, so no result depends on E.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from mjpid.control import CascadePID
from mjpid.control.batched import BatchedCascadePID
from mjpid.errors import ConfigError
from mjpid.sim.batched import make_batched_plant
from mjpid.sim.physics import make_physics
from mjpid.sim.state import QuadState
from mjpid.tasks import load
from mjpid.tasks import scenarios as scen
from mjpid.tasks.batched import BatchedTrackingEnv

BACKENDS = ("mujoco", "eq1", "rigid_body")
TOL = 1e-12
# Events at their own times (a payload picked up, a rotor weakening), plus a wind and
# sensor noise drawn per vehicle from each one's seed.
EVENTS = scen.Scenario(
    "events",
    (
        scen.Payload(0.4, at=0.35),
        scen.RotorFault((2,), 0.7, at=0.62),
        scen.Wind((2.0, 1.0, 0.0), turbulence="light"),
        scen.SensorNoise(position_std=0.01, rate_std=0.02, latency_steps=1),
        scen.InitialState(),
    ),
)


def fly_batched(backend, seeds, scenario, seconds=0.7, task="square"):
    """Fly a batch with the batched static PID: per step (true position (E, 3), reward
    (E,), thrusts (E, n)), and each vehicle's termination."""
    env = BatchedTrackingEnv(
        task, len(seeds), backend=backend, seeds=seeds, scenario=scenario, time_limit=seconds
    )
    pid = BatchedCascadePID(env.params, len(seeds), dt=env.control_timestep)
    obs = env.reset()
    rows = [(obs["true_position"].copy(), np.zeros(len(seeds)), None)]
    done = np.zeros(len(seeds), dtype=bool)
    while not done.all():
        out = pid.act(obs)
        step = env.step(out.thrusts, ~done)
        obs = step.observation
        rows.append((obs["true_position"].copy(), step.reward.copy(), out.thrusts.copy()))
        done |= step.done
    env.close()
    return rows, list(env.termination)


SLOW_ANALYTIC = pytest.mark.slow  # per-physics-step effects in numpy: ~10 s each


@pytest.mark.parametrize(
    "backend, scenario",
    [
        ("mujoco", "randomized"),
        ("mujoco", EVENTS),
        ("eq1", "randomized"),
        ("rigid_body", "randomized"),
        pytest.param("eq1", EVENTS, marks=SLOW_ANALYTIC),
        pytest.param("rigid_body", EVENTS, marks=SLOW_ANALYTIC),
    ],
)
def test_batch_equals_each_vehicle_alone(backend, scenario):
    seeds = [3, 11, 12]
    together, term = fly_batched(backend, seeds, scenario)
    for i, seed in enumerate(seeds):
        alone, term_alone = fly_batched(backend, [seed], scenario)
        assert len(alone) == len(together)
        for (p, r, f), (p1, r1, f1) in zip(together, alone, strict=True):
            assert np.abs(p[i] - p1[0]).max() <= TOL
            assert abs(r[i] - r1[0]) <= TOL
            if f is not None:
                assert np.abs(f[i] - f1[0]).max() <= TOL
        assert term[i] == term_alone[0]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("scenario", ["randomized", EVENTS])
def test_batch_equals_the_single_environment(backend, scenario):
    """Against the dm_control environment and the scalar PID, step by step."""
    seeds = [4, 9]
    together, term = fly_batched(backend, seeds, scenario)
    for i, seed in enumerate(seeds):
        env = load("square", backend=backend, seed=seed, scenario=scenario, time_limit=0.7)
        pid = CascadePID(env.physics.params, dt=env.control_timestep())
        ts = env.reset()
        worst = np.abs(ts.observation["true_position"] - together[0][0][i]).max()
        k = 0
        while not ts.last():
            thrusts = pid.act(ts.observation).thrusts
            ts = env.step(thrusts)
            k += 1
            p, r, f = together[k]
            worst = max(worst, np.abs(ts.observation["true_position"] - p[i]).max())
            worst = max(worst, abs(ts.reward - r[i]), np.abs(thrusts - f[i]).max())
        assert k == len(together) - 1
        assert worst <= TOL
        assert env.task.termination == term[i]


@pytest.mark.parametrize("backend", BACKENDS)
def test_crash_ends_the_same_step_as_alone(backend):
    """Rotors off from 0.5 m: the floor (MuJoCo's contacts, the analytic hull check)
    ends each vehicle's episode when it ends alone; the other flies on."""
    env = BatchedTrackingEnv("hover", 2, backend=backend, seed=0, point=(0, 0, 0.5))
    single = load("hover", backend=backend, seed=0, point=(0, 0, 0.5))
    env.reset()
    single.reset()
    hover = np.tile(env.params.hover_thrust, (2, 1))
    hover[0] = 0.0
    k = 0
    while True:
        step = env.step(hover)
        ts = single.step(np.zeros(4))
        k += 1
        assert step.terminated[0] == ts.last()
        assert not step.done[1]
        if ts.last():
            break
    assert env.termination[0] == single.task.termination == "crash"
    assert env.termination[1] is None and k > 5


@pytest.mark.parametrize("backend", BACKENDS)
def test_plant_steps_like_the_single_physics(backend):
    """The bare plant contract: random thrusts, E vehicles against E single physics."""
    rng = np.random.default_rng(1)
    e = 4
    plant = make_batched_plant(backend, num_envs=e)
    start = QuadState.from_euler(
        rng.normal(size=(e, 3)) + np.array([0.0, 0.0, 3.0]),
        0.2 * rng.normal(size=(e, 3)),
        0.2 * rng.normal(size=(e, 3)),
        0.2 * rng.normal(size=(e, 3)),
    )
    plant.set_states(np.arange(e), start)
    singles = []
    for i in range(e):
        ph = make_physics(backend)
        ph.reset()
        ph.set_vehicle_state(
            QuadState(
                *(a[i : i + 1] for a in (start.position, start.velocity)),
                start.quaternion[i : i + 1],
                start.body_rates[i : i + 1],
            )
        )
        singles.append(ph)
    for _ in range(30):
        thrusts = 1.6 + 0.3 * rng.normal(size=(e, 4))
        plant.advance(thrusts, None, 10)
        for i, ph in enumerate(singles):
            ph.set_control(thrusts[i])
            ph.step(10)
    s = plant.vehicle_state()
    for i, ph in enumerate(singles):
        assert np.abs(s.position[i] - ph.vehicle_position()).max() <= TOL
        assert np.abs(s.quaternion[i] - ph.quaternion()).max() <= TOL
        assert np.abs(s.body_rates[i] - ph.body_rates()).max() <= TOL
        assert plant.time[i] == ph.time()
    plant.close()


def test_bad_sizes_are_refused():
    with pytest.raises(ConfigError, match="num_envs"):
        make_batched_plant("mujoco", num_envs=0)
    with pytest.raises(ConfigError, match="backend"):
        make_batched_plant("warp", num_envs=2)


def test_a2c_envs_fly_the_same_run_as_lockstep_workers(tmp_path):
    """W x E = 1 x 2 and 2 x 1: the same environments, seeds and updates, bit for bit."""
    import torch

    from mjpid.learning.config import TrainConfig
    from mjpid.learning.train import train

    base = {"algo": "a2c", "episodes": 2, "episode_seconds": 1.0, "seed": 3}
    a = train(TrainConfig(workers=2, envs=1, **base), tmp_path / "a", progress=False)
    b = train(TrainConfig(workers=1, envs=2, **base), tmp_path / "b", progress=False)
    for (name, x), y in zip(a.nets.state_dict().items(), b.nets.state_dict().values(), strict=True):
        assert torch.equal(x, y), name
    assert a.updates == b.updates > 0


def test_envs_config_is_checked():
    from mjpid.learning.config import TrainConfig

    with pytest.raises(ConfigError, match="envs must be >= 1"):
        TrainConfig(algo="a2c", envs=0)
    assert TrainConfig(algo="a3c", envs=4).envs == 4  # W workers x E environments each


@pytest.mark.slow  # two A3C runs of worker processes: > 20 s
def test_a3c_workers_with_envs_train_checkpoint_and_resume(tmp_path):
    """A3C, 2 workers x 2 lockstep environments: episodes 1..N logged once each, E at a
    time per worker; resume continues the count and the checkpoint agrees with the log."""
    from mjpid.learning.checkpoint import load_checkpoint
    from mjpid.learning.config import TrainConfig
    from mjpid.learning.run_folder import read_metrics_log
    from mjpid.learning.train import train

    base = {"algo": "a3c", "workers": 2, "envs": 2, "episode_seconds": 0.6, "checkpoint_every": 2}
    run = tmp_path / "run"
    first = train(TrainConfig(episodes=4, **base), run, progress=False)
    assert first.episodes == 4 and first.updates > 0
    again = train(TrainConfig(episodes=6, **base), run, resume=True, progress=False)
    lines = read_metrics_log(run / "metrics.jsonl")
    assert [m["episode"] for m in lines] == list(range(1, 7))
    # Which worker claims a round is the scheduler's choice (a worker that starts late
    # under load may claim none); each claim is E = 2 episodes, so every worker logs pairs.
    per_worker = Counter(m["worker"] for m in lines)
    assert set(per_worker) <= {0, 1} and all(n % 2 == 0 for n in per_worker.values())
    assert all(m["charts/sim_seconds"] == pytest.approx(0.6) for m in lines)
    progress = load_checkpoint(run / "checkpoint.pt")["progress"]
    assert progress["episodes"] == 6 and progress["updates"] == again.updates > first.updates


def test_training_keeps_only_the_mass_models_in_use(tmp_path, monkeypatch):
    """A2C on the randomized scenario (new mass properties every episode) over many short
    episodes: the recompiled MuJoCo models alive at any time are at most the E vehicles'
    own (each holds MBs of MuJoCo buffers; before the fix every episode's model stayed in
    the plant's cache, ~3 MB of RSS per episode). Counted by weak references to every
    model `model_with_mass` returns, each time a new one is made."""
    import weakref

    import mjpid.sim.batched as batched_module
    from mjpid.learning.config import AgentConfig, TrainConfig
    from mjpid.learning.train import train

    made, alive = [], []
    compile_model = batched_module.model_with_mass

    def counted(*args, **kwargs):
        alive.append(sum(ref() is not None for ref in made))
        model = compile_model(*args, **kwargs)
        made.append(weakref.ref(model))
        return model

    monkeypatch.setattr(batched_module, "model_with_mass", counted)
    envs = 2
    config = TrainConfig(
        algo="a2c",
        workers=1,
        envs=envs,
        episodes=30,
        episode_seconds=0.1,
        scenario="randomized",
        checkpoint_every=100,
        agent=AgentConfig(rollout_length=5, objective="return"),
    )
    train(config, tmp_path / "run", progress=False)
    assert len(made) >= 10  # the scenario drew new mass properties in about half the episodes
    assert max(alive) <= envs  # before the fix: len(made) - 1, one per episode so far


@pytest.mark.parametrize("backend", ["eq1", "rigid_body"])
def test_analytic_plant_keeps_only_the_mass_models_in_use(backend):
    """The analytic plants' per-mass-configuration models: a vehicle's old one goes when
    no vehicle flies it any more (counted as live objects of the model class)."""
    import gc

    from mjpid.sim.eq1 import Eq1Model
    from mjpid.sim.rigid_body import RigidBodyModel

    cls = Eq1Model if backend == "eq1" else RigidBodyModel
    plant = make_batched_plant(backend, num_envs=2)
    params = plant.params
    before = sum(type(o) is cls for o in gc.get_objects())
    for k in range(40):
        props = scen.MassProperties(
            mass=params.mass * (1.0 + 0.01 * k),
            inertia=np.diag(params.inertia_tensor).copy(),
            com=np.zeros(3),
            axes=np.array([1.0, 0.0, 0.0, 0.0]),
        )
        plant.set_mass_properties(k % 2, props)
    gc.collect()
    after = sum(type(o) is cls for o in gc.get_objects())
    assert after - before <= 2  # one per vehicle; before the fix, 40
