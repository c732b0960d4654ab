"""`mjpid bench`: throughput against the physics limit, every figure measured in one run.

Each figure is the median of several repetitions. Real-time factor = simulated seconds
per wall-clock second (100 Hz control, 1 ms physics).

- physics_only: raw mj_step on the scene model, the ceiling for everything else;
- env_static_pid: the static PID flying the square through the dm_control environment;
- analytic backends: Eq. 1 and rigid body through the same environment (one vehicle),
  and their numpy models stepping N vehicles at once;
- controller: cost per control step of the static PID, the adaptive PID forward only,
  and the adaptive PID with its learning update (amortised over the rollout);
- gym_gain_tuning: the static PID's flight through `mjpid/GainTuning-v0` (action 0: the
  same flight) against the dm_env loop, repetitions interleaved, and their ratio;
- training: A3C with 1 and 2 workers (per-worker rate, aggregate, scaling) and A2C;
- ray (full bench only, where Ray is installed; a local Ray instance): A3C with 2 worker
  actors beside the `mp` engine's 2 workers (per-worker ratio), and the parameter
  server's update rate with no environment work (`bench_parameter_server`), the bytes of
  one update's messages and the worker count at which one parameter server saturates.
"""

from __future__ import annotations

import importlib.util
import statistics
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np
import torch

from mjpid.control import CascadePID
from mjpid.learning.agent import AdaptivePID, apply_update, make_optimizer
from mjpid.learning.config import AgentConfig, TrainConfig
from mjpid.learning.nets import AgentNets
from mjpid.learning.run_folder import read_metrics_log
from mjpid.learning.train import train
from mjpid.paths import DEFAULT_SCENE
from mjpid.sim.eq1 import Eq1Model
from mjpid.sim.physics import make_physics
from mjpid.sim.rigid_body import RigidBodyModel
from mjpid.sim.state import QuadState
from mjpid.tasks import load

CONTROL_DT = 0.01


def _median_rate(fn, reps: int) -> float:
    """Median over `reps` of fn() -> (units done, seconds)."""
    rates = []
    for _ in range(reps):
        done, seconds = fn()
        rates.append(done / seconds)
    return statistics.median(rates)


def bench_physics(steps: int, reps: int) -> dict:
    physics = make_physics("mujoco", DEFAULT_SCENE)
    m, d = physics.model.ptr, physics.data.ptr
    mujoco.mj_resetDataKeyframe(m, d, 0)

    def run():
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, steps)
        return steps, time.perf_counter() - t0

    rate = _median_rate(run, reps)
    return {
        "steps_per_s": rate,
        "realtime_factor": rate * m.opt.timestep,
        "steps": steps,
        "reps": reps,
    }


def _fly(env, controller, seconds: float) -> tuple[float, float]:
    """Fly `seconds` of the env with the controller (no recording); (sim s, wall s)."""
    controller.reset()
    ts = env.reset()
    steps = round(seconds / env.control_timestep())
    t0 = time.perf_counter()
    for _ in range(steps):
        ts = env.step(controller.act(ts.observation).thrusts)
        if ts.last():
            ts = env.reset()
    return steps * env.control_timestep(), time.perf_counter() - t0


def bench_env(backend: str, seconds: float, reps: int) -> dict:
    env = load("square", backend=backend, seed=0)
    controller = CascadePID(env.physics.params, dt=env.control_timestep())
    rate = _median_rate(lambda: _fly(env, controller, seconds), reps)
    return {"realtime_factor": rate, "seconds": seconds, "reps": reps}


