"""`mjpid bench`'s figures of one vehicle: raw MuJoCo steps (the ceiling), the static PID
through the dm_control environment and through `mjpid/GainTuning-v0`, and the cost per
control step of the static and adaptive PID (forward, and with learning)."""

from __future__ import annotations

import statistics
import time

import mujoco
import numpy as np

from mjpid.apps.bench_timing import (
    CONTROL_DT,
    median_rate,
)
from mjpid.control import CascadePID
from mjpid.learning.agent import AdaptivePID
from mjpid.learning.config import AgentConfig
from mjpid.learning.nets import AgentNets
from mjpid.learning.optim import apply_update, make_optimizer
from mjpid.paths import DEFAULT_SCENE
from mjpid.sim.physics import make_physics
from mjpid.tasks import load


def bench_physics(steps: int, reps: int) -> dict:
    physics = make_physics("mujoco", DEFAULT_SCENE)
    m, d = physics.model.ptr, physics.data.ptr
    mujoco.mj_resetDataKeyframe(m, d, 0)

    def run():
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, steps)
        return steps, time.perf_counter() - t0

    rate = median_rate(run, reps)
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
    rate = median_rate(lambda: _fly(env, controller, seconds), reps)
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
        dm.append(median_rate(lambda: _fly(env, controller, seconds), 1))
        gym.append(median_rate(fly_gym, 1))
    genv.close()
    dm_rate, gym_rate = statistics.median(dm), statistics.median(gym)
    return {
        "realtime_factor": gym_rate,
        "dm_env_realtime_factor": dm_rate,
        "ratio_to_dm_env": gym_rate / dm_rate,
        "seconds": seconds,
        "reps": reps,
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

        return 1e6 / median_rate(run, reps)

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
