"""`mjpid bench`'s batched figures: E vehicles stepped together (the analytic models, the
batched plant against the physics rate, the batched environment, its step profile),
batched A2C training and the Gymnasium vector environment (docs/batched.md)."""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from mjpid.apps.bench_timing import (
    CONTROL_DT,
    interleaved,
    load_scene_model,
    median_rate,
    physics_rate,
)
from mjpid.learning.config import TrainConfig
from mjpid.learning.run_folder import read_metrics_log
from mjpid.learning.train import train
from mjpid.paths import DEFAULT_SCENE
from mjpid.sim.physics import make_physics
from mjpid.sim.state import QuadState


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

        rate = median_rate(run, reps)
        out[str(n)] = {"realtime_factor": rate, "vehicle_realtime_factor": rate * n}
    return out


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
        ref = lambda steps=steps: physics_rate(ref_model, ref_data, steps)  # noqa: E731
        out[str(e)] = {
            "rollout": interleaved(rollout, ref, max(1, min(nthread, e)), reps),
            "python_loop": interleaved(loop, ref, 1, reps),
        }
        plant.close()
    return out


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
        ref = lambda n=ref_steps: physics_rate(ref_model, ref_data, n)  # noqa: E731
        out[key][str(e)] = interleaved(fly, ref, cores, reps)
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
        ref = lambda n=steps: physics_rate(ref_model, ref_data, n)  # noqa: E731
        out[str(e)] = {**interleaved(run, ref, cores, reps), "workers": workers}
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


#: The matrix bench's scenarios: a nominal plant, per-physics-step plant effects drawn
#: per seed (gusts, motor lag), sensor noise, and a payload changing the mass properties.
MATRIX_SCENARIOS = ("nominal", "wind_dryden", "motor_lag", "sensor_noise", "payload_60")


def bench_matrix(
    controllers, seconds: float, seeds: int, reps: int, scenarios=MATRIX_SCENARIOS
) -> dict:
    """`mjpid matrix`'s episodes per second, batched against alone, in this process (one
    core, what each pool worker does): per controller, its square x `scenarios` x `seeds`
    episodes of `seconds` on MuJoCo, flown as the matrix's units at one worker (one
    batch, `plan_units`, `_run_unit`) and one at a time (`_run_job`), alternating A B A
    B; ratio = the median over the pairs of batched / alone. Both include building the
    environments and controllers and the rows' metrics."""
    from mjpid.apps.matrix import _run_job, _run_unit, plan_units

    out = {}
    for spec in controllers:
        jobs = [
            {
                "controller": spec,
                "task": "square",
                "scenario": s,
                "seed": k,
                "backend": "mujoco",
                "seconds": seconds,
                "trace_seed": 0,
            }
            for s in scenarios
            for k in range(seeds)
        ]

        def alone(jobs=jobs):
            t0 = time.perf_counter()
            for job in jobs:
                _run_job(job)
            return len(jobs) / (time.perf_counter() - t0)

        def batched(jobs=jobs):
            t0 = time.perf_counter()
            for unit in plan_units(jobs, workers=1):
                _run_unit(unit)
            return len(jobs) / (time.perf_counter() - t0)

        pairs = [(alone(), batched()) for _ in range(reps)]
        out[spec] = {
            "episodes": len(jobs),
            "episode_seconds": seconds,
            "alone_episodes_per_s": statistics.median(a for a, _ in pairs),
            "batched_episodes_per_s": statistics.median(b for _, b in pairs),
            "ratio": statistics.median(b / a for a, b in pairs),
        }
    return out


def bench_frozen(spec: str, seconds: float, seeds: int, reps: int, validation_seconds: float):
    """A frozen learned checkpoint over a batch: one agent for all E (`FrozenAgents`)
    against one scalar agent per row (`ControllerRows`, how the matrix flew checkpoints
    before), on the same `BatchedTrackingEnv` (square x `MATRIX_SCENARIOS` x `seeds`,
    `seconds` s, MuJoCo, one thread), alternating A B A B, episodes per second; and one
    training validation of its nets (`TrainConfig`'s scenarios, `validation_seconds`
    each) flown one scenario after another (before) against as one batch (now), wall
    seconds. Ratios: the medians over the pairs."""
    from mjpid.apps.controllers import make_controller, shipped_checkpoints
    from mjpid.control.batched import ControllerRows
    from mjpid.eval.rollout import run_batch
    from mjpid.learning.checkpoint import load_checkpoint, nets_from_checkpoint
    from mjpid.learning.frozen import FrozenAgents
    from mjpid.learning.validation import frozen_costs
    from mjpid.tasks.batched import BatchedTrackingEnv

    cases = [(s, k) for s in MATRIX_SCENARIOS for k in range(seeds)]

    def fly(together: bool) -> float:
        t0 = time.perf_counter()
        env = BatchedTrackingEnv(
            "square",
            len(cases),
            seeds=[k for _, k in cases],
            scenarios=[s for s, _ in cases],
            nthread=0,
            random_init=True,
            time_limit=seconds,
        )
        params, dt = env.params, env.control_timestep
        ctrls = [make_controller(spec, params, dt, seed=k) for _, k in cases]
        run_batch(env, FrozenAgents.of(ctrls, params, dt) if together else ControllerRows(ctrls))
        env.close()
        return len(cases) / (time.perf_counter() - t0)

    pairs = [(fly(False), fly(True)) for _ in range(reps)]
    payload = load_checkpoint(shipped_checkpoints().get(spec, spec))
    nets = nets_from_checkpoint(payload)
    config = TrainConfig(agent=payload["config"].agent, validation_seconds=validation_seconds)

    def validate(batch: bool) -> float:
        t0 = time.perf_counter()
        frozen_costs(config, payload["design"], nets, batch=batch)
        return time.perf_counter() - t0

    walls = [(validate(False), validate(True)) for _ in range(reps)]
    return {
        "controller": spec,
        "episodes": len(cases),
        "episode_seconds": seconds,
        "rows_episodes_per_s": statistics.median(a for a, _ in pairs),
        "batched_episodes_per_s": statistics.median(b for _, b in pairs),
        "ratio": statistics.median(b / a for a, b in pairs),
        "validation": {
            "scenarios": len(config.validation_scenarios),
            "seconds": validation_seconds,
            "one_by_one_s": statistics.median(a for a, _ in walls),
            "batched_s": statistics.median(b for _, b in walls),
            "ratio": statistics.median(a / b for a, b in walls),
        },
    }
