"""Native `gymnasium.vector.VectorEnv`s of both ids on the batched plant (one process).

    import gymnasium, mjpid.gym
    envs = gymnasium.make_vec("mjpid/GainTuning-v0", num_envs=64,
                              vectorization_mode="vector_entry_point", task="square")

E environments of `mjpid.tasks.batched.BatchedTrackingEnv` (MuJoCo's threaded rollout
steps all E together), with the observation and action mappings of the single
environments (`mjpid.gym.envs`: `GainTuningEnv`, `RotorThrustEnv`) written over (E, …):
environment i with `reset(seed=s)` flies the episode the single environment flies with
`reset(seed=s + i)`. Spaces: `single_observation_space` / `single_action_space` are the
single environment's; observations (E, 24) or (E, 15) float32, actions (E, 12) or
(E, n_rotors) in [-1, 1] (clipped).

Autoreset: `AutoresetMode.SAME_STEP`: an environment whose episode ends is reset within
the same `step`; the observation returned is its new episode's first, the last one is in
`infos["final_obs"]` (with the mask `infos["_final_obs"]`), and `infos["termination"]`
says why each ended ("time_limit" when truncated, "" while running).
"""

from __future__ import annotations

from typing import ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from mjpid.control.batched import BatchedCascadePID
from mjpid.control.gains import CascadeDesign
from mjpid.errors import ConfigError
from mjpid.learning.bounds import gain_multiplier
from mjpid.learning.config import AgentConfig
from mjpid.paths import DEFAULT_SCENE
from mjpid.tasks.batched import BatchedTrackingEnv