def bench_gym(seconds: float, reps: int) -> dict:
    """GainTuning-v0 through `gymnasium.make` (its wrappers included) with action 0, which
    flies the static PID, against the dm_env loop; repetitions alternate between the two
    so that a busy machine slows both alike."""
    import gymnasium

    import mjpid.gym  # noqa: F401  (registers the environments)

    env = load("square", backend="mujoco", seed=0)
    controller = CascadePID(env.physics.params, dt=env.control_timestep())
    genv = gymnasium.make("mjpid/GainTuning-v0", task="square")
    zero = np.zeros(genv.action_space.shape, dtype=np.float32)

    def fly_gym():
        genv.reset(seed=0)
        steps = round(seconds / CONTROL_DT)
        t0 = time.perf_counter()
        for _ in range(steps):
            _, _, terminated, truncated, _ = genv.step(zero)
            if terminated or truncated:
                genv.reset()
        return steps * CONTROL_DT, time.perf_counter() - t0

    dm, gym = [], []
    for _ in range(reps):
        dm.append(_median_rate(lambda: _fly(env, controller, seconds), 1))
        gym.append(_median_rate(fly_gym, 1))
    genv.close()
    dm_rate, gym_rate = statistics.median(dm), statistics.median(gym)
    return {
        "realtime_factor": gym_rate,
        "dm_env_realtime_factor": dm_rate,
        "ratio_to_dm_env": gym_rate / dm_rate,
        "seconds": seconds,
        "reps": reps,
    }


def bench_batched(model_cls, sizes, seconds: float, reps: int) -> dict:
    """The numpy model stepping N vehicles at hover thrust (10 physics steps per control step)."""
    physics = make_physics("mujoco", DEFAULT_SCENE)
    model = model_cls(physics.params)
    out = {}
    for n in sizes:
        x0 = model.from_state(QuadState.hover(n))
        thrusts = np.full((n, 4), physics.params.hover_thrust)
        control_steps = max(1, round(seconds / CONTROL_DT))

        def run(x0=x0, thrusts=thrusts, control_steps=control_steps):
            x = x0
            t0 = time.perf_counter()
            for _ in range(control_steps):
                x = model.step(x, thrusts, 10)
            return control_steps * CONTROL_DT, time.perf_counter() - t0

        rate = _median_rate(run, reps)
        out[str(n)] = {"realtime_factor": rate, "vehicle_realtime_factor": rate * n}
    return out


def _physics_rate(model, data, steps: int) -> float:
    """mj_step on one MjData, one core: the physics-only reference, real-time factor."""
    mujoco.mj_resetDataKeyframe(model, data, 0)
    t0 = time.perf_counter()
    mujoco.mj_step(model, data, steps)
    return steps * model.opt.timestep / (time.perf_counter() - t0)


def _interleaved(fn, reference, cores: int, reps: int) -> dict:
    """A B A B: reference() (physics-only real-time factor of one core), then fn()
    (aggregate real-time factor), `reps` times; efficiency = median over the pairs of
    fn / (cores x reference)."""
    pairs = [(reference(), fn()) for _ in range(reps)]
    ratios = [b / (cores * a) for a, b in pairs]
    return {
        "realtime_factor": statistics.median(b for _, b in pairs),
        "physics_realtime_factor": statistics.median(a for a, _ in pairs),
        "cores": cores,
        "efficiency": statistics.median(ratios),
    }


def bench_batched_physics(sizes, vehicle_seconds: float, reps: int, nthread: int = 2) -> dict:
    """E vehicles at hover thrust, 10 physics steps per control period, no controller:
    the batched plant (`mujoco.rollout`, `nthread` threads) against a Python loop over
    E MjData (one core), each interleaved with the one-core physics reference."""
    from mjpid.sim.batched import BatchedMujocoPlant

    ref_model = load_scene_model()
    ref_data = mujoco.MjData(ref_model)
    out = {}
    for e in sizes:
        periods = max(5, round(vehicle_seconds / e / CONTROL_DT))
        plant = BatchedMujocoPlant(DEFAULT_SCENE, e, nthread=nthread)
        plant.set_states(np.arange(e), QuadState.hover(e))
        thrusts = np.tile(plant.params.hover_thrust, (e, 1))
        datas = [mujoco.MjData(plant.nominal) for _ in range(e)]
        for d in datas:
            mujoco.mj_resetDataKeyframe(plant.nominal, d, 0)

        def rollout(plant=plant, thrusts=thrusts, periods=periods, e=e):
            plant.set_states(np.arange(e), QuadState.hover(e))
            t0 = time.perf_counter()
            for _ in range(periods):
                plant.advance(thrusts, None, 10)
            return e * periods * CONTROL_DT / (time.perf_counter() - t0)

        def loop(plant=plant, datas=datas, thrusts=thrusts, periods=periods, e=e):
            m = plant.nominal
            t0 = time.perf_counter()
            for _ in range(periods):
                for i, d in enumerate(datas):
                    d.ctrl[:] = thrusts[i]
                    mujoco.mj_step(m, d, 10)
            return e * periods * CONTROL_DT / (time.perf_counter() - t0)

        steps = max(2000, round(e * periods * 10 / max(1, min(nthread, e))))
        ref = lambda steps=steps: _physics_rate(ref_model, ref_data, steps)  # noqa: E731
        out[str(e)] = {
            "rollout": _interleaved(rollout, ref, max(1, min(nthread, e)), reps),
            "python_loop": _interleaved(loop, ref, 1, reps),
        }
        plant.close()
    return out


