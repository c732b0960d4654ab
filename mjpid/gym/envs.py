"""Gymnasium environments over the mjpid tracking tasks (the dm_env ones in `mjpid.tasks`).

- `GainTuningEnv` ("mjpid/GainTuning-v0"): the static PID cascade stays in the loop and
  the agent sets its four inner loops' gains every control step, as the self-tuning net
  of the adaptive PID does: action a, shape=(12,) in [-1, 1], (Kp, Ki, Kd) of roll,
  pitch, yaw, z in that order; K = K^s m(a), m the multiplier of the config's
  gain_bounds (`mjpid.learning.bounds`: m(-1) = low, m(0) = 1, m(1) = high; with the
  default (0.5, 1.5) it is 1 + 0.5 a). Observation, shape=(24,):
  per axis (roll, pitch, yaw, z) the six numbers (e_p, e_i, e_d, s, s_dot, previous u),
  each divided by the learning code's scale (`AgentConfig`: state_scale for e_p and s,
  integral_scale for e_i, rate_scale for e_d and s_dot, command_scale for u).
- `RotorThrustEnv` ("mjpid/RotorThrust-v0"): end to end, no PID. Action, shape=(N,) in
  [-1, 1], one per rotor (4 on the bundled scene): rotor thrusts mapped linearly onto
  [thrust_min, thrust_max] (-1: off, +1: full). Observation, shape=(15,), SI units,
  world frame unless said: position error r - p (m, 3), velocity error r_dot - v (m/s,
  3), velocity (m/s, 3), roll and pitch (rad, 2), yaw error (rad, wrapped, 1), body rates
  p, q, r (rad/s, body frame, 3).

Both: reward = the task's tracking reward (in [0, 1], `TrackingTask.get_reward`), one
step = one control period (10 ms by default); `terminated` when the task ends the
episode (crash, attitude limit, non-finite state or action), `truncated` at its time
limit. The last step's `info` holds "termination" (why: "time_limit" when truncated),
"time_s", "scenario" and "metrics", the episode's metrics (the `mjpid eval`
JSON keys of `mjpid.eval.metrics.episode_metrics`). `reset(seed=s)` starts the episode that
`mjpid eval --seed s` flies; later resets without a seed continue that seed's stream.

The per-step logic lives in the `*Core` classes, which the `sb3:` controller of `mjpid
eval` uses too, so a policy flies the same inputs in both.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from mjpid.control import CascadeDesign, CascadePID, ControlOutput
from mjpid.errors import ConfigError
from mjpid.eval.metrics import episode_metrics
from mjpid.eval.rollout import EpisodeRecorder
from mjpid.learning.bounds import gain_multiplier
from mjpid.learning.config import AgentConfig
from mjpid.paths import DEFAULT_SCENE
from mjpid.sim.vehicle import QuadrotorParams
from mjpid.tasks import load

RENDER_MODES = ("rgb_array",)


class GainTuningCore:
    """Observation and action mapping of GainTuning-v0 around one `CascadePID`.

    Call `observe(obs)` once per control step (it runs the cascade's outer loop and
    integrators, as `CascadePID.act` does), then `act(obs, action)` on the same `obs`.
    With action 0 this is the static PID exactly.
    """

    action_size = 12
    observation_size = 24

    def __init__(
        self,
        params: QuadrotorParams,
        dt: float,
        design: CascadeDesign | None = None,
        config: AgentConfig | None = None,
    ):
        """params: the vehicle; dt: control period, s; design: K^s and limits (default
        the committed static design); config: gain_bounds and the normalisation scales
        (default `AgentConfig()`, those of the self-tuning net)."""
        config = AgentConfig() if config is None else config
        self.cascade = CascadePID(params, design, dt)
        self.gain_bounds = config.gain_bounds
        self.static_gains = self.cascade.static_gains
        self._scale = np.stack(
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
        self._inverse_scale = 1.0 / self._scale
        self._buffer = np.empty((4, 6))
        self.reset()

    def reset(self) -> None:
        self.cascade.reset()
        self._prev_u = np.zeros(4)
        self._pending: tuple | None = None

    def observe(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """The normalised observation, shape=(24,) float32, axis after axis."""
        refs, meas, errors = self.cascade.axis_errors(obs)
        self._pending = (refs, meas, errors)
        rates, vel = obs["euler_rates"], obs["velocity"]
        x = self._buffer  # reused: the returned array is a fresh float32 copy
        x[:, :3] = errors
        x[:, 3] = meas
        x[:3, 4] = rates
        x[3, 4] = vel[2]
        x[:, 5] = self._prev_u
        return (x * self._inverse_scale).ravel().astype(np.float32)

    def gains(self, action: np.ndarray) -> np.ndarray:
        """(Kp, Ki, Kd) per axis, shape=(4, 3), for an action of shape (12,) in [-1, 1]."""
        a = np.reshape(np.asarray(action, dtype=float), (4, 3))  # float32 actions: in float64
        return self.static_gains * gain_multiplier(a, self.gain_bounds)

    def act(self, obs: Mapping[str, np.ndarray], action: np.ndarray) -> ControlOutput:
        if self._pending is None:
            raise ConfigError("observe() must come before act() in every control step")
        refs, meas, errors = self._pending
        self._pending = None
        out = self.cascade.apply_gains(obs, self.gains(action), refs, meas, errors)
        self._prev_u = out.commands
        return out


class RotorThrustCore:
    """Observation and action mapping of RotorThrust-v0 (no controller in the loop)."""

    observation_size = 15

    def __init__(self, params: QuadrotorParams, dt: float):
        self.params = params
        self.action_size = params.n_rotors  # one thrust per actuator
        self._lo, self._hi = params.thrust_min, params.thrust_max
        self._nan_gains = np.full((4, 3), np.nan)  # an end-to-end policy has no PID gains

    def reset(self) -> None:
        """Nothing to forget: the observation is the current state only."""

    def observe(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """The observation, shape=(15,) float32 (see the module docstring)."""
        x = np.concatenate(
            [
                obs["position_error"],
                obs["reference_velocity"] - obs["velocity"],
                obs["velocity"],
                obs["euler"][:2],
                obs["yaw_error"],
                obs["body_rates"],
            ]
        )
        return x.astype(np.float32)

    def thrusts(self, action: np.ndarray) -> np.ndarray:
        """Rotor thrusts, N, shape=(N,), for an action of shape (N,) in [-1, 1] (N rotors)."""
        a = np.asarray(action, dtype=float)
        return self._lo + 0.5 * (a + 1.0) * (self._hi - self._lo)

    def act(self, obs: Mapping[str, np.ndarray], action: np.ndarray) -> ControlOutput:
        """The action as a `ControlOutput`; the attitude setpoints reported are level
        (roll = pitch = 0) with the reference yaw, so its roll/pitch RMSE is the tilt's."""
        euler = obs["euler"]
        return ControlOutput(
            thrusts=self.thrusts(action),
            inputs=np.full(4, np.nan),
            saturated=False,
            references=np.array([0.0, 0.0, obs["reference_yaw"][0], obs["reference_position"][2]]),
            measurements=np.array([euler[0], euler[1], euler[2], obs["position"][2]]),
            errors=np.full((4, 3), np.nan),
            commands=np.full(4, np.nan),
            gains=self._nan_gains,
        )