class _BatchedTrackingVectorEnv(gymnasium.vector.VectorEnv):
    metadata: ClassVar[dict] = {"autoreset_mode": AutoresetMode.SAME_STEP}

    observation_size = 0

    def __init__(
        self,
        num_envs: int = 1,
        task: str = "square",
        *,
        scenario: str | None = None,
        backend: str = "mujoco",
        model=None,
        time_limit: float | None = None,
        random_init: bool = False,
        nthread: int = 2,
    ):
        """num_envs: E; task, scenario, backend, model, time_limit, random_init: as the
        single environments'; nthread: MuJoCo rollout threads."""
        if num_envs < 1:
            raise ConfigError(f"num_envs must be >= 1, got {num_envs}")
        kwargs: dict = {"random_init": random_init}
        if time_limit is not None:
            kwargs["time_limit"] = time_limit
        if scenario is not None:
            kwargs["scenario"] = scenario
        self.batch = BatchedTrackingEnv(
            task,
            num_envs,
            backend=backend,
            seeds=[None] * num_envs,
            model_path=DEFAULT_SCENE if model is None else model,
            nthread=nthread,
            **kwargs,
        )
        self.num_envs = num_envs
        self.params = self.batch.params
        self.dt = self.batch.control_timestep
        self.single_observation_space = spaces.Box(
            -np.inf, np.inf, (self.observation_size,), np.float32
        )
        self.single_action_space = spaces.Box(-1.0, 1.0, (self.action_size,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._obs: dict | None = None

    # the mapping, over E ---------------------------------------------------------------
    def _reset_core(self, indices) -> None:
        raise NotImplementedError

    def _observe(self, obs: dict, rows=None) -> np.ndarray:
        """(E, observation_size) float32; rows: only these environments were reset (the
        others' state must not move)."""
        raise NotImplementedError

    def _thrusts(self, obs: dict, action: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    # the VectorEnv API -----------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        """seed: an int s (environment i seeded s + i) or one seed per environment."""
        if options:
            raise ConfigError(f"reset() takes no options, got {', '.join(sorted(options))}")
        seeds = None
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if np.isscalar(seed) else seed
            if len(seeds) != self.num_envs:
                raise ConfigError(f"need {self.num_envs} seeds, got {len(seeds)}")
        super().reset(seed=None if seeds is None else int(seeds[0]))  # the VectorEnv's own
        if seeds is not None:
            for rng, s in zip(self.batch._random, seeds, strict=True):
                rng.seed(s)  # as the single env's reset(seed=s): the initial-state draws
        self._reset_core(None)
        self._obs = self.batch.reset()
        return self._observe(self._obs), {}

    def step(self, actions):
        if self._obs is None:
            raise ConfigError("call reset() before step()")
        a = np.asarray(actions, dtype=float)
        if a.shape != (self.num_envs, self.action_size):
            raise ConfigError(
                f"actions must have shape ({self.num_envs}, {self.action_size}), got {a.shape}"
            )
        thrusts = self._thrusts(self._obs, a.clip(-1.0, 1.0))
        step = self.batch.step(thrusts)
        self._obs = step.observation
        observation = self._observe(step.observation)
        infos: dict = {}
        if step.done.any():
            ended = np.nonzero(step.done)[0]
            final = np.empty(self.num_envs, dtype=object)
            for i in ended:
                final[i] = observation[i].copy()
            reasons = np.array([""] * self.num_envs, dtype=object)
            for i in ended:
                reasons[i] = self.batch.termination[i] or "time_limit"
            self._reset_core(ended)
            self._obs = self.batch.reset(ended)
            fresh = self._observe(self._obs, rows=ended)
            observation[ended] = fresh[ended]
            infos = {"final_obs": final, "_final_obs": step.done.copy(), "termination": reasons}
        return observation, step.reward.copy(), step.terminated, step.truncated, infos

    def close_extras(self, **kwargs):
        self.batch.close()


class GainTuningVectorEnv(_BatchedTrackingVectorEnv):
    """mjpid/GainTuning-v0 over E: the batched static PID with per-step gains."""

    observation_size = 24
    action_size = 12

    def __init__(
        self,
        num_envs: int = 1,
        task: str = "square",
        *,
        design: CascadeDesign | None = None,
        config: AgentConfig | None = None,
        **kwargs,
    ):
        """design, config: as `GainTuningCore`'s. Other arguments: see the module doc."""
        super().__init__(num_envs, task, **kwargs)
        config = AgentConfig() if config is None else config
        self.cascade = BatchedCascadePID(self.params, num_envs, design, self.dt)
        self.gain_bounds = config.gain_bounds
        self.static_gains = self.cascade.static_gains
        scale = np.stack(
            [
                np.array(config.state_scale),
                np.array(config.integral_scale),
                np.array(config.rate_scale),
                np.array(config.state_scale),
                np.array(config.rate_scale),
                np.array(config.command_scale),
            ],
            axis=1,
        )  # (4, 6): e_p, e_i, e_d, s, s_dot, u
        self._inverse_scale = 1.0 / scale
        self._prev_u = np.zeros((num_envs, 4))
        self._pending = None

    def _reset_core(self, indices) -> None:
        self.cascade.reset(indices)
        if indices is None:
            self._prev_u[:] = 0.0
        else:
            self._prev_u[indices] = 0.0

    def _observe(self, obs: dict, rows=None) -> np.ndarray:
        """(E, 24) float32: per axis (e_p, e_i, e_d, s, s_dot, previous u), scaled. Runs
        the cascade's outer loop, as `GainTuningCore.observe` does; on a reset (rows)
        only those rows' cascade state is taken from this call."""
        if rows is None or self._pending is None:
            self._pending = self.cascade.axis_errors(obs)
        else:
            keep = self.cascade.state()
            new = self.cascade.axis_errors(obs)
            self.cascade.restore(keep, np.setdiff1d(np.arange(self.num_envs), rows))
            for held, fresh in zip(self._pending, new, strict=True):
                held[rows] = fresh[rows]
        _, meas, errors = self._pending
        x = np.empty((self.num_envs, 4, 6))
        x[:, :, :3] = errors
        x[:, :, 3] = meas
        x[:, :3, 4] = obs["euler_rates"]
        x[:, 3, 4] = obs["velocity"][:, 2]
        x[:, :, 5] = self._prev_u
        return (x * self._inverse_scale).reshape(self.num_envs, 24).astype(np.float32)

    def _thrusts(self, obs: dict, action: np.ndarray) -> np.ndarray:
        refs, meas, errors = self._pending
        gains = self.static_gains * gain_multiplier(
            action.reshape(self.num_envs, 4, 3), self.gain_bounds
        )
        out = self.cascade.apply_gains(obs, gains, refs, meas, errors)
        self._prev_u = out.commands.copy()
        return out.thrusts


class RotorThrustVectorEnv(_BatchedTrackingVectorEnv):
    """mjpid/RotorThrust-v0 over E: rotor thrusts straight from the actions."""

    observation_size = 15

    def __init__(self, num_envs: int = 1, task: str = "square", **kwargs):
        # One action per actuator: read from the model before the spaces are built.
        self.action_size = _rotor_count(kwargs.get("model"))
        super().__init__(num_envs, task, **kwargs)
        self._lo, self._hi = self.params.thrust_min, self.params.thrust_max

    def _reset_core(self, indices) -> None:
        """Nothing to forget: the observation is the current state only."""

    def _observe(self, obs: dict, rows=None) -> np.ndarray:
        x = np.concatenate(
            [
                obs["position_error"],
                obs["reference_velocity"] - obs["velocity"],
                obs["velocity"],
                obs["euler"][:, :2],
                obs["yaw_error"],
                obs["body_rates"],
            ],
            axis=1,
        )
        return x.astype(np.float32)

    def _thrusts(self, obs: dict, action: np.ndarray) -> np.ndarray:
        return self._lo + 0.5 * (action + 1.0) * (self._hi - self._lo)


def _rotor_count(model) -> int:
    from mjpid.sim.scene import load_scene
    from mjpid.sim.vehicle import inspect_model

    params, _ = inspect_model(load_scene(DEFAULT_SCENE if model is None else model))
    return params.n_rotors