def load_scene_model():
    return make_physics("mujoco", DEFAULT_SCENE).model.ptr


def bench_batched_env(
    sizes, vehicle_seconds: float, reps: int, nthread: int = 2, profile_size: int = 64
) -> dict:
    """The batched static PID flying the square on E MuJoCo vehicles (the batched task,
    `BatchedCascadePID`, the rollout plant on `nthread` threads), vehicles restarted as
    their episodes end; each size's rate interleaved with the one-core physics
    reference. Efficiency = aggregate real-time factor / (cores x physics).
    one_core: the same on the calling thread alone (rollout nthread=0), E > 1: the
    per-core efficiency, which a loaded machine cannot take from a second thread.

    profile: where a control step's time goes at E = profile_size, us per vehicle.
    """
    from mjpid.control.batched import BatchedCascadePID
    from mjpid.tasks.batched import BatchedTrackingEnv

    ref_model = load_scene_model()
    ref_data = mujoco.MjData(ref_model)
    out: dict = {"nthread": nthread, "sizes": {}, "one_core": {}}
    runs = [(e, nthread, "sizes") for e in sizes] + [(e, 0, "one_core") for e in sizes if e > 1]
    for e, threads, key in runs:
        env = BatchedTrackingEnv("square", e, seed=0, nthread=threads)
        pid = BatchedCascadePID(env.params, e, dt=env.control_timestep)
        steps = max(20, round(vehicle_seconds / e / env.control_timestep))
        state = {"obs": env.reset()}

        def fly(env=env, pid=pid, steps=steps, e=e, state=state):
            obs = state["obs"]
            t0 = time.perf_counter()
            for _ in range(steps):
                step = env.step(pid.act(obs).thrusts)
                obs = step.observation
                if step.done.any():
                    ended = np.nonzero(step.done)[0]
                    obs = env.reset(ended)
                    pid.reset(ended)
            state["obs"] = obs
            return e * steps * env.control_timestep / (time.perf_counter() - t0)

        fly()  # warm up (allocations, the first rollout)
        cores = max(1, min(threads, e))
        ref_steps = max(2000, round(e * steps * 10 / cores))
        ref = lambda n=ref_steps: _physics_rate(ref_model, ref_data, n)  # noqa: E731
        out[key][str(e)] = _interleaved(fly, ref, cores, reps)
        if e == profile_size and key == "sizes":
            out["profile"] = _profile_batched_step(env, pid, state["obs"], steps)
        env.close()
    return out


def _profile_batched_step(env, pid, obs, steps: int) -> dict:
    """Wall time per control step and vehicle, us: controller, physics (the plant's
    advance), task (reward, termination, observation: the rest of `step`)."""
    plant = env.plant
    advance = plant.advance
    spent = {"controller": 0.0, "physics": 0.0, "step": 0.0}

    def timed_advance(*args):
        t = time.perf_counter()
        advance(*args)
        spent["physics"] += time.perf_counter() - t

    plant.advance = timed_advance
    try:
        for _ in range(steps):
            t0 = time.perf_counter()
            thrusts = pid.act(obs).thrusts
            t1 = time.perf_counter()
            step = env.step(thrusts)
            spent["controller"] += t1 - t0
            spent["step"] += time.perf_counter() - t1
            obs = step.observation
            if step.done.any():
                ended = np.nonzero(step.done)[0]
                obs = env.reset(ended)
                pid.reset(ended)
    finally:
        del plant.advance
    scale = 1e6 / (steps * env.num_envs)
    physics = spent["physics"] * scale
    return {
        "num_envs": env.num_envs,
        "controller_us": spent["controller"] * scale,
        "physics_us": physics,
        "task_us": spent["step"] * scale - physics,
        "physics_share": spent["physics"] / (spent["controller"] + spent["step"]),
    }


