"""How `mjpid bench` measures a figure: the median rate over repetitions (`median_rate`),
and a batched figure interleaved, repetition by repetition, with the raw physics rate it is
a ratio to (`interleaved`, `physics_rate`), so that both see the same machine load."""

from __future__ import annotations

import statistics
import time

import mujoco

from mjpid.paths import DEFAULT_SCENE
from mjpid.sim.physics import make_physics

CONTROL_DT = 0.01


def median_rate(fn, reps: int) -> float:
    """Median over `reps` of fn() -> (units done, seconds)."""
    rates = []
    for _ in range(reps):
        done, seconds = fn()
        rates.append(done / seconds)
    return statistics.median(rates)


def physics_rate(model, data, steps: int) -> float:
    """mj_step on one MjData, one core: the physics-only reference, real-time factor."""
    mujoco.mj_resetDataKeyframe(model, data, 0)
    t0 = time.perf_counter()
    mujoco.mj_step(model, data, steps)
    return steps * model.opt.timestep / (time.perf_counter() - t0)


def interleaved(fn, reference, cores: int, reps: int) -> dict:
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


def load_scene_model():
    return make_physics("mujoco", DEFAULT_SCENE).model.ptr
