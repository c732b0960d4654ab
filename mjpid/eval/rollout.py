"""Recording an episode: the `Trajectory` of T control steps, the `Episode` (how it ended,
how long it took), the `EpisodeRecorder` every episode loop uses, and `run_episode`, the
loop itself. The metrics computed from them are in `mjpid.eval.metrics`."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable

import numpy as np

from mjpid.control.base import ControlOutput


@dataclasses.dataclass(eq=False)
class Trajectory:
    """One episode, T control steps. World frame, SI units, ZYX Euler angles."""

    time: np.ndarray
    """Time of each step, s, shape=(T,)."""
    position: np.ndarray
    """Vehicle position, m, shape=(T, 3)."""
    velocity: np.ndarray
    """Vehicle velocity, m/s, shape=(T, 3)."""
    euler: np.ndarray
    """Roll, pitch, yaw, rad, shape=(T, 3)."""
    reference_position: np.ndarray
    """Reference position, m, shape=(T, 3)."""
    reference_yaw: np.ndarray
    """Reference yaw, rad, shape=(T,)."""
    attitude_setpoint: np.ndarray
    """The controller's roll, pitch, yaw setpoints, rad, shape=(T, 3)."""
    thrusts: np.ndarray
    """Rotor thrust commands, N, shape=(T, 4)."""
    saturated: np.ndarray
    """Mixer saturation per step, shape=(T,)."""
    gains: np.ndarray
    """Per-axis (Kp, Ki, Kd) used, shape=(T, 4, 3), axes roll, pitch, yaw, z."""
    reward: np.ndarray
    """Task reward received after each step, shape=(T,)."""
    feedforward: np.ndarray | None = None
    """Per-axis feed-forward acceleration added to the PID outputs (roll, pitch, yaw
    rad/s^2, z m/s^2), shape=(T, 4); zeros for a controller without one."""

    def __len__(self) -> int:
        return len(self.time)


@dataclasses.dataclass(eq=False)
class Episode:
    """A flown episode: its trajectory, how it ended, and how long it took."""

    trajectory: Trajectory
    termination: str
    """"time_limit" or a task termination ("crash", "attitude_limit", "non_finite")."""
    wall_s: float
    start_position: np.ndarray

    @property
    def terminated(self) -> bool:
        """It ended before the time limit (crash, attitude limit, non-finite state)."""
        return self.termination != "time_limit"

    @property
    def crashed(self) -> bool:
        """It hit the ground."""
        return self.termination == "crash"

    @property
    def seconds(self) -> float:
        """Simulated duration, s."""
        t = self.trajectory.time
        return float(t[-1] - t[0] + (t[1] - t[0])) if len(t) > 1 else 0.0


class EpisodeRecorder:
    """Collects one environment's steps into a `Trajectory` (used by every episode loop)."""

    _KEYS = (
        "time",
        "position",
        "velocity",
        "euler",
        "ref",
        "ref_yaw",
        "setpoint",
        "thrusts",
        "sat",
        "gains",
        "reward",
        "feedforward",
    )
    _NO_FEEDFORWARD = np.zeros(4)

    def __init__(self, start_position: np.ndarray):
        self.start_position = np.array(start_position, dtype=float)
        self.cols: dict[str, list] = {k: [] for k in self._KEYS}

    def add(self, t: float, obs, out: ControlOutput, reward: float) -> None:
        """Record step t: the observation, the action chosen from it, the reward after it.

        The true state (`true_*` keys of a task observation) is recorded, not what the
        controller measured."""
        c = self.cols
        c["time"].append(t)
        c["position"].append(obs.get("true_position", obs["position"]))
        c["velocity"].append(obs.get("true_velocity", obs["velocity"]))
        c["euler"].append(obs.get("true_euler", obs["euler"]))
        c["ref"].append(obs["reference_position"])
        c["ref_yaw"].append(obs["reference_yaw"][0])
        c["setpoint"].append(out.references[:3])
        c["thrusts"].append(out.thrusts)
        c["sat"].append(out.saturated)
        c["gains"].append(out.gains)
        c["reward"].append(reward)
        ff = out.feedforward
        c["feedforward"].append(self._NO_FEEDFORWARD if ff is None else ff)

    def __len__(self) -> int:
        return len(self.cols["time"])

    def episode(self, termination: str | None, wall_s: float) -> Episode:
        c = self.cols
        traj = Trajectory(
            time=np.asarray(c["time"]),
            position=np.asarray(c["position"]),
            velocity=np.asarray(c["velocity"]),
            euler=np.asarray(c["euler"]),
            reference_position=np.asarray(c["ref"]),
            reference_yaw=np.asarray(c["ref_yaw"]),
            attitude_setpoint=np.asarray(c["setpoint"]),
            thrusts=np.asarray(c["thrusts"]),
            saturated=np.asarray(c["sat"], dtype=bool),
            gains=np.asarray(c["gains"]),
            reward=np.asarray(c["reward"], dtype=float),
            feedforward=np.asarray(c["feedforward"], dtype=float).reshape(-1, 4),
        )
        return Episode(traj, termination or "time_limit", wall_s, self.start_position)