def bench_controllers(seconds: float, reps: int) -> dict:
    """Per control step, on observations recorded from a static-PID flight (no physics)."""
    env = load("square", seed=0)
    params = env.physics.params
    pid = CascadePID(params)
    obs = []
    ts = env.reset()
    for _ in range(round(seconds / CONTROL_DT)):
        obs.append(ts.observation)
        ts = env.step(pid.act(ts.observation).thrusts)

    def per_step(controller, update=None):
        def run():
            controller.reset()
            t0 = time.perf_counter()
            for o in obs:
                controller.act(o)
                if update is not None and controller.ready():
                    update()
            return len(obs), time.perf_counter() - t0

        return 1e6 / _median_rate(run, reps)

    config = AgentConfig()
    nets = AgentNets(config.hidden)
    frozen = AdaptivePID(params, nets, config, record=False)
    learner = AdaptivePID(params, nets, config)
    optimizer = make_optimizer(nets, config)

    def update():
        terms = learner.losses(learner.take_batch())
        apply_update(nets, optimizer, terms.total, config.grad_clip)

    return {
        "static_pid_us": per_step(pid),
        "adaptive_forward_us": per_step(frozen),
        "adaptive_learning_us": per_step(learner, update),
        "rollout_length": config.rollout_length,
    }


def bench_training(
    algo: str, workers: int, episodes: int, seconds: float, engine: str = "mp"
) -> dict:
    """Train for real (temporary folder) and read the per-episode rates from its log.

    per_worker: mean over episodes of simulated / wall seconds of that episode (measured
    while the other workers ran too); aggregate: per_worker x workers; end_to_end: all
    simulated seconds over the whole run's wall time, start-up included.
    """
    config = TrainConfig(
        algo=algo,
        workers=workers,
        episodes=episodes,
        episode_seconds=seconds,
        seed=0,
        checkpoint_every=episodes,
    )
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        train(config, Path(tmp) / "run", progress=False, engine=engine)
        wall = time.perf_counter() - t0
        lines = read_metrics_log(Path(tmp) / "run" / "metrics.jsonl")
    rates = [m["charts/realtime_factor"] for m in lines]
    # Skip each worker's first episode (imports, allocations) when there are more.
    seen, steady = set(), []
    for m in lines:
        if m["worker"] in seen or len(lines) <= workers:
            steady.append(m["charts/realtime_factor"])
        seen.add(m["worker"])
    per_worker = statistics.median(steady or rates)
    sim = sum(m["charts/sim_seconds"] for m in lines)
    return {
        "per_worker_realtime_factor": per_worker,
        "aggregate_realtime_factor": per_worker * (workers if algo == "a3c" else 1),
        "end_to_end_realtime_factor": sim / wall,
        "episodes": episodes,
        "episode_seconds": seconds,
    }


def bench_batched_training(
    sizes, seconds: float, reps: int, nthread: int = 2, algo: str = "a2c", workers: int = 1
) -> dict:
    """Training on batched environments, for real (temporary folder): A2C with E lockstep
    environments (`train --algo a2c --envs E`), or A3C with `workers` processes of E
    each (`train --algo a3c --workers W --envs E`), one round of E episodes of `seconds`
    per worker. Aggregate real-time factor = each worker's simulated seconds over its
    round's wall time, summed over the workers (they run at once), interleaved with the
    one-core physics reference. Efficiency = aggregate / (cores x physics), cores = the
    rollout threads (A2C) or the workers (A3C)."""
    ref_model = load_scene_model()
    ref_data = mujoco.MjData(ref_model)
    out = {}
    for e in sizes:
        config = TrainConfig(
            algo=algo,
            workers=workers,
            envs=e,
            episodes=workers * e,
            episode_seconds=seconds,
            seed=0,
            checkpoint_every=workers * e,
        )

        def run(config=config):
            with tempfile.TemporaryDirectory() as tmp:
                train(config, Path(tmp) / "run", progress=False)
                lines = read_metrics_log(Path(tmp) / "run" / "metrics.jsonl")
            rate = 0.0
            for w in {m["worker"] for m in lines}:
                mine = [m for m in lines if m["worker"] == w]
                rate += sum(m["charts/sim_seconds"] for m in mine) / max(
                    m["charts/wall_s"] for m in mine
                )
            return rate

        cores = workers if algo == "a3c" else max(1, min(nthread, e))
        steps = max(2000, round(e * workers * seconds * 1000 / cores))
        ref = lambda n=steps: _physics_rate(ref_model, ref_data, n)  # noqa: E731
        out[str(e)] = {**_interleaved(run, ref, cores, reps), "workers": workers}
    return out


