"""Quadrotor tracking tasks in the dm_control suite style, on any mjpid backend.

A `TrackingTask` only sets the initial state, builds the observation, gives the reward
and decides termination, the last three by `mjpid.tasks.tracking`'s functions (E = 1;
the batched environment calls them over E); the reference trajectory is a plain object
from `mjpid.tasks.references`. Factories registered by name build the environment:

    env = load("square", backend="mujoco", seed=0)

Control runs at 100 Hz over the model's 1 ms physics by default; the control period
must be a whole number of physics steps.
"""

from __future__ import annotations

import collections
import dataclasses
import inspect
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from mjpid.errors import ConfigError
from mjpid.paths import DEFAULT_SCENE
from mjpid.sim.physics import BACKENDS, make_physics
from mjpid.sim.state import QuadState
from mjpid.tasks import references as refs
from mjpid.tasks import scenarios as scen
from mjpid.tasks import tracking

DEFAULT_CONTROL_TIMESTEP = 0.01  # s: 100 Hz, as in the paper's predecessor

_TASKS: dict[str, Callable[..., control.Environment]] = {}


def register(name: str):
    """Decorator: register an environment factory under `name`; `ConfigError` if the name
    is taken (a second factory would silently replace the first)."""

    def wrap(factory):
        if name in _TASKS:
            raise ConfigError(f"a task named '{name}' is already registered")
        _TASKS[name] = factory
        return factory

    return wrap


def task_names() -> tuple[str, ...]:
    return tuple(_TASKS)


@dataclasses.dataclass(frozen=True, eq=False)
class EpisodeStart:
    """What an episode starts from (`TrackingTask.draw_episode`)."""

    scenario: scen.Scenario
    """The scenario as drawn for the episode."""
    plant: scen.PlantRuntime | None
    """Its plant effects (None: the nominal plant); not started yet."""
    sensor: scen.SensorRuntime | None
    """Its sensor effects (None: exact measurements)."""
    state: QuadState
    """The initial state (batch of one), at rest."""