class BatchRecorder:
    """`EpisodeRecorder` for E environments stepped in lockstep from a common start:
    (steps, E, ...) arrays, one row per step for all E; environment i's episode is the
    first `length[i]` rows of its column (the steps it was active)."""

    def __init__(self, start_position: np.ndarray, capacity: int = 512):
        """start_position: true positions at the episodes' start, m, shape=(E, 3)."""
        self.start_position = np.array(start_position, dtype=float)
        self.num_envs = len(self.start_position)
        self.length = np.zeros(self.num_envs, dtype=int)
        self._t = 0
        self._cap = capacity
        self.cols: dict[str, np.ndarray] | None = None

    def add(self, t: np.ndarray, obs, out, reward: np.ndarray, active: np.ndarray) -> None:
        """Record one step of every environment (`EpisodeRecorder.add` over E): times (E,)
        s, observations (E, k), a `BatchControlOutput`, rewards (E,); the `active` ones
        count it."""
        ff = out.feedforward
        values = {
            "time": t,
            "position": obs.get("true_position", obs["position"]),
            "velocity": obs.get("true_velocity", obs["velocity"]),
            "euler": obs.get("true_euler", obs["euler"]),
            "ref": obs["reference_position"],
            "ref_yaw": obs["reference_yaw"][:, 0],
            "setpoint": out.references[:, :3],
            "thrusts": out.thrusts,
            "sat": out.saturated,
            "gains": out.gains,
            "reward": reward,
            "feedforward": 0.0 if ff is None else ff,
        }
        if self.cols is None:
            shapes = {k: np.shape(v)[1:] for k, v in values.items()}
            shapes["feedforward"] = (4,)
            self.cols = {
                k: np.zeros((self._cap, self.num_envs, *shape), dtype=bool if k == "sat" else float)
                for k, shape in shapes.items()
            }
        if self._t == self._cap:
            self._cap *= 2
            self.cols = {k: np.concatenate([v, np.zeros_like(v)]) for k, v in self.cols.items()}
        for k, v in values.items():
            self.cols[k][self._t] = v
        self._t += 1
        self.length[active] = self._t

    def episode(self, i: int, termination: str | None, wall_s: float) -> Episode:
        """Environment i's episode so far (copies)."""
        n = int(self.length[i])
        c = {k: v[:n, i].copy() for k, v in self.cols.items()}
        traj = Trajectory(
            time=c["time"],
            position=c["position"],
            velocity=c["velocity"],
            euler=c["euler"],
            reference_position=c["ref"],
            reference_yaw=c["ref_yaw"],
            attitude_setpoint=c["setpoint"],
            thrusts=c["thrusts"],
            saturated=c["sat"],
            gains=c["gains"],
            reward=c["reward"],
            feedforward=c["feedforward"],
        )
        return Episode(traj, termination or "time_limit", wall_s, self.start_position[i])


def run_episode(
    env,
    controller,
    *,
    max_steps: int | None = None,
    after_step: Callable[[object], None] | None = None,
) -> Episode:
    """Reset `env` and `controller`, fly until the episode ends (or `max_steps`), record it.

    after_step(timestep) is called after each environment step (learners update there).
    """
    controller.reset()
    ts = env.reset()
    first = ts.observation
    recorder = EpisodeRecorder(first.get("true_position", first["position"]))
    t0 = time.perf_counter()
    while True:
        obs = ts.observation
        out = controller.act(obs)
        now = env.physics.time()
        ts = env.step(out.thrusts)
        recorder.add(now, obs, out, ts.reward)
        if after_step is not None:
            after_step(ts)
        if ts.last() or (max_steps is not None and len(recorder) >= max_steps):
            break
    return recorder.episode(env.task.termination, time.perf_counter() - t0)


def run_batch(env, controller) -> list[Episode]:
    """`run_episode` for the E environments of a `mjpid.tasks.batched.BatchedTrackingEnv`
    in lockstep: reset both, fly until every episode has ended, record each. controller:
    a batched controller, act(observation (E, k), active=(E,)) -> `BatchControlOutput`
    (e.g. `mjpid.control.batched.ControllerRows`). An environment whose episode ended
    waits, inactive, for the others. Each episode's wall_s is its share of the batch's
    wall time (the batch's over E)."""
    controller.reset()
    obs = env.reset()
    recorder = BatchRecorder(obs["true_position"], capacity=math.ceil(env.step_limit))
    active = np.ones(env.num_envs, dtype=bool)
    t0 = time.perf_counter()
    while active.any():
        out = controller.act(obs, active=active)
        now = env.plant.time.copy()
        step = env.step(out.thrusts, active)
        recorder.add(now, obs, out, step.reward, active)
        obs = step.observation
        active &= ~step.done
    wall = (time.perf_counter() - t0) / env.num_envs
    return [recorder.episode(i, env.termination[i], wall) for i in range(env.num_envs)]