def bench_gym_vector(num_envs: int, seconds: float, reps: int) -> dict:
    """GainTuning-v0 over `num_envs` environments, action 0: the native vector env
    (`gymnasium.make_vec(..., vectorization_mode="vector_entry_point")`, one process,
    the batched plant) against `AsyncVectorEnv` over single environments (one process
    each), repetitions alternating; aggregate real-time factors and their ratio."""
    import gymnasium

    import mjpid.gym  # noqa: F401  (registers the environments)

    kwargs = {"task": "square"}
    native = gymnasium.make_vec(
        "mjpid/GainTuning-v0", num_envs, vectorization_mode="vector_entry_point", **kwargs
    )
    spread = gymnasium.make_vec(
        "mjpid/GainTuning-v0", num_envs, vectorization_mode="async", **kwargs
    )
    steps = max(10, round(seconds / CONTROL_DT))

    def fly(venv):
        venv.reset(seed=0)
        zero = np.zeros(venv.action_space.shape, dtype=np.float32)
        t0 = time.perf_counter()
        for _ in range(steps):
            venv.step(zero)
        return num_envs * steps * CONTROL_DT / (time.perf_counter() - t0)

    try:
        pairs = [(fly(native), fly(spread)) for _ in range(reps)]
    finally:
        native.close()
        spread.close()
    return {
        "num_envs": num_envs,
        "realtime_factor": statistics.median(a for a, _ in pairs),
        "async_realtime_factor": statistics.median(b for _, b in pairs),
        "ratio_to_async": statistics.median(a / b for a, b in pairs),
    }


class _EchoWorker:
    """A worker actor with no environment: answers every weights message at once with
    the same gradient, so the driver's loop is all that is timed."""

    def __init__(self, gradient):
        self.gradient = gradient

    def reply(self, weights):
        return self.gradient


def bench_parameter_server(workers: int, seconds: float) -> dict:
    """The parameter server's update rate with no environment work, updates/s: in process
    (`apply_gradients` on a flat gradient and the flat weights out, as `train_ray` does
    per update), and through Ray with `workers` echo actors (ray.wait, ray.get, apply,
    weights back: the driver loop of `train_ray`). Ray must be connected."""
    import ray

    from mjpid.learning.a3c import apply_gradients, make_shared_optimizer
    from mjpid.learning.ray_engine import flat_gradients, flat_weights, unflatten

    config = TrainConfig(algo="a3c", workers=workers)
    nets = AgentNets.for_config(config.agent)
    optimizer = make_shared_optimizer(nets, config)
    for p in nets.parameters():
        p.grad = torch.randn_like(p) * 1e-3
    gradient = flat_gradients(nets)

    def update(flat) -> np.ndarray:
        apply_gradients(nets, optimizer, unflatten(nets, flat))
        return flat_weights(nets)

    t0, done = time.perf_counter(), 0
    while time.perf_counter() - t0 < seconds / 4:
        update(gradient)
        done += 1
    in_process = done / (time.perf_counter() - t0)

    actors = [ray.remote(num_cpus=1)(_EchoWorker).remote(gradient) for _ in range(workers)]
    try:
        pending = {a.reply.remote(None): a for a in actors}
        ray.get(list(pending))  # the actors are up
        pending = {a.reply.remote(None): a for a in actors}
        t0, done = time.perf_counter(), 0
        while time.perf_counter() - t0 < seconds:
            ready, _ = ray.wait(list(pending), num_returns=1)
            actor = pending.pop(ready[0])
            weights = update(ray.get(ready[0]))
            pending[actor.reply.remote(weights)] = actor
            done += 1
        through_ray = done / (time.perf_counter() - t0)
    finally:
        for a in actors:
            ray.kill(a)
    return {
        "in_process_updates_per_s": in_process,
        "ray_updates_per_s": through_ray,
        "echo_workers": workers,
        "gradient_bytes": gradient.nbytes,
        "weights_bytes": flat_weights(nets).nbytes,
    }


