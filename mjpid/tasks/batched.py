"""E tracking episodes stepped in lockstep on one batched plant (`mjpid.sim.batched`).

    env = BatchedTrackingEnv("square", num_envs=64, backend="mujoco", seed=0)
    obs = env.reset()                       # named arrays, shape=(E, k)
    step = env.step(thrusts)                # thrusts N, shape=(E, n_rotors)
    obs = env.reset(np.nonzero(step.done)[0])   # restart the finished ones

Vehicle i flies the episode `mjpid.tasks.load(name, seed=seeds[i], ...)` flies: its own
initial-state and scenario generators seeded by its seed (a randomized scenario drawn
per vehicle, its events at its own times), the same draws made by the same code
(`TrackingTask.draw_episode`), and the task's reference, observation, reward and
termination by the same functions over E (`mjpid.tasks.tracking`, which the single
task calls with E = 1); the time limit is dm_control's.

Per-physics-step plant effects (motor lag, battery sag, wind) and sensor noise run per
vehicle in Python through the scenario runtimes (`PlantRuntime`, `SensorRuntime`, the
single environment's own), the same code alone or in a batch: correct on every
scenario, and the nominal plant the fast path.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from mjpid.paths import DEFAULT_SCENE
from mjpid.sim.batched import make_batched_plant
from mjpid.sim.physics import Kinematics
from mjpid.sim.state import QuadState, euler_rates_from_body_rates, quat_to_euler
from mjpid.tasks import tracking
from mjpid.tasks.quadrotor import load
from mjpid.tasks.scenarios import get_scenario


@dataclasses.dataclass(frozen=True, eq=False)
class BatchStep:
    """What one lockstep control step gives back."""

    observation: dict[str, np.ndarray]
    """Named arrays, shape=(E, k), after the step."""
    reward: np.ndarray
    """Tracking reward in [0, 1], shape=(E,)."""
    terminated: np.ndarray
    """The task ended the episode (crash, attitude limit, non-finite), shape=(E,)."""
    truncated: np.ndarray
    """The episode reached its time limit, shape=(E,)."""

    @property
    def done(self) -> np.ndarray:
        return self.terminated | self.truncated


@dataclasses.dataclass(frozen=True)
class _Params:
    params: object


@dataclasses.dataclass(frozen=True)
class _EpisodeEnv:
    task: object
    physics: _Params


class _VehicleView:
    """What a `PlantRuntime` asks of its physics, for vehicle i of the batch."""

    def __init__(self, env: BatchedTrackingEnv, i: int):
        self.env, self.i = env, i

    def time(self) -> float:
        return float(self.env.plant.time[self.i])

    def vehicle_velocity(self) -> np.ndarray:
        return self.env._velocity_now()[self.i]

    def set_mass_properties(self, props) -> None:
        self.env.plant.set_mass_properties(self.i, props)


class BatchedTrackingEnv:
    """E episodes of one registered task on one batched plant."""

    def __init__(
        self,
        task_name: str = "square",
        num_envs: int = 1,
        *,
        backend: str = "mujoco",
        seed: int | None = None,
        seeds=None,
        scenarios=None,
        model_path: str | Path = DEFAULT_SCENE,
        nthread: int = 2,
        **task_kwargs,
    ):
        """Args:
        task_name, backend, model_path, task_kwargs: as `mjpid.tasks.load`.
        num_envs: E.
        seed: vehicle i is seeded seed + i (None: unseeded).
        seeds: one seed per vehicle instead (len E).
        scenarios: one scenario (preset name, JSON file or `Scenario`) per vehicle (len
          E), instead of task_kwargs' one `scenario` for all: vehicle i flies the episode
          `load(task_name, seed=seeds[i], scenario=scenarios[i], ...)` flies.
        nthread: MuJoCo rollout threads (0: the calling thread only).
        """
        if scenarios is not None and "scenario" in task_kwargs:
            raise ValueError("give one scenario for all vehicles or one per vehicle, not both")
        # The single environment of the task validates the options and holds the task.
        template = load(task_name, backend=backend, seed=0, model_path=model_path, **task_kwargs)
        self.task = template.task
        self.num_envs = num_envs
        if seeds is None:
            seeds = [None if seed is None else seed + i for i in range(num_envs)]
        if len(seeds) != num_envs:
            raise ValueError(f"need {num_envs} seeds, got {len(seeds)}")
        self.seeds = list(seeds)
        if scenarios is None:
            self.scenarios = [self.task.scenario] * num_envs
        elif len(scenarios) != num_envs:
            raise ValueError(f"need {num_envs} scenarios, got {len(scenarios)}")
        else:
            self.scenarios = [get_scenario(s) for s in scenarios]
        """The scenario each vehicle flies (as defined; `episode_scenarios`: as drawn)."""
        self.plant = make_batched_plant(backend, model_path, num_envs, nthread=nthread)
        self.params = self.plant.params
        h = self.plant.timestep
        self.n_sub_steps = template._n_sub_steps
        self.control_timestep = self.n_sub_steps * h
        self._step_limit = template._step_limit  # time_limit / control period (dm_control's)
        self._random = [np.random.RandomState(s) for s in self.seeds]
        self._scenario_rng = [np.random.default_rng(s) for s in self.seeds]
        self._views = [_VehicleView(self, i) for i in range(num_envs)]
        self._plants: list = [None] * num_envs
        self._sensors: list = [None] * num_envs
        self.episode_scenarios: list = list(self.scenarios)
        """Each vehicle's scenario as drawn for its current episode."""
        self.termination: list[str | None] = [None] * num_envs
        """Why each vehicle's episode ended (None: running or truncated)."""
        self.step_count = np.zeros(num_envs, dtype=int)
        self._velocity: np.ndarray | None = None
        self._obs: dict[str, np.ndarray] | None = None
        self._kin: dict[str, np.ndarray] | None = None
        self._ref: tuple | None = None

    @property
    def step_limit(self) -> float:
        """Control steps of a full episode: the time limit over the control period (an
        episode ends at the first step count >= it)."""
        return self._step_limit

    # --------------------------------------------------------------------------------
    @staticmethod
    def row(observation: dict[str, np.ndarray], i: int) -> dict[str, np.ndarray]:
        """Vehicle i's observation as the single environment gives it (views, shape=(k,))."""
        return {key: value[i] for key, value in observation.items()}

    def episode_view(self, i: int) -> _EpisodeEnv:
        """What episode metrics read of a single environment (`task`, `physics.params`)."""
        return _EpisodeEnv(self.task, _Params(self.params))

    def reset(self, indices=None) -> dict[str, np.ndarray]:
        """Start new episodes for these vehicles (all when None); the observation of all E."""
        idx = range(self.num_envs) if indices is None else [int(i) for i in indices]
        task = self.task
        states = []
        for i in idx:
            start = task.draw_episode(
                self.params, self._scenario_rng[i], self._random[i], self.scenarios[i]
            )
            self.episode_scenarios[i] = start.scenario
            self._plants[i] = start.plant
            self._sensors[i] = start.sensor
            if start.plant is None:
                self.plant.set_mass_properties(i, None)
            else:
                start.plant.start(self._views[i])
            states.append(start.state)
            self.termination[i] = None
            self.step_count[i] = 0
        if states:
            joined = QuadState(
                np.concatenate([s.position for s in states]),
                np.concatenate([s.velocity for s in states]),
                np.concatenate([s.quaternion for s in states]),
                np.concatenate([s.body_rates for s in states]),
            )
            self.plant.set_states(np.array(list(idx), dtype=int), joined)
        self._changed()
        return self.observation(list(idx))

    def step(self, thrusts: np.ndarray, active: np.ndarray | None = None) -> BatchStep:
        """One control period of every vehicle under rotor thrusts (E, n_rotors), N.

        A vehicle whose action is not finite ends its episode ("non_finite"); its rotors
        get nothing. active: which vehicles fly this step (default all); the others are
        advanced by the physics (cheaper than masking it) but draw nothing, count no step
        and keep their last observation, so a vehicle waiting for its `reset` keeps the
        random streams it has alone. Results of inactive vehicles are meaningless.
        """
        action = np.array(thrusts, dtype=float)
        n = self.params.n_rotors
        if action.shape != (self.num_envs, n):
            raise ValueError(f"thrusts must have shape ({self.num_envs}, {n}), got {action.shape}")
        bad = ~tracking.finite_actions(action)
        for i in np.nonzero(bad)[0]:
            self.termination[i] = "non_finite"
        action[bad] = 0.0
        live = np.ones(self.num_envs, dtype=bool) if active is None else np.asarray(active, bool)
        self._physics_step(action, live)
        self._changed()
        reward = self.reward()
        obs = self.observation(np.nonzero(live)[0].tolist())
        self.step_count += live
        truncated = (self.step_count >= self._step_limit) & live
        terminated = self._termination(~truncated & live)
        return BatchStep(obs, reward, terminated & ~truncated, truncated)

    # --------------------------------------------------------------------------------
    def _physics_step(self, command: np.ndarray, live: np.ndarray) -> None:
        plants = [(i, p) for i, p in enumerate(self._plants) if p is not None and live[i]]
        if not plants:
            self.plant.advance(command, None, self.n_sub_steps)
            return
        h = self.plant.timestep
        remaining = self.n_sub_steps
        while remaining:
            self._velocity = None
            thrusts = command.copy()
            force = None
            block = remaining
            t = self.plant.time
            for i, runtime in plants:
                thrusts[i], f = runtime.inputs(self._views[i], command[i])
                if f is not None:
                    if force is None:
                        force = np.zeros((self.num_envs, 3))
                    force[i] = f
                ti = float(t[i])
                if not runtime.static_until(ti, ti + remaining * h):
                    block = 1
            self.plant.advance(thrusts, force, block)
            remaining -= block
        self._velocity = None

    def _velocity_now(self) -> np.ndarray:
        if self._velocity is None:
            self._velocity = self.plant.vehicle_state().velocity
        return self._velocity

    def _changed(self) -> None:
        self._kin = None
        self._velocity = None
        self._ref = None

    def kinematics(self) -> dict[str, np.ndarray]:
        """True position, velocity (world, m, m/s), quaternion, body rates (rad/s), Euler
        angles and rates (rad, rad/s), tilt (rad), finite (bool), shape=(E, k) or (E,)
        (cached)."""
        if self._kin is None and self.num_envs == 1:
            # One vehicle: the single environment's own scalar derivation (no numpy
            # per-call overhead on three numbers); the same values.
            k = Kinematics.from_state(self.plant.vehicle_state())
            self._kin = {
                "position": k.position[None],
                "velocity": k.velocity[None],
                "quaternion": k.quaternion[None],
                "body_rates": k.body_rates[None],
                "euler": k.euler[None],
                "euler_rates": k.euler_rates[None],
                "tilt": np.array([k.tilt]),
                "finite": np.array([k.finite]),
            }
        if self._kin is None:
            s = self.plant.vehicle_state()
            euler = quat_to_euler(s.quaternion)
            q = s.quaternion
            cos_tilt = 1.0 - 2.0 * (q[:, 1] * q[:, 1] + q[:, 2] * q[:, 2])
            with np.errstate(invalid="ignore"):
                tilt = np.arccos(np.clip(cos_tilt, -1.0, 1.0))
            self._kin = {
                "position": s.position,
                "velocity": s.velocity,
                "quaternion": q,
                "body_rates": s.body_rates,
                "euler": euler,
                "euler_rates": euler_rates_from_body_rates(euler, s.body_rates),
                "tilt": tilt,
                "finite": np.isfinite(
                    s.position.sum(1) + s.velocity.sum(1) + q.sum(1) + s.body_rates.sum(1)
                ),
            }
        return self._kin

    def _reference(self):
        """`tracking.reference_at` each vehicle's time (cached for the current state)."""
        if self._ref is None:
            self._ref = tracking.reference_at(self.task.reference, self.plant.time)
        return self._ref

    def observation(self, measured=None) -> dict[str, np.ndarray]:
        """`tracking.observation` over E. Sensor noise draws for `measured` vehicles only
        (all when None): a reset draws for the restarted ones."""
        k = self.kinematics()
        truth = (k["position"], k["velocity"], k["euler"])
        sensed = [k[key].copy() for key in tracking.MEASURED]
        rows = range(self.num_envs) if measured is None else set(measured)
        previous = self._obs
        for i, sensor in enumerate(self._sensors):
            if sensor is None:
                continue
            if i in rows:
                m = sensor.measure(
                    k["position"][i], k["velocity"][i], k["euler"][i], k["body_rates"][i]
                )
            elif previous is not None:  # not measured again: what it measured last
                m = tuple(previous[key][i] for key in tracking.MEASURED)
            else:
                continue
            for values, row in zip(sensed, m, strict=True):
                values[i] = row
        self._obs = tracking.observation(sensed, self._reference(), truth)
        return self._obs

    def reward(self) -> np.ndarray:
        """`tracking.tracking_reward` over E, shape=(E,)."""
        k = self.kinematics()
        ref_pos = self._reference()[0]
        return tracking.tracking_reward(ref_pos, k["position"], k["tilt"], self.task.reward_margin)

    def _termination(self, check: np.ndarray) -> np.ndarray:
        """`tracking.termination_reasons` for the `check` vehicles still running (a
        reason, once given, is kept); whether each `check` vehicle has ended."""
        k = self.kinematics()
        # A NaN or inf anywhere makes the plain sum non-finite (inf - inf is NaN).
        finite = k["finite"] & ~self.plant.diverged
        pending = check & np.array([t is None for t in self.termination])
        if pending.any():
            rows = np.nonzero(pending)[0]
            contact = self.plant.ground_contact(pending)
            reasons = tracking.termination_reasons(
                finite[rows], contact[rows], k["tilt"][rows], self.task.max_tilt
            )
            for i, reason in zip(rows, reasons, strict=True):
                self.termination[i] = reason
        return np.array([t is not None for t in self.termination]) & check

    def close(self) -> None:
        self.plant.close()


__all__ = ["BatchStep", "BatchedTrackingEnv"]