class TrackingTask(base.Task):
    """Follow a reference trajectory; reward in [0, 1] for being on it and upright."""

    def __init__(
        self,
        reference: refs.Reference,
        start_position: tuple[float, float, float],
        *,
        random_init: bool = False,
        init_position_noise: float = 0.1,
        init_attitude_noise_deg: float = 5.0,
        max_tilt_deg: float = 75.0,
        reward_margin: float = 1.0,
        scenario: scen.Scenario | str | None = None,
        random=None,
        scenario_seed: int | None = None,
    ):
        """Args:
        reference: the trajectory to follow.
        start_position: initial position, world frame, m (at rest, level, yaw 0).
        random_init: perturb the initial position (uniform +-init_position_noise m per
          axis) and attitude (+-init_attitude_noise_deg roll and pitch, twice that yaw).
        max_tilt_deg: the episode ends when the body z axis tilts beyond this, deg.
        reward_margin: distance from the reference, m, at which the tracking reward
          has fallen to 0.1.
        scenario: a `mjpid.tasks.scenarios.Scenario`, preset name or JSON file: plant,
          wind and sensor effects (default nominal). A randomized one is drawn anew
          each episode.
        random: seed or numpy RandomState for the initial-state noise.
        scenario_seed: seed of the scenario's draws (gusts, sensor noise, randomized).
        """
        super().__init__(random=random)
        self.reference = reference
        self.start_position = np.asarray(start_position, dtype=float)
        self.random_init = random_init
        self.init_position_noise = init_position_noise
        self.init_attitude_noise = math.radians(init_attitude_noise_deg)
        self.max_tilt = math.radians(max_tilt_deg)
        self.reward_margin = reward_margin
        self.termination: str | None = None
        self._ref_cache: tuple = (None, None)
        self.scenario = scen.get_scenario(scenario)
        self._scenario_rng = np.random.default_rng(scenario_seed)
        self.episode_scenario: scen.Scenario = self.scenario
        """The scenario as drawn for the current episode."""
        self._sensor: scen.SensorRuntime | None = None

    def draw_episode(self, params, scenario_rng, random, scenario=None) -> EpisodeStart:
        """The next episode's draws: the scenario (a randomized one drawn anew), its plant
        and sensor runtimes and the initial state, from the scenario's generator and the
        initial-state `random` (numpy RandomState). The one home of these draws: the
        batched environments (`mjpid.tasks.batched`) make them per vehicle through it.
        scenario: fly this `Scenario` instead of the task's own (a batch whose vehicles
        fly different scenarios of one task)."""
        drawn = (self.scenario if scenario is None else scenario).realize(scenario_rng)
        plant = any(isinstance(e, scen.PLANT_EFFECTS) for e in drawn.effects)
        runtime = scen.PlantRuntime(drawn, params, scenario_rng) if plant else None
        sensors = drawn.of_type(scen.SensorNoise)
        sensor = scen.SensorRuntime(sensors[-1], scenario_rng) if sensors else None
        position = self.start_position.copy()
        euler = np.zeros(3)
        starts = drawn.of_type(scen.InitialState)
        if self.random_init or starts:
            noise = starts[-1].position if starts else self.init_position_noise
            a = math.radians(starts[-1].attitude_deg) if starts else self.init_attitude_noise
            position += random.uniform(-noise, noise, 3)
            euler = random.uniform([-a, -a, -2 * a], [a, a, 2 * a])
        state = QuadState.from_euler(position, np.zeros(3), euler, np.zeros(3))
        return EpisodeStart(drawn, runtime, sensor, state)

    def initialize_episode(self, physics):
        start = self.draw_episode(physics.params, self._scenario_rng, self.random)
        self.episode_scenario = start.scenario
        physics.set_plant(start.plant)
        self._sensor = start.sensor
        physics.set_vehicle_state(start.state)
        self.termination = None
        self._ref_cache = (None, None)
        super().initialize_episode(physics)

    def before_step(self, action, physics):
        action = np.asarray(action, dtype=float)
        n = physics.params.n_rotors
        if action.shape != (n,) or not tracking.finite_actions(action):
            self.termination = "non_finite"
            action = np.zeros(n)
        physics.set_control(action)

    def action_spec(self, physics):
        p = physics.params
        return specs.BoundedArray(
            shape=(p.n_rotors,),
            dtype=float,
            minimum=np.array(p.thrust_min),
            maximum=np.array(p.thrust_max),
            name="rotor_thrusts",
        )

    # The task's logic is `mjpid.tasks.tracking`'s, E = 1 (one environment's arrays, no
    # batch axis); the batched environment calls the same functions over E.
    def _reference_at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`tracking.reference_at` t, cached for the current step."""
        if self._ref_cache[0] != t:
            self._ref_cache = (t, tracking.reference_at(self.reference, t))
        return self._ref_cache[1]

    def get_observation(self, physics):
        """`tracking.observation`: named arrays, shape=(k,): the measured state (world
        frame, ZYX Euler; what the controller sees, corrupted by the scenario's sensors),
        reference, tracking error, and the true position, velocity and attitude
        (`true_*`, for metrics)."""
        k = physics.kinematics()
        truth = (k.position, k.velocity, k.euler)
        if self._sensor is None:
            measured = (*truth, k.euler_rates, k.body_rates)
        else:
            measured = self._sensor.measure(k.position, k.velocity, k.euler, k.body_rates)
        obs = tracking.observation(measured, self._reference_at(physics.time()), truth)
        return collections.OrderedDict(obs)

    def get_reward(self, physics):
        """`tracking.tracking_reward`."""
        k = physics.kinematics()
        ref_pos = self._reference_at(physics.time())[0]
        return float(tracking.tracking_reward(ref_pos, k.position, k.tilt, self.reward_margin))

    def get_termination(self, physics):
        """`tracking.termination_reasons`; the reason is kept in `termination`."""
        if self.termination is None:
            finite = physics.state_is_finite()
            contact = finite and physics.ground_contact()
            self.termination = tracking.termination_reasons(
                (finite,), (contact,), (physics.tilt(),), self.max_tilt
            )[0]
        return None if self.termination is None else 0.0


def _environment(
    task: TrackingTask,
    backend: str,
    model_path,
    time_limit: float,
    control_timestep: float,
) -> control.Environment:
    physics = make_physics(backend, model_path)
    h = physics.timestep()
    ratio = control_timestep / h
    if control_timestep <= 0 or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ConfigError(
            f"control period {control_timestep:g} s is not a whole multiple of the physics step {h:g} s"
        )
    if not time_limit > 0:
        raise ConfigError(f"time limit must be positive, got {time_limit:g} s")
    return control.Environment(
        physics, task, time_limit=time_limit, n_sub_steps=round(ratio), legacy_step=False
    )


def _tracking(
    reference,
    start,
    *,
    backend,
    seed,
    model_path,
    time_limit,
    control_timestep=DEFAULT_CONTROL_TIMESTEP,
    **task_kwargs,
):
    task = TrackingTask(reference, start, random=seed, scenario_seed=seed, **task_kwargs)
    return _environment(task, backend, model_path, time_limit, control_timestep)


@register("square")
def square(side=2.0, height=1.0, period=50.0, start_height=0.5, time_limit=100.0, **kwargs):
    """The paper's square: corners (0,0), (side,0), (side,side), (0,side) held in turn.

    Starts at rest at (0, 0, start_height): the first quarter is the climb to `height`.
    """
    reference = refs.SquareWaypoints(side=side, height=height, period=period)
    return _tracking(reference, (0.0, 0.0, start_height), time_limit=time_limit, **kwargs)


@register("square_constant_speed")
def square_constant_speed(side=2.0, height=1.0, period=50.0, time_limit=100.0, **kwargs):
    """The square flown along its edges at 4 side / period m/s (0.16 m/s by default)."""
    reference = refs.SquareConstantSpeed(side=side, height=height, period=period)
    return _tracking(reference, (0.0, 0.0, height), time_limit=time_limit, **kwargs)


@register("hover")
def hover(point=(0.0, 0.0, 1.0), time_limit=10.0, **kwargs):
    """Hold a point; starts there (use random_init=True for a disturbance)."""
    return _tracking(refs.Hold(point=tuple(point)), point, time_limit=time_limit, **kwargs)


@register("step")
def step(start=(0.0, 0.0, 1.0), end=(1.0, 1.0, 1.5), at=1.0, time_limit=10.0, **kwargs):
    """A 3-D position step from `start` to `end` at `at` seconds."""
    reference = refs.Step(start=tuple(start), end=tuple(end), at=at)
    return _tracking(reference, start, time_limit=time_limit, **kwargs)


@register("circle")
def circle(radius=1.0, height=1.0, period=20.0, time_limit=40.0, **kwargs):
    """A horizontal circle of `radius` m, one lap per `period` s; starts on it at rest."""
    reference = refs.Circle(radius=radius, height=height, period=period)
    return _tracking(reference, tuple(reference.position(0.0)), time_limit=time_limit, **kwargs)


@register("helix")
def helix(radius=1.0, height=0.5, climb=0.05, period=20.0, time_limit=40.0, **kwargs):
    """The circle climbing at `climb` m/s from `height`."""
    reference = refs.Helix(radius=radius, height=height, climb=climb, period=period)
    return _tracking(reference, tuple(reference.position(0.0)), time_limit=time_limit, **kwargs)


@register("figure_eight")
def figure_eight(a=1.5, b=1.5, height=1.0, period=20.0, time_limit=40.0, **kwargs):
    """A horizontal figure eight (x = a sin wt, y = b/2 sin 2wt) at `height`, one lap per
    `period` s (peak speed 0.67 m/s by default); starts at its centre, at rest."""
    reference = refs.FigureEight(a=a, b=b, height=height, period=period)
    return _tracking(reference, tuple(reference.position(0.0)), time_limit=time_limit, **kwargs)


@register("figure_eight_nf")
def figure_eight_nf(a=1.25, b=1.5, height=1.0, period=2.0 * math.pi, time_limit=None, **kwargs):
    """Neural-Fly's figure eight: 2.5 m x 1.5 m (a = 1.25, b = 1.5), a 6.28 s (2 pi) lap
    (peak speed 1.95 m/s, peak acceleration 3.0 m/s^2), four laps by default."""
    limit = 4.0 * period if time_limit is None else time_limit
    return figure_eight(a=a, b=b, height=height, period=period, time_limit=limit, **kwargs)


def load(
    task_name: str,
    *,
    backend: str = "mujoco",
    seed: int | None = None,
    model_path: str | Path = DEFAULT_SCENE,
    **task_kwargs,
) -> control.Environment:
    """A dm_env environment for `task_name` on `backend` ("mujoco", "eq1", "rigid_body")."""
    if task_name not in _TASKS:
        raise ConfigError(f"unknown task '{task_name}'; choose from: {', '.join(_TASKS)}")
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend '{backend}'; choose from: {', '.join(BACKENDS)}")
    factory = _TASKS[task_name]
    allowed = _keyword_names(factory, _tracking, TrackingTask.__init__) - {
        "reference",
        "start",
        "random",
        "scenario_seed",
    }
    unknown = sorted(set(task_kwargs) - allowed - {"backend", "seed", "model_path"})
    if unknown:
        raise ConfigError(
            f"task '{task_name}' takes no option {', '.join(unknown)}; options: {', '.join(sorted(allowed))}"
        )
    return factory(backend=backend, seed=seed, model_path=model_path, **task_kwargs)


def _keyword_names(*functions) -> set[str]:
    names = set()
    for fn in functions:
        for p in inspect.signature(fn).parameters.values():
            if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.name != "self":
                names.add(p.name)
    return names
