"""A learning episode (act, step, update every L steps) and its per-episode metrics.

Metric keys are namespaced: `reward/<axis>`, `losses/{actor,critic,tuner,total}/<axis>`,
`losses/total`, `gains/<axis>/{kp,ki,kd}`, `charts/...` (tracking and timing). With the
x/y outer-loop agents the axes are `LEARNING_AXES` (x and y after the inner four); their
gains are the mean over the episode's updates (the trajectory records the inner four).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mjpid.control import AXES
from mjpid.eval.metrics import episode_metrics
from mjpid.eval.rollout import Episode, run_episode
from mjpid.learning.config import LEARNING_AXES
from mjpid.learning.objectives import LossTerms

#: Updates averaged into one point of the loss trace kept per episode.
TRACE_BLOCK = 25


class Stopped(Exception):
    """Raised inside an episode loop when the run is asked to stop."""


class EpisodeStats:
    """Running sums of the update losses within one episode."""

    def __init__(self):
        self.terms: list[LossTerms] = []

    def add(self, terms: LossTerms | None) -> None:
        if terms is not None:
            self.terms.append(terms)

    def as_metrics(self) -> dict:
        if not self.terms:
            return {"charts/updates": 0}
        out: dict = {"charts/updates": len(self.terms)}
        stacked = {
            name: np.stack([getattr(t, name).numpy() for t in self.terms])
            for name in ("reward", "actor", "critic", "tuner")
        }
        totals = stacked["actor"] + stacked["critic"] + stacked["tuner"]  # (U, A)
        for a, axis in enumerate(LEARNING_AXES[: totals.shape[1]]):
            out[f"reward/{axis}"] = float(stacked["reward"][:, a].mean())
            for name in ("actor", "critic", "tuner"):
                out[f"losses/{name}/{axis}"] = float(stacked[name][:, a].mean())
            out[f"losses/total/{axis}"] = float(totals[:, a].mean())
        gains = np.stack([t.gains.numpy() for t in self.terms]).mean(axis=0)  # (A, 3)
        for a in range(len(AXES), gains.shape[0]):  # x, y: not in the trajectory
            for g, name in enumerate(("kp", "ki", "kd")):
                out[f"gains/{LEARNING_AXES[a]}/{name}"] = float(gains[a, g])
        if self.terms[0].diag is not None:  # diag/<name>/<axis>: mean over the updates
            for name in self.terms[0].diag:
                d = np.stack([t.diag[name].numpy() for t in self.terms])  # (U, A)
                for a, axis in enumerate(LEARNING_AXES[: d.shape[1]]):
                    out[f"diag/{name}/{axis}"] = float(d[:, a].mean())
        per_update = totals.sum(axis=1)
        out["losses/total"] = float(per_update.mean())
        blocks = [
            per_update[i : i + TRACE_BLOCK].mean() for i in range(0, len(per_update), TRACE_BLOCK)
        ]
        out["trace/total_loss"] = [float(b) for b in blocks]
        out["trace/block_updates"] = TRACE_BLOCK
        return out


def episode_summary(episode: Episode, env, stats: EpisodeStats) -> dict:
    """Everything logged for one training episode."""
    m = episode_metrics(episode, env.task.reference, env.physics.params.hover_thrust)
    gains = episode.trajectory.gains.mean(axis=0)  # (4, 3)
    out = {
        "charts/rmse_x": m["rmse_m"]["x"],
        "charts/rmse_y": m["rmse_m"]["y"],
        "charts/rmse_z": m["rmse_m"]["z"],
        "charts/rmse_xyz": m["rmse_m"]["xyz"],
        "charts/rmse_roll": m["rmse_rad"]["roll"],
        "charts/rmse_pitch": m["rmse_rad"]["pitch"],
        "charts/rmse_yaw": m["rmse_rad"]["yaw"],
        "charts/task_reward": m["mean_reward"],
        "charts/saturation_frac": m["saturation_frac"],
        "charts/termination": m["termination"],
        "charts/sim_seconds": m["seconds"],
        "charts/wall_s": m["wall_s"],
        "charts/realtime_factor": m["realtime_factor"],
    }
    for a, axis in enumerate(AXES):
        for g, name in enumerate(("kp", "ki", "kd")):
            out[f"gains/{axis}/{name}"] = float(gains[a, g])
    out.update(stats.as_metrics())
    return out


def learning_episode(
    env,
    agent,
    update: Callable[[bool], LossTerms | None],
    *,
    should_stop: Callable[[], bool] | None = None,
) -> tuple[Episode, EpisodeStats]:
    """Fly one episode with `agent` (one environment), calling update(flush) every L steps
    and once more at the end for the episode's tail. Raises `Stopped` if asked to stop."""
    stats = EpisodeStats()

    def after_step(ts) -> None:
        if agent.ready():
            stats.add(update(False))
            if should_stop is not None and should_stop():
                raise Stopped
        if ts.last():
            agent.finish_episode(0, ts.observation, env.task.termination is not None)
            if agent.pending():
                stats.add(update(True))

    return run_episode(env, agent, after_step=after_step), stats