def core_spaces(core) -> tuple[spaces.Box, spaces.Box]:
    """The Gymnasium (observation, action) spaces of an environment flying through `core`:
    unbounded float32 observations, actions in [-1, 1]."""
    return (
        spaces.Box(-np.inf, np.inf, (core.observation_size,), np.float32),
        spaces.Box(-1.0, 1.0, (core.action_size,), np.float32),
    )


class _TrackingEnv(gymnasium.Env):
    """A dm_env `mjpid.tasks` environment behind the Gymnasium API (see the module doc)."""

    metadata: ClassVar[dict] = {"render_modes": list(RENDER_MODES), "render_fps": 100}

    def __init__(
        self,
        task: str = "square",
        *,
        scenario: str | None = None,
        backend: str = "mujoco",
        model: str | Path | None = None,
        render_mode: str | None = None,
        time_limit: float | None = None,
        random_init: bool = False,
        width: int = 480,
        height: int = 360,
        camera: str = "track",
    ):
        """Args:
        task, backend: as `mjpid.tasks.load` (e.g. "square", "mujoco").
        scenario: a scenario preset, passed to `load` when given; recorded in `info`.
        model: MJCF scene, or a vehicle alone (flown in the arena); default the bundled scene.
        render_mode: None or "rgb_array" (frames from `mjpid.viz.frames.FrameRenderer`).
        time_limit: episode length, s; default the task's.
        random_init: perturb each episode's initial position and attitude.
        width, height, camera: frame size (px) and scene camera for rendering.
        """
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ConfigError(
                f"render_mode must be None or one of {', '.join(RENDER_MODES)}, got '{render_mode}'"
            )
        kwargs: dict = {"random_init": random_init}
        if time_limit is not None:
            kwargs["time_limit"] = time_limit
        if scenario is not None:
            kwargs["scenario"] = scenario
        self.model_path = Path(DEFAULT_SCENE if model is None else model)
        self.dm_env = load(task, backend=backend, seed=None, model_path=self.model_path, **kwargs)
        self.task_name, self.backend, self.scenario = task, backend, scenario
        self.params = self.dm_env.physics.params
        self.dt = self.dm_env.control_timestep()
        self.core = self._make_core()
        self.observation_space, self.action_space = core_spaces(self.core)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.dt)}
        self.render_mode = render_mode
        self._render_args = (width, height, camera)
        self._renderer = None
        self._ts = None
        self._ended = False
        self._action_shape = self.action_space.shape
        self._recorder: EpisodeRecorder | None = None
        self._t0 = 0.0

    def _make_core(self):
        raise NotImplementedError

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options:
            raise ConfigError(f"reset() takes no options, got {', '.join(sorted(options))}")
        if seed is not None:
            self.dm_env.task.random.seed(seed)  # as load(seed=seed): the eval's start
        self.core.reset()
        self._ts = self.dm_env.reset()
        self._recorder = EpisodeRecorder(self._ts.observation["position"])
        self._t0 = time.perf_counter()
        self._ended = False
        return self.core.observe(self._ts.observation), {"scenario": self.scenario}

    def step(self, action):
        if self._ts is None or self._ended:
            raise ConfigError(
                "call reset() before step()"
                if self._ts is None
                else "the episode has ended; call reset()"
            )
        a = np.asarray(action, dtype=float)
        if a.shape != self._action_shape:
            raise ConfigError(f"action must have shape {self._action_shape}, got {a.shape}")
        # Clipped like SB3 does; NaN stays NaN (the task then ends the episode).
        a = a.clip(-1.0, 1.0)
        obs = self._ts.observation
        out = self.core.act(obs, a)
        now = self.dm_env.physics.time()
        ts = self._ts = self.dm_env.step(out.thrusts)
        self._recorder.add(now, obs, out, ts.reward)
        observation = self.core.observe(ts.observation)
        if not ts.last():
            return observation, ts.reward, False, False, {}
        # The episode ends: dm_control's LAST step is a termination or the time limit.
        self._ended = True
        reason = self.dm_env.task.termination
        terminated = reason is not None
        reason = reason or "time_limit"
        episode = self._recorder.episode(reason, time.perf_counter() - self._t0)
        info = self._info(reason)
        info["metrics"] = episode_metrics(
            episode, self.dm_env.task.reference, self.params.hover_thrust
        )
        return observation, ts.reward, terminated, not terminated, info

    def _info(self, termination: str) -> dict:
        """The last step's info (a step inside the episode returns an empty one)."""
        return {
            "termination": termination,
            "time_s": self.dm_env.physics.time(),
            "scenario": self.scenario,
        }

    def render(self):
        """The current frame, (height, width, 3) uint8, in "rgb_array" mode; else None."""
        if self.render_mode is None:
            return None
        if self._ts is None:
            raise ConfigError("call reset() before render()")
        from mjpid.viz.frames import FrameRenderer, reference_path

        if self._renderer is None:
            width, height, camera = self._render_args
            self._renderer = FrameRenderer(self.model_path, width, height, camera)
            # dm_control's step limit is the episode length in control steps.
            seconds = min(self.dm_env._step_limit * self.dt, 1e4)
            self._path = reference_path(self.dm_env.task.reference, seconds)
        k = self.dm_env.physics.kinematics()
        return self._renderer.render(
            k.position,
            k.quaternion,
            path=self._path,
            target=self._ts.observation["reference_position"],
        )

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class GainTuningEnv(_TrackingEnv):
    """mjpid/GainTuning-v0: the agent schedules the cascade's 12 inner-loop gains."""

    def __init__(self, task: str = "square", *, design: CascadeDesign | None = None, **kwargs):
        """design: the static cascade (K^s); default `CascadeDesign.load()`. Other
        arguments: see `_TrackingEnv`."""
        self._design = design
        super().__init__(task, **kwargs)

    def _make_core(self):
        return GainTuningCore(self.params, self.dt, self._design)


class RotorThrustEnv(_TrackingEnv):
    """mjpid/RotorThrust-v0: the agent commands the rotor thrusts directly."""

    def _make_core(self):
        return RotorThrustCore(self.params, self.dt)