def bench_ray(seconds: float, episodes: int, mp_a3c2: dict) -> dict:
    """The Ray engine on a local instance: A3C with 2 worker actors (as `bench_training`),
    its per-worker rate against the `mp` engine's (`mp_a3c2`, measured just before), the
    parameter server's rate, and the worker count at which it would saturate: its Ray
    update rate over one worker's update rate in training (per-worker real-time factor x
    control steps per second / L)."""
    from mjpid.learning.ray_engine import connected

    with connected(None, num_cpus=2):
        ray2 = bench_training("a3c", 2, episodes, seconds, engine="ray")
        ps = bench_parameter_server(2, 3.0)
    per_worker_updates = (
        ray2["per_worker_realtime_factor"] / CONTROL_DT / AgentConfig().rollout_length
    )
    return {
        "workers_2_per_worker_realtime_factor": ray2["per_worker_realtime_factor"],
        "workers_2_realtime_factor": ray2["aggregate_realtime_factor"],
        "workers_2_end_to_end_realtime_factor": ray2["end_to_end_realtime_factor"],
        "per_worker_ratio_to_mp": ray2["per_worker_realtime_factor"]
        / mp_a3c2["per_worker_realtime_factor"],
        "parameter_server": ps,
        "per_worker_updates_per_s": per_worker_updates,
        "saturation_workers": ps["ray_updates_per_s"] / per_worker_updates,
    }


BATCH_SIZES = (1, 16, 64, 256)


def run_batched_bench(quick: bool = False) -> dict:
    """The batched rows alone (`mjpid bench --only batched`)."""
    torch.set_num_threads(1)
    reps = 3 if quick else 5
    vehicle_seconds = 4.0 if quick else 20.0
    t0 = time.perf_counter()
    physics = bench_batched_physics(BATCH_SIZES, vehicle_seconds, reps)
    env = bench_batched_env(BATCH_SIZES, vehicle_seconds, reps)
    training = bench_batched_training(
        (1, 16) if quick else BATCH_SIZES, 1.0 if quick else 2.0, 2 if quick else 3
    )
    a3c = bench_batched_training(
        (1, 16) if quick else BATCH_SIZES,
        1.0 if quick else 2.0,
        2 if quick else 3,
        algo="a3c",
        workers=2,
    )
    vector = bench_gym_vector(8, 2.0 if quick else 10.0, 2 if quick else 3)
    return {
        "gym_vector": vector,
        "quick": quick,
        "batched_physics": physics,
        "batched_env_static_pid": env,
        "train_a2c_batched": training,
        "train_a3c_batched": a3c,
        "wall_s": time.perf_counter() - t0,
    }


