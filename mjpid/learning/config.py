"""Configuration of the adaptive PID agents and of a training run (CleanRL style:
one dataclass, one docstring per field, defaults that are documented choices).

Units: the per-axis tuples follow `mjpid.control.AXES` = (roll, pitch, yaw, z); angles
rad, positions m, rates per second, PID commands are accelerations (rad/s^2 for the
attitude axes, m/s^2 for z). With `outer_agents` the agents' axes are `LEARNING_AXES`
(those four, then x and y: the outer loop's world-frame position loops), and x and y
take their normalisation from `outer_scales`.

About 520 lines, most of them the fields' docstrings: the two dataclasses and their
checks in one place (the type checks are `config_types.py`).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

from mjpid.errors import ConfigError
from mjpid.files import read_json_file
from mjpid.learning.bounds import check_bounds, legacy_gain_range
from mjpid.learning.config_types import check_types

OBJECTIVES = ("paper", "tracking", "return", "horizon")
TUNER_INPUT_SETS = ("paper", "plant")
VALUE_INPUT_SETS = ("axis", "tracking")
FEEDFORWARDS = ("none", "identifier")
FEEDFORWARD_GAINS = ("fixed", "learned")
IDENTIFIER_PRIORS = ("none", "nominal")
ALGOS = ("a3c", "a2c")
#: Where A3C's workers run (`mjpid train --engine`): this machine's processes, or Ray actors.
ENGINES = ("mp", "ray")
#: The agents' axes with outer_agents: the inner four, then the x/y outer loop.
LEARNING_AXES = ("roll", "pitch", "yaw", "z", "x", "y")
#: The default validation set (`mjpid.tasks.scenarios.VALIDATION_PRESETS`, repeated here
#: so the config does not import the plant; a test keeps the two equal).
VALIDATION_SET = (
    "val_payload_50_step",
    "val_rotor_70",
    "val_inertia_170",
    "val_wind_2",
    "val_lag_sag",
)
#: Seeds are 0 .. SEED_MAX (numpy's legacy seeding takes 32-bit seeds).
SEED_MAX = 2**32 - 1


@dataclasses.dataclass(frozen=True)
class AgentConfig:
    """The four per-axis agents: self-tuning PID net, system-identification actor, critic."""

    objective: str = "tracking"
    """"paper": the literal Eqs. 13-16 (R and L_a are identification losses plus effort;
    the tuner follows their gradient through u, Eq. 23). "tracking": the sysid nets learn
    the same way to predict the next state, the reward measures tracking, and the tuner
    descends the predicted next-step tracking error through the (frozen) sysid model.
    "return": the actor-critic reading; the sysid nets learn as for tracking, the tuner is
    a Gaussian policy over its pre-tanh output f (rollouts sample f, frozen evaluation
    flies the mean) trained with GAE advantages of the tracking reward minus
    kappa_du (delta u / command_scale)^2 against a value net on the tracking state.
    "horizon": the model-based reading; the sysid nets learn as for tracking, and the
    tuner descends the discounted tracking cost predicted by an H-step (`horizon`)
    unroll of the frozen identifier from each recorded state with the PID in the loop
    (`objectives.horizon_tuner_loss`)."""
    hidden: tuple[int, ...] = (16, 16)
    """Sizes of the sigmoid hidden layers of every net."""
    gain_bounds: tuple[float, float] = (0.5, 1.5)
    """(low, high): each inner-loop gain is K^s times a multiplier m in (low, high),
    m = 1 at a zero tuner output (`mjpid.learning.bounds`). The default is the paper
    reading K^s (1 + 0.5 tanh(.)); the wide variant is (0.25, 3). A config or checkpoint
    from before this field, with `gain_range: r`, means (1 - r, 1 + r)."""
    rollout_length: int = 50
    """L: control steps per rollout between updates (Algorithm 1's trajectory length;
    the paper gives none). 0.5 s at 100 Hz; 20 costs 25% more time per step."""
    gamma: float = 0.99
    """Discount of the TD error delta = R + gamma v(t+1) - v(t)."""
    kappa: tuple[float, float, float] = (1.0, 0.1, 0.01)
    """kappa1..3 of the reward: state error, rate error, control effort (Eq. 13)."""
    lambdas: tuple[float, float, float] = (1.0, 0.01, 0.5)
    """lambda1..3: actor prediction loss, entropy term, critic loss (Eqs. 14-15)."""
    zeta: float = 0.1
    """zeta of L_a: keeps the prediction loss alive when |delta| is small (Eq. 14)."""
    lr_tuner: float = 1e-3
    """Adam learning rate of the self-tuning nets."""
    lr_sysid: float = 1e-3
    """Adam learning rate of the system-identification actor and critic."""
    value_weight: float = 0.0
    """tracking objective only: weight of -v(u) (the frozen critic) in the tuner's loss."""
    sigma_bounds: tuple[float, float] = (0.05, 5.0)
    """sigma of the sysid Gaussian, in units of the prediction scale dt^2 * command_scale."""
    init_log_std: float = -1.6
    """return objective: initial log standard deviation of the policy over f, every axis
    and gain (exp(-1.6) = 0.2: the sampled multiplier moves by about +-10% around its mean
    with the default bounds); learned from then on."""
    horizon: int = 50
    """horizon objective: H, control steps of the identifier unroll (50: 0.5 s at 100 Hz);
    discounted by gamma."""
    gae_lambda: float = 0.95
    """return objective: lambda of the GAE(lambda) advantages (1: L-step returns)."""
    entropy_weight: float = 0.001
    """return objective: beta_H, weight of the policy's entropy bonus."""
    value_coef: float = 0.5
    """return objective: c_v, weight of the value loss c_v (V - G)^2."""
    kappa_du: float = 0.1
    """return objective: kappa4 of the reward's command-change (effort/chatter) penalty
    kappa4 ((u(t) - u(t-1)) / command_scale)^2; it also prices the chatter of sampled gains."""
    tuner_inputs: str = "paper"
    """"paper": the tuner's 7 inputs of Eqs. 6-8. "plant": two more per axis that change
    when the plant does: the identifier's one-step prediction residual s(t) - mu(t-1),
    low-passed (residual_tau), in units of the prediction scale D = dt^2 command_scale,
    and the feed-forward of `feedforward` over command_scale (0 when "none")."""
    residual_tau: float = 0.1
    """Time constant of the residual low-pass of tuner_inputs = "plant", s."""
    feedforward: str = "none"
    """"identifier": add the feed-forward -d_hat to the inner loops' commands, d_hat the
    low-passed (feedforward_tau) one-step prediction residual of the identification net
    divided by dt^2, i.e. the measured minus the predicted acceleration (rad/s^2, m/s^2),
    clipped to +-feedforward_limit command_scale. "none": no feed-forward."""
    identifier_prior: str = "none"
    """"none": the identification mean is 2 s(t) - s(t-1) + D head (Eq. 9 as read here).
    "nominal": it adds dt^2 u(t), the commanded acceleration (what the nominal plant does,
    the cascade inverting mass, inertia and tilt), and its head starts at zero, so the
    untrained identifier is the nominal model and learns the plant's departure from it."""
    feedforward_tau: float = 0.2
    """Time constant of the disturbance estimate d_hat, s."""
    feedforward_limit: float = 1.0
    """Largest feed-forward, in units of command_scale."""
    feedforward_washout_tau: float = 0.0
    """Washout of the feed-forward, s (0: none): the feed-forward is -(d_hat - d_slow),
    d_slow = d_hat low-passed with this time constant, so a standing bias of the
    identifier (what it learned of the randomized plants' average) is not fed forward
    and a change is, fading over this time while the integral takes it over."""
    feedforward_washout_order: int = 1
    """1: the washout above. 2: two such high-passes in series, -(h - LP(h)), h = d_hat -
    d_slow: a bias's response then integrates to zero over a flight instead of to
    feedforward_washout_tau times the bias (`disturbance.ResidualFilter.feedforward`)."""
    feedforward_gain: str = "fixed"
    """"fixed": the feed-forward enters the command at gain 1 (u = PID + ff). "learned":
    the self-tuning net schedules it, per axis: a fourth output f_g sets the gain g =
    sigmoid(2 f_g + b) in (0, 1), sigmoid(b) = feedforward_gain_init
    (`bounds.unit_gain`), and u = PID + g_applied ff, g_applied following g at most
    feedforward_gain_rate per second (bumpless: a change of g moves the command by at
    most feedforward_gain_rate dt |ff| in a step). The return objective only (f_g is a
    fourth component of its Gaussian policy, learned as the gains are); needs
    feedforward = "identifier"."""
    feedforward_gain_init: float = 0.5
    """feedforward_gain "learned": the gain at a zero tuner output (an untrained tuner),
    in (0, 1); dimensionless."""
    feedforward_gain_rate: float = 2.0
    """feedforward_gain "learned": the largest change of the applied gain, per second
    (1/s; 2: 0 to 1 in 0.5 s, 0.02 a step at 100 Hz)."""
    grad_clip: float = 10.0
    """Global gradient-norm clip per update."""
    lr_decay_steps: int = 0
    """Learning-rate schedule: every learning rate falls linearly with the run's control
    steps, lr (1 - steps / lr_decay_steps), to lr_final_fraction lr and stays there; set
    when each episode ends (A3C's workers read it from shared memory before each
    update). 0: constant (the paper's)."""
    lr_final_fraction: float = 0.1
    """The schedule's last learning rate, a fraction of the first."""
    normalize_advantages: bool = False
    """return objective: standardise the GAE advantages per axis over each update's batch
    (`objectives.normalized_advantages`) before the policy loss."""
    anchor_weight: float = 0.0
    """return objective: weight of the penalty anchor_weight |f_mean|^2 on the policy's
    mean pre-tanh output, which pulls the mean gains toward K^s (0: none)."""
    value_inputs: str = "axis"
    """return objective: what the value net sees. "axis": its own axis's six inputs
    (`nets.VALUE_INPUTS`). "tracking": those and the vehicle's tracking state, the
    position error r - p (m) and velocity error r' - v (m/s), world frame, the same six
    numbers for every axis: the roll and pitch returns are driven by the x/y outer
    loop's error after a waypoint jump, which their own axis does not show
    (docs/robustness/diagnosis.md, the value net)."""
    value_normalization: bool = False
    """return objective (A2C only): standardise the value net's inputs with running
    per-axis, per-input means and variances, updated from every update's batch (as
    SB3's VecNormalize does observations), and learn the value in units of a running
    return standard deviation, the output layer rescaled when it changes so the value
    is preserved (PopArt); both kept in the nets' buffers (`nets.ValueNormalizer`)."""
    lr_value: float = 0.0
    """return objective: Adam learning rate of the value net, its own parameter group (0:
    the value net learns at lr_tuner in the tuner's group, today's). With many lockstep
    environments a run makes few updates (16 x 50 steps each), too few for the value net
    at the policy's rate. Scheduled with the others (`lr_decay_steps`)."""
    state_scale: tuple[float, float, float, float] = (0.3, 0.3, 0.5, 1.0)
    """Normalisation of the states s and proportional errors e_p (rad, rad, rad, m)."""
    rate_scale: tuple[float, float, float, float] = (2.0, 2.0, 1.0, 1.0)
    """Normalisation of rates and derivative errors e_d (rad/s, ..., m/s)."""
    integral_scale: tuple[float, float, float, float] = (0.2, 0.2, 0.5, 0.5)
    """Normalisation of the integral errors e_i (rad s, ..., m s): the clamp limits."""
    command_scale: tuple[float, float, float, float] = (30.0, 30.0, 10.0, 5.0)
    """Normalisation of the PID outputs u (rad/s^2, ..., m/s^2)."""
    outer_agents: bool = False
    """False: the paper's four SISO agents (roll, pitch, yaw, z) and a static x/y outer
    loop. True: six, x and y (`LEARNING_AXES`) with their own tuner, identifier and
    critic (the same nets and objective) tuning the outer loop's gains within
    gain_bounds; their u is the loop's world-frame acceleration command (m/s^2), s the
    position (m). The feed-forward stays on the inner four: x and y get none (their
    nominal model leaves out the attitude loop's lag; see `AdaptivePID`)."""
    outer_scales: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 5.0)
    """With outer_agents: the x and y agents' normalisation of states and e_p (m), rates
    and e_d (m/s), e_i (m s; the x/y integral limit) and commands (m/s^2)."""

    @property
    def tuner_outputs(self) -> int:
        """Outputs of the self-tuning net per axis: (Kp, Ki, Kd), and the feed-forward's
        gain with feedforward_gain "learned"."""
        return 4 if self.feedforward_gain == "learned" else 3

    @property
    def n_axes(self) -> int:
        """How many SISO agents: 4, or 6 with outer_agents."""
        return len(self.axes)

    @property
    def axes(self) -> tuple[str, ...]:
        """The agents' axis names, in the nets' order."""
        return LEARNING_AXES if self.outer_agents else LEARNING_AXES[:4]

    def axis_scales(self, name: str) -> tuple[float, ...]:
        """One normalisation ("state", "rate", "integral" or "command") per agent axis:
        the `<name>_scale` field, then (outer_agents) x's and y's from outer_scales."""
        values = getattr(self, f"{name}_scale")
        if not self.outer_agents:
            return values
        outer = self.outer_scales[("state", "rate", "integral", "command").index(name)]
        return (*values, outer, outer)

    def __post_init__(self):
        check_types(self, "agent.")
        if self.objective not in OBJECTIVES:
            raise ConfigError(
                f"objective must be one of {', '.join(OBJECTIVES)}, got '{self.objective}'"
            )
        if self.tuner_inputs not in TUNER_INPUT_SETS:
            raise ConfigError(
                f"tuner_inputs must be one of {', '.join(TUNER_INPUT_SETS)}, got '{self.tuner_inputs}'"
            )
        if self.feedforward_washout_order not in (1, 2):
            raise ConfigError(
                f"feedforward_washout_order must be 1 or 2, got {self.feedforward_washout_order}"
            )
        if self.value_inputs not in VALUE_INPUT_SETS:
            raise ConfigError(
                f"value_inputs must be one of {', '.join(VALUE_INPUT_SETS)}, got '{self.value_inputs}'"
            )
        if self.feedforward not in FEEDFORWARDS:
            raise ConfigError(
                f"feedforward must be one of {', '.join(FEEDFORWARDS)}, got '{self.feedforward}'"
            )
        if self.feedforward_gain not in FEEDFORWARD_GAINS:
            raise ConfigError(
                f"feedforward_gain must be one of {', '.join(FEEDFORWARD_GAINS)}, "
                f"got '{self.feedforward_gain}'"
            )
        if self.feedforward_gain == "learned":
            if self.feedforward != "identifier":
                raise ConfigError(
                    "feedforward_gain 'learned' schedules a feed-forward: set feedforward "
                    f"to 'identifier' (got '{self.feedforward}')"
                )
            if self.objective != "return":
                raise ConfigError(
                    "feedforward_gain 'learned' is implemented for the return objective "
                    f"only (got '{self.objective}')"
                )
        if not 0.0 < self.feedforward_gain_init < 1.0:
            raise ConfigError(
                f"feedforward_gain_init must be in (0, 1), got {self.feedforward_gain_init}"
            )
        if not self.feedforward_gain_rate > 0:
            raise ConfigError(
                f"feedforward_gain_rate must be positive (1/s), got {self.feedforward_gain_rate}"
            )
        if self.identifier_prior not in IDENTIFIER_PRIORS:
            raise ConfigError(
                f"identifier_prior must be one of {', '.join(IDENTIFIER_PRIORS)}, "
                f"got '{self.identifier_prior}'"
            )
        if not 0.0 <= self.gae_lambda <= 1.0:
            raise ConfigError(f"gae_lambda must be in [0, 1], got {self.gae_lambda}")
        if self.feedforward_washout_tau < 0:
            raise ConfigError(
                f"feedforward_washout_tau must be >= 0, got {self.feedforward_washout_tau}"
            )
        for name in ("residual_tau", "feedforward_tau", "feedforward_limit"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be positive, got {getattr(self, name)}")
        if self.horizon < 1:
            raise ConfigError(f"horizon must be >= 1, got {self.horizon}")
        if self.rollout_length < 1:
            raise ConfigError(f"rollout_length must be >= 1, got {self.rollout_length}")
        if not 0.0 <= self.gamma < 1.0:
            raise ConfigError(f"gamma must be in [0, 1), got {self.gamma}")
        check_bounds(self.gain_bounds)
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise ConfigError(f"hidden sizes must be positive, got {self.hidden}")
        lo, hi = self.sigma_bounds
        if not 0.0 < lo < hi:
            raise ConfigError(f"sigma_bounds must satisfy 0 < min < max, got {self.sigma_bounds}")
        for name in (
            "state_scale",
            "rate_scale",
            "integral_scale",
            "command_scale",
            "outer_scales",
        ):
            values = getattr(self, name)
            if len(values) != 4 or any(v <= 0 for v in values):
                raise ConfigError(f"{name} needs four positive numbers, got {values}")
        if self.lr_decay_steps < 0 or not 0.0 < self.lr_final_fraction <= 1.0:
            raise ConfigError(
                "lr_decay_steps must be >= 0 and lr_final_fraction in (0, 1], got "
                f"{self.lr_decay_steps}, {self.lr_final_fraction}"
            )
        for name in ("lr_tuner", "lr_sysid", "grad_clip"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be positive, got {getattr(self, name)}")
        for name in (
            "zeta",
            "value_weight",
            "kappa",
            "lambdas",
            "entropy_weight",
            "value_coef",
            "kappa_du",
            "anchor_weight",
            "lr_value",
        ):
            values = getattr(self, name)
            if any(v < 0 for v in (values if isinstance(values, tuple) else (values,))):
                raise ConfigError(f"{name} must not be negative, got {values}")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """One training run: algorithm, workload, seeds, where the plant comes from."""

    algo: str = "a3c"
    """"a3c": W asynchronous worker processes sharing global nets (Algorithm 1).
    "a2c": W environments stepped in lockstep in one process, one update per rollout."""
    workers: int = 2
    """W: worker processes (A3C) or lockstep environments (A2C); A2C with 1 is the paper's."""
    envs: int = 1
    """E: environments per worker stepped together on one batched plant
    (`mjpid.sim.batched`); A2C flies W x E lockstep environments in one process (the
    same episodes as W x E workers of 1); each A3C worker flies E in lockstep, its
    updates over all E (the mp engine; the Ray engine's workers take 1)."""
    episodes: int = 10
    """Total episodes to collect, over all workers (the experience budget)."""
    task: str = "square"
    """Task to train on (see `mjpid.tasks`)."""
    episode_seconds: float | None = None
    """Episode length, s; None: the task's own (100 s for the square)."""
    backend: str = "mujoco"
    """Plant to train on: mujoco, eq1 or rigid_body."""
    model: str = ""
    """MJCF file of the plant; empty: the bundled scene."""
    scenario: str = "nominal"
    """Plant, wind and sensor effects (`mjpid.tasks.scenarios`): a preset, presets joined
    by '+', or a JSON file; "randomized" draws a new one every episode."""
    seed: int = 0
    """Base seed: worker i uses seed + i for its environment and noise."""
    random_init: bool = True
    """Perturb each episode's initial state (so workers see different starts)."""
    checkpoint_every: int = 5
    """Episodes between checkpoints (and one at the end)."""
    validate_every: int = 0
    """Control steps between validations (0: none), checked at episode ends: the current
    weights, frozen, fly `validation_scenarios` (`mjpid.learning.validation`); the
    metrics log records the costs, DIR/best.pt keeps the best-on-validation weights."""
    validation_scenarios: tuple[str, ...] = VALIDATION_SET
    """The validation set (docs/scenarios.md); it must not overlap `scenario`."""
    validation_seconds: float = 20.0
    """Length of each validation flight, s (> 3: the headline cost leaves out the first
    3 s after the start and after each waypoint jump)."""
    validation_seed: int = 0
    """Seed of the validation flights (initial state, turbulence, sensor noise)."""
    plateau_min_steps: int = 0
    """Train to a plateau: from this many control steps on (0: never), stop when the
    best validation mean improved by less than `plateau_tolerance` over the last
    `plateau_fraction` of the steps; `episodes` stays the maximum budget."""
    plateau_fraction: float = 0.25
    """The plateau rule's window, as a fraction of the steps so far."""
    plateau_tolerance: float = 0.02
    """The plateau rule's least relative improvement of the best validation mean."""
    guard_factor: float = 0.0
    """The validation guard (0: off; else in (0, 1)): at a validation whose mean ratio
    is more than `guard_tolerance` above the best so far, the run goes back to the best
    weights (DIR/best.pt: every net, the value statistics included; the optimiser's
    moments are kept) and multiplies its learning rates by this factor, so it only
    keeps stretches of learning that did not make validation worse and takes smaller
    steps after each that did (speech recognition's "newbob" schedule;
    `mjpid.learning.validation`). Needs validate_every > 0."""
    guard_tolerance: float = 0.02
    """The guard's relative margin over the best validation mean ratio."""
    agent: AgentConfig = dataclasses.field(default_factory=AgentConfig)
    """The agents' networks and objective."""

    def __post_init__(self):
        if isinstance(self.agent, dict):  # the agent's fields as read from JSON
            object.__setattr__(self, "agent", _agent_from_dict(self.agent))
        check_types(self)
        if self.algo not in ALGOS:
            raise ConfigError(f"algo must be one of {', '.join(ALGOS)}, got '{self.algo}'")
        if self.workers < 1:
            raise ConfigError(f"workers must be >= 1, got {self.workers}")
        if self.envs < 1:
            raise ConfigError(f"envs must be >= 1, got {self.envs}")
        if self.episodes < 1:
            raise ConfigError(f"episodes must be >= 1, got {self.episodes}")
        if self.checkpoint_every < 1:
            raise ConfigError(f"checkpoint_every must be >= 1, got {self.checkpoint_every}")
        if self.validate_every < 0:
            raise ConfigError(f"validate_every must be >= 0, got {self.validate_every}")
        if not self.validation_seconds > 3.0:  # the headline cost leaves out the first 3 s
            raise ConfigError(
                f"validation_seconds must be > 3 (the settling window), got {self.validation_seconds}"
            )
        if self.validation_seed < 0 or self.plateau_min_steps < 0:
            raise ConfigError("validation_seed and plateau_min_steps must be >= 0")
        if not 0.0 < self.plateau_fraction < 1.0 or self.plateau_tolerance < 0:
            raise ConfigError(
                "plateau_fraction must be in (0, 1) and plateau_tolerance >= 0, got "
                f"{self.plateau_fraction}, {self.plateau_tolerance}"
            )
        if self.agent.value_normalization and self.algo != "a2c":
            raise ConfigError(
                "agent.value_normalization (running value statistics) is implemented for A2C only"
            )
        if not 0.0 <= self.guard_factor < 1.0 or self.guard_tolerance < 0:
            raise ConfigError(
                "guard_factor must be in [0, 1) and guard_tolerance >= 0, got "
                f"{self.guard_factor}, {self.guard_tolerance}"
            )
        if self.guard_factor and not self.validate_every:
            raise ConfigError("guard_factor needs validations: set validate_every > 0")
        if self.plateau_min_steps and not self.validate_every:
            raise ConfigError("plateau_min_steps needs validations: set validate_every > 0")
        if self.episode_seconds is not None and not self.episode_seconds > 0:
            raise ConfigError(f"episode_seconds must be positive, got {self.episode_seconds}")
        if self.workers > self.episodes:
            raise ConfigError(
                f"workers ({self.workers}) must not exceed episodes ({self.episodes}): "
                f"the extra workers would have no episode to fly (use --workers {self.episodes})"
            )
        if self.seed < 0:
            raise ConfigError(f"seed must be >= 0, got {self.seed}")
        # Workers and episodes derive their seeds from this one (see a3c.py, a2c.py).
        span = self.workers * self.envs + 1000 * self.episodes
        if self.seed + span > SEED_MAX:
            raise ConfigError(
                f"seed {self.seed} is too large: this run derives seeds up to seed + {span}, "
                f"which must stay <= {SEED_MAX}"
            )
        from mjpid.tasks.scenarios import get_scenario

        get_scenario(self.scenario)  # a bad name or file is refused here, not in a worker
        if self.validate_every:
            from mjpid.tasks.scenarios import check_disjoint

            check_disjoint([self.scenario], self.validation_scenarios, [])

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        if not isinstance(data, dict):
            raise ConfigError(f"a config must be a JSON object of fields, got {_json_kind(data)}")
        data = dict(data)
        agent = data.pop("agent", None) or {}
        if not isinstance(agent, dict):
            raise ConfigError(f"agent must be a JSON object of fields, got {_json_kind(agent)}")
        agent = dict(agent)
        known = {f.name for f in dataclasses.fields(cls)}
        known_agent = {f.name for f in dataclasses.fields(AgentConfig)} | set(LEGACY_AGENT_FIELDS)
        unknown = sorted(set(data) - known) + [
            f"agent.{k}" for k in sorted(set(agent) - known_agent)
        ]
        if unknown:
            raise ConfigError(f"unknown config field(s): {', '.join(unknown)}")
        data = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        try:
            return cls(agent=agent, **data)
        except TypeError as exc:
            raise ConfigError(f"bad config: {exc}") from None

    @classmethod
    def load(cls, path: str | Path) -> TrainConfig:
        return cls.from_dict(read_json_file(path, "config file"))


#: Agent fields of older configs and checkpoints, read as their replacements:
#: gain_range r -> gain_bounds (1 - r, 1 + r).
LEGACY_AGENT_FIELDS = ("gain_range",)


def _agent_from_dict(fields: dict[str, Any]) -> AgentConfig:
    """An AgentConfig from JSON-like fields (lists become tuples; legacy fields become
    their replacements, see `LEGACY_AGENT_FIELDS`)."""
    known = {f.name for f in dataclasses.fields(AgentConfig)} | set(LEGACY_AGENT_FIELDS)
    unknown = sorted(set(fields) - known)
    if unknown:
        raise ConfigError(f"unknown config field(s): {', '.join('agent.' + k for k in unknown)}")
    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()}
    if "gain_range" in fields:
        if "gain_bounds" in fields:
            raise ConfigError("agent.gain_range (legacy) and agent.gain_bounds: give one of them")
        fields["gain_bounds"] = legacy_gain_range(fields.pop("gain_range"))
    return AgentConfig(**fields)


def _json_kind(value) -> str:
    kinds = {list: "a list", str: "a string", bool: "true/false", type(None): "null"}
    return kinds.get(type(value), "a number" if isinstance(value, int | float) else repr(value))


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def worker_warning(config: TrainConfig, cpus: int | None = None) -> str | None:
    """A one-line warning when A3C asks for more worker processes than there are CPUs, else None.

    A2C steps its environments in one process, so its worker count is not limited by CPUs.
    """
    cpus = usable_cpus() if cpus is None else cpus
    if config.algo != "a3c" or config.workers <= cpus:
        return None
    return (
        f"{config.workers} A3C workers on {cpus} CPU(s): they will share the cores, so each "
        f"runs about {config.workers / cpus:.2g}x slower, and each worker process holds its "
        "own copy of torch in memory"
    )