def run_bench(quick: bool = False, only: str | None = None) -> dict:
    if only == "batched":
        return run_batched_bench(quick)
    torch.set_num_threads(1)
    reps = 3 if quick else 5
    sim = 5.0 if quick else 20.0
    t0 = time.perf_counter()
    physics = bench_physics(20_000 if quick else 100_000, reps)
    env = bench_env("mujoco", sim, reps)
    eq1 = bench_env("eq1", sim / 4, reps)
    rigid = bench_env("rigid_body", sim / 4, reps)
    gym = bench_gym(sim, reps)
    sizes = (1, 16, 256) if quick else (1, 16, 256, 1024)
    batched_eq1 = bench_batched(Eq1Model, sizes, 0.5 if quick else 2.0, reps)
    batched_rigid = bench_batched(RigidBodyModel, sizes, 0.5 if quick else 2.0, reps)
    controllers = bench_controllers(sim, reps)
    a3c1 = bench_training("a3c", 1, 2 if quick else 4, 5.0 if quick else 25.0)
    a3c2 = bench_training("a3c", 2, 4 if quick else 8, 5.0 if quick else 25.0)
    a2c = bench_training("a2c", 1, 2 if quick else 4, 5.0 if quick else 25.0)
    ray = None
    if not quick and importlib.util.find_spec("ray") is not None:
        ray = bench_ray(25.0, 8, a3c2)
    batched = run_batched_bench(quick)
    physics_rtf = physics["realtime_factor"]
    return {
        **{k: v for k, v in batched.items() if k not in ("quick", "wall_s")},
        "quick": quick,
        "physics_only": physics,
        "env_static_pid": {**env, "ratio_to_physics": env["realtime_factor"] / physics_rtf},
        "env_eq1_static_pid": eq1,
        "env_rigid_body_static_pid": rigid,
        "gym_gain_tuning": gym,
        "batched_eq1": batched_eq1,
        "batched_rigid_body": batched_rigid,
        "controller_per_step": controllers,
        "train_a3c": {
            "workers_1_realtime_factor": a3c1["aggregate_realtime_factor"],
            "workers_2_realtime_factor": a3c2["aggregate_realtime_factor"],
            "workers_2_per_worker_realtime_factor": a3c2["per_worker_realtime_factor"],
            "scaling_2": a3c2["aggregate_realtime_factor"] / a3c1["aggregate_realtime_factor"],
            "workers_1_end_to_end_realtime_factor": a3c1["end_to_end_realtime_factor"],
            "workers_2_end_to_end_realtime_factor": a3c2["end_to_end_realtime_factor"],
        },
        "train_a2c": {
            "realtime_factor": a2c["per_worker_realtime_factor"],
            "end_to_end_realtime_factor": a2c["end_to_end_realtime_factor"],
        },
        "train_ray": ray,
        "wall_s": time.perf_counter() - t0,
    }


def _batched_rows(r: dict) -> list[list[str]]:
    rows = []
    for e, v in r["batched_physics"].items():
        ro, lo = v["rollout"], v["python_loop"]
        rows.append(
            [
                f"physics only, {e} vehicles, mujoco.rollout ({ro['cores']} cores)",
                f"loop over MjData {lo['efficiency']:.2f}",
                f"{ro['realtime_factor']:.0f}x vehicle-s/s",
                f"{ro['efficiency']:.2f} of cores x physics",
            ]
        )
    env = r["batched_env_static_pid"]
    for e, v in env["sizes"].items():
        rows.append(
            [
                f"static PID, square, batched env, E = {e} ({v['cores']} cores)",
                f"physics {v['physics_realtime_factor']:.0f}x",
                f"{v['realtime_factor']:.0f}x vehicle-s/s",
                f"{v['efficiency']:.2f} of cores x physics",
            ]
        )
    for e, v in env.get("one_core", {}).items():
        rows.append(
            [
                f"static PID, square, batched env, E = {e}, one thread",
                f"physics {v['physics_realtime_factor']:.0f}x",
                f"{v['realtime_factor']:.0f}x vehicle-s/s",
                f"{v['efficiency']:.2f} of physics",
            ]
        )
    prof = env.get("profile")
    if prof is not None:
        rows.append(
            [
                f"  per vehicle and step at E = {prof['num_envs']}",
                f"PID {prof['controller_us']:.1f} us, task {prof['task_us']:.1f} us",
                f"physics {prof['physics_us']:.1f} us",
                f"physics share {prof['physics_share']:.2f}",
            ]
        )
    for e, v in r["train_a2c_batched"].items():
        rows.append(
            [
                f"train A2C, E = {e} lockstep envs ({v['cores']} cores)",
                f"physics {v['physics_realtime_factor']:.0f}x",
                f"{v['realtime_factor']:.1f}x",
                f"{v['efficiency']:.2f} of cores x physics",
            ]
        )
    for e, v in r.get("train_a3c_batched", {}).items():
        rows.append(
            [
                f"train A3C, {v['workers']} workers x E = {e} envs ({v['cores']} cores)",
                f"physics {v['physics_realtime_factor']:.0f}x",
                f"{v['realtime_factor']:.1f}x",
                f"{v['efficiency']:.2f} of cores x physics",
            ]
        )
    v = r["gym_vector"]
    rows.append(
        [
            f"GainTuning-v0, {v['num_envs']} envs, native VectorEnv",
            f"AsyncVectorEnv {v['async_realtime_factor']:.0f}x",
            f"{v['realtime_factor']:.0f}x vehicle-s/s",
            f"{v['ratio_to_async']:.2f} of async",
        ]
    )
    return rows


def format_bench(r: dict) -> str:
    from mjpid.files import format_table

    if "physics_only" not in r:  # --only batched
        return (
            format_table(_batched_rows(r), ["what", "rate", "real-time factor", "ratio"])
            + f"\n({r['wall_s']:.0f} s, A B A B with the one-core physics, median of ratios)"
        )
    p = r["physics_only"]
    rows = [
        [
            "physics only (mj_step, scene)",
            f"{p['steps_per_s']:,.0f} steps/s",
            f"{p['realtime_factor']:.0f}x",
            "1.00",
        ],
        [
            "static PID, square, dm_control env",
            "",
            f"{r['env_static_pid']['realtime_factor']:.0f}x",
            f"{r['env_static_pid']['ratio_to_physics']:.2f}",
        ],
        [
            "static PID, square, Eq. 1 env",
            "",
            f"{r['env_eq1_static_pid']['realtime_factor']:.1f}x",
            "",
        ],
        [
            "static PID, square, rigid-body env",
            "",
            f"{r['env_rigid_body_static_pid']['realtime_factor']:.1f}x",
            "",
        ],
        [
            "static PID through Gymnasium GainTuning-v0",
            f"dm_env {r['gym_gain_tuning']['dm_env_realtime_factor']:.0f}x",
            f"{r['gym_gain_tuning']['realtime_factor']:.0f}x",
            f"{r['gym_gain_tuning']['ratio_to_dm_env']:.2f} of dm_env",
        ],
    ]
    for name, key in (("Eq. 1", "batched_eq1"), ("rigid body", "batched_rigid_body")):
        for n, v in r[key].items():
            rows.append(
                [
                    f"{name} model, {n} vehicles at once",
                    "",
                    f"{v['vehicle_realtime_factor']:.0f}x vehicle-s/s",
                    f"{v['vehicle_realtime_factor'] / p['realtime_factor']:.2f}",
                ]
            )
    c = r["controller_per_step"]
    rows += [
        ["static PID, per control step", f"{c['static_pid_us']:.1f} us", "", ""],
        ["adaptive PID forward, per step", f"{c['adaptive_forward_us']:.1f} us", "", ""],
        [
            f"adaptive PID + update every {c['rollout_length']}, per step",
            f"{c['adaptive_learning_us']:.1f} us",
            "",
            "",
        ],
    ]
    a3c, a2c = r["train_a3c"], r["train_a2c"]
    rows += [
        ["train A3C, 1 worker", "", f"{a3c['workers_1_realtime_factor']:.1f}x", ""],
        [
            "train A3C, 2 workers (aggregate)",
            f"{a3c['workers_2_per_worker_realtime_factor']:.1f}x per worker",
            f"{a3c['workers_2_realtime_factor']:.1f}x",
            f"scaling {a3c['scaling_2']:.2f}",
        ],
        ["train A2C, 1 environment", "", f"{a2c['realtime_factor']:.1f}x", ""],
    ]
    rows += _batched_rows(r)
    ray = r.get("train_ray")
    if ray is not None:
        ps = ray["parameter_server"]
        rows += [
            [
                "train A3C on Ray, 2 worker actors (aggregate)",
                f"{ray['workers_2_per_worker_realtime_factor']:.1f}x per worker",
                f"{ray['workers_2_realtime_factor']:.1f}x",
                f"{ray['per_worker_ratio_to_mp']:.2f} of mp per worker",
            ],
            [
                f"Ray parameter server, {ps['echo_workers']} echo workers, no env",
                f"{ps['ray_updates_per_s']:,.0f} updates/s",
                f"in process {ps['in_process_updates_per_s']:,.0f}/s",
                f"saturates at ~{ray['saturation_workers']:.0f} workers",
            ],
            [
                "Ray, one update's messages",
                f"{ps['gradient_bytes']:,} + {ps['weights_bytes']:,} B",
                f"{ray['per_worker_updates_per_s']:.0f} updates/s per worker",
                "",
            ],
        ]
    return (
        format_table(rows, ["what", "rate", "real-time factor", "ratio"])
        + f"\n({r['wall_s']:.0f} s, median of repetitions)"
    )
