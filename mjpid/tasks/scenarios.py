"""Robustness scenarios: what the plant, the air and the sensors do to the vehicle.

A `Scenario` is a name and a tuple of effects (frozen dataclasses, below). Effects
compose (``payload_30+wind_dryden`` or `Scenario.compose`), are seeded by the task's
seed, and act identically on every backend:

- plant effects (`Payload`, `InertiaScale`, `RotorFault`, `MotorLag`, `BatterySag`,
  `Wind`) run inside the physics step, once per physics step (1 ms), through
  `PlantRuntime`: mass properties change at their time, the rotor thrusts the body
  feels are the commanded ones (clamped to the rotor range) filtered by the motor lag
  and scaled by each rotor's efficiency and the battery sag, and the aerodynamic drag
  of `Wind` is a world-frame force at the centre of mass, held over the physics step;
- sensor effects (`SensorNoise`) corrupt what the controller observes (`SensorRuntime`,
  applied by the task); metrics always use the true state;
- `InitialState` randomises the start as ``random_init`` does.

Formulas, units and the presets are documented in docs/scenarios.md. Frames: world z
up, body x forward / y left / z up; SI units; times are seconds from the episode start.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from mjpid.errors import ConfigError
from mjpid.files import read_json_file
from mjpid.sim.state import euler_rates_from_body_rates
from mjpid.sim.vehicle import QuadrotorParams

KNOT = 0.514444  # m/s
FOOT = 0.3048  # m


# ------------------------------------------------------------------------------------
# Effects
@dataclasses.dataclass(frozen=True)
class Payload:
    """A payload rigidly attached to the vehicle: picked up at `at`, or carried from
    the start and released at `at` (`drop`)."""

    mass_fraction: float = 0.3
    """Payload mass over the nominal vehicle mass (0.3: +30 %)."""
    at: float = 0.0
    """When it is picked up (or dropped), s; 0: from the start."""
    drop: bool = False
    """Carried from the start and released at `at` instead of picked up."""
    inertia_fraction: float | None = None
    """Its own moments about its centre of mass over the vehicle's (Jx, Jy, Jz);
    default `mass_fraction` (a payload distributed like the vehicle)."""
    com_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Its centre of mass in the body frame, m (MuJoCo backend only: the analytic
    models keep the centre of mass at the body origin)."""

    def __post_init__(self):
        if not self.mass_fraction > 0:
            raise ConfigError(f"payload mass_fraction must be > 0, got {self.mass_fraction}")
        if self.inertia_fraction is not None and self.inertia_fraction < 0:
            raise ConfigError(f"payload inertia_fraction must be >= 0, got {self.inertia_fraction}")
        if self.at < 0:
            raise ConfigError(f"payload time 'at' must be >= 0, got {self.at}")
        if self.drop and self.at == 0:
            raise ConfigError("a dropped payload needs a drop time 'at' > 0")
        if len(self.com_offset) != 3:
            raise ConfigError(f"payload com_offset needs 3 numbers, got {self.com_offset}")


@dataclasses.dataclass(frozen=True)
class InertiaScale:
    """The vehicle's moments of inertia scaled by `factor` from the start."""

    factor: float = 2.0

    def __post_init__(self):
        if not self.factor > 0:
            raise ConfigError(f"inertia scale factor must be > 0, got {self.factor}")


@dataclasses.dataclass(frozen=True)
class RotorFault:
    """Loss of efficiency: from `at` on, the listed rotors give `efficiency` times the
    commanded thrust (and reaction torque)."""

    rotors: tuple[int, ...] = (1,)
    """Rotor numbers 1..4 (1 front, 2 right, 3 back, 4 left)."""
    efficiency: float = 0.6
    at: float = 0.0
    """When the fault appears, s."""

    def __post_init__(self):
        if not self.rotors or any(r not in (1, 2, 3, 4) for r in self.rotors):
            raise ConfigError(f"rotor fault rotors must be among 1..4, got {self.rotors}")
        if not 0.0 <= self.efficiency <= 1.0:
            raise ConfigError(f"rotor efficiency must be in [0, 1], got {self.efficiency}")
        if self.at < 0:
            raise ConfigError(f"rotor fault time 'at' must be >= 0, got {self.at}")


@dataclasses.dataclass(frozen=True)
class MotorLag:
    """First-order motor response: thrust f follows the command c as f' = (c - f) / tau
    (exact discretisation per physics step, f starts at the first command)."""

    time_constant: float = 0.05
    """tau, s."""

    def __post_init__(self):
        if not self.time_constant > 0:
            raise ConfigError(f"motor time_constant must be > 0, got {self.time_constant}")


@dataclasses.dataclass(frozen=True)
class BatterySag:
    """Slow loss of thrust coefficient: every rotor gives max(1 - rate t, floor) times
    its command."""

    rate: float = 0.003
    """Fractional loss per second, 1/s."""
    floor: float = 0.7
    """Lowest fraction reached."""

    def __post_init__(self):
        if self.rate < 0 or not 0 < self.floor <= 1:
            raise ConfigError(f"battery sag needs rate >= 0, floor in (0, 1]; got {self}")


@dataclasses.dataclass(frozen=True)
class Wind:
    """Steady wind plus Dryden turbulence (MIL-F-8785C), acting through quadratic drag

        F = -k |v - w| (v - w)     (world frame, N; v the vehicle's velocity, w the wind)

    Turbulence: the low-altitude Dryden model at `altitude` (ft-based formulas of the
    spec, converted): sigma_w = 0.1 W20, sigma_u = sigma_v = sigma_w / (0.177 +
    0.000823 h)^0.4, L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2 (h in ft), with W20
    the wind speed at 20 ft of the intensity (light 15 kt, moderate 30 kt, severe 45 kt),
    u along the mean wind, v across it (horizontal), w vertical, frozen turbulence
    advected at the mean wind speed. `sigma`/`length_scale` override the spec's values.
    """

    mean: tuple[float, float, float] = (3.0, 0.0, 0.0)
    """Mean wind velocity, world frame, m/s."""
    turbulence: str = "none"
    """none, light, moderate or severe."""
    altitude: float = 3.048
    """Altitude for the turbulence scales, m (the spec's formulas hold from 10 ft up)."""
    sigma: tuple[float, float, float] | None = None
    """Turbulence intensities (u, v, w), m/s; default from `turbulence`."""
    length_scale: tuple[float, float, float] | None = None
    """Scale lengths (L_u, L_v, L_w), m; default from `altitude`."""
    drag_coefficient: float = 0.03
    """k = rho C_d A / 2, N s^2 / m^2 (rho 1.225 kg/m^3, C_d A 0.049 m^2)."""
    oscillation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Amplitude of a sinusoidal wind added to the mean, world frame, m/s: the wind is
    mean + oscillation sin(oscillation_frequency t) (Neural-Fly's 8.5 + 2.4 sin(t))."""
    oscillation_frequency: float = 1.0
    """Angular frequency of the sinusoidal part, rad/s."""

    def __post_init__(self):
        if len(self.oscillation) != 3:
            raise ConfigError(f"wind oscillation needs 3 numbers, got {self.oscillation}")
        if not self.oscillation_frequency >= 0:
            raise ConfigError(
                f"wind oscillation_frequency must be >= 0, got {self.oscillation_frequency}"
            )
        if self.turbulence not in TURBULENCE_W20_KNOTS and self.turbulence != "none":
            raise ConfigError(
                f"wind turbulence must be none, {', '.join(TURBULENCE_W20_KNOTS)}; got "
                f"'{self.turbulence}'"
            )
        if len(self.mean) != 3:
            raise ConfigError(f"wind mean needs 3 numbers, got {self.mean}")
        if self.drag_coefficient < 0:
            raise ConfigError(f"wind drag_coefficient must be >= 0, got {self.drag_coefficient}")
        if self.turbulent and math.hypot(self.mean[0], self.mean[1]) <= 0:
            raise ConfigError(
                "Dryden turbulence needs a horizontal mean wind (it is advected by it)"
            )
        if not self.altitude > 0:
            raise ConfigError(f"wind altitude must be > 0, got {self.altitude}")

    @property
    def turbulent(self) -> bool:
        return self.turbulence != "none" or self.sigma is not None

    def scales(self) -> tuple[np.ndarray, np.ndarray]:
        """(sigma (u, v, w) m/s, L (u, v, w) m) of the turbulence."""
        h = self.altitude / FOOT
        base = 0.177 + 0.000823 * h
        if self.sigma is not None:
            sigma = np.asarray(self.sigma, float)
        elif self.turbulence == "none":
            sigma = np.zeros(3)
        else:
            sw = 0.1 * TURBULENCE_W20_KNOTS[self.turbulence] * KNOT
            su = sw / base**0.4
            sigma = np.array([su, su, sw])
        if self.length_scale is not None:
            length = np.asarray(self.length_scale, float)
        else:
            lu = h / base**1.2 * FOOT
            length = np.array([lu, lu, h * FOOT])
        return sigma, length


TURBULENCE_W20_KNOTS = {"light": 15.0, "moderate": 30.0, "severe": 45.0}


@dataclasses.dataclass(frozen=True)
class SensorNoise:
    """What the controller observes: true value + bias + white Gaussian noise, `latency`
    whole control steps old."""

    position_std: float = 0.0
    """m"""
    velocity_std: float = 0.0
    """m/s"""
    attitude_std: float = 0.0
    """rad, on each ZYX Euler angle"""
    rate_std: float = 0.0
    """rad/s, on each body rate (Euler rates follow from the noisy angles and rates)"""
    position_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """m, world frame"""
    attitude_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """rad, roll, pitch, yaw"""
    latency_steps: int = 0
    """whole control steps"""

    def __post_init__(self):
        stds = (self.position_std, self.velocity_std, self.attitude_std, self.rate_std)
        if any(s < 0 for s in stds):
            raise ConfigError(f"sensor noise standard deviations must be >= 0, got {stds}")
        if self.latency_steps < 0 or int(self.latency_steps) != self.latency_steps:
            raise ConfigError(
                f"sensor latency_steps must be a whole number >= 0, got {self.latency_steps}"
            )


@dataclasses.dataclass(frozen=True)
class InitialState:
    """Random initial state: uniform +-position m per axis, +-attitude_deg roll and
    pitch, twice that yaw (the task's random_init)."""

    position: float = 0.1
    attitude_deg: float = 5.0


EFFECTS: dict[str, type] = {
    "payload": Payload,
    "inertia_scale": InertiaScale,
    "rotor_fault": RotorFault,
    "motor_lag": MotorLag,
    "battery_sag": BatterySag,
    "wind": Wind,
    "sensor_noise": SensorNoise,
    "initial_state": InitialState,
}
_EFFECT_NAMES = {cls: name for name, cls in EFFECTS.items()}
PLANT_EFFECTS = (Payload, InertiaScale, RotorFault, MotorLag, BatterySag, Wind)


def effect_to_dict(effect) -> dict[str, Any]:
    return {"type": _EFFECT_NAMES[type(effect)], **dataclasses.asdict(effect)}


def effect_from_dict(data: dict[str, Any]):
    data = dict(data)
    kind = data.pop("type", None)
    if kind not in EFFECTS:
        raise ConfigError(
            f"unknown scenario effect type {kind!r}; choose from: {', '.join(EFFECTS)}"
        )
    cls = EFFECTS[kind]
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(
            f"effect '{kind}' takes no field {', '.join(unknown)}; fields: {', '.join(fields)}"
        )
    for key, value in data.items():
        if isinstance(value, list):
            data[key] = tuple(value)
    try:
        return cls(**data)
    except TypeError as exc:
        raise ConfigError(f"bad effect '{kind}': {exc}") from None


# ------------------------------------------------------------------------------------
# Scenarios
@dataclasses.dataclass(frozen=True)
class Scenario:
    """A named set of effects. `realize(rng)` gives the concrete scenario of an episode
    (itself, for a fixed scenario)."""

    name: str = "nominal"
    effects: tuple = ()

    def __post_init__(self):
        for e in self.effects:
            if type(e) not in _EFFECT_NAMES:
                raise ConfigError(f"not a scenario effect: {e!r}")

    def realize(self, rng: np.random.Generator) -> Scenario:
        return self

    def compose(self, other: Scenario) -> Scenario:
        if isinstance(other, RandomizedScenario):
            raise ConfigError("the randomized scenario does not compose with others")
        return Scenario(f"{self.name}+{other.name}", self.effects + other.effects)

    def of_type(self, cls) -> list:
        return [e for e in self.effects if isinstance(e, cls)]

    @property
    def events(self) -> list[tuple[float, str]]:
        """(time s, what) of every mid-episode change: payload pick-up/drop, rotor fault."""
        out = []
        for e in self.effects:
            if isinstance(e, Payload) and e.at > 0:
                out.append((e.at, "payload_drop" if e.drop else "payload_pickup"))
            elif isinstance(e, RotorFault) and e.at > 0:
                out.append((e.at, "rotor_fault"))
        return sorted(out)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "effects": [effect_to_dict(e) for e in self.effects]}


#: The training distribution's ranges (uniform between the bounds). Each stops short of
#: the evaluation presets, which are held out: payload 60 % (trained up to 40 %), rotor at
#: 60 % (trained down to 75 %), inertia x 2 (up to x 1.5), 3 m/s wind with moderate
#: turbulence (up to 2.5 m/s, light), 50 ms motor lag (up to 35 ms), 0.3 %/s battery sag
#: (up to 0.2 %/s), the full `sensor_noise` with its 1-step latency (up to half the noise,
#: no latency). Onsets fall in [5, 35] s, inside a 40 s training episode.
RANDOMIZED_RANGES: dict[str, tuple[float, float]] = {
    "payload_mass_fraction": (0.05, 0.4),
    "onset_s": (5.0, 35.0),
    "inertia_factor": (0.7, 1.5),
    "rotor_efficiency": (0.75, 1.0),
    "motor_time_constant_s": (0.01, 0.035),
    "battery_rate_per_s": (0.0, 0.002),
    "wind_speed_m_s": (0.5, 2.5),
    "sensor_noise_scale": (0.0, 0.5),
}
#: Turbulence levels drawn for the wind (moderate, the `wind_dryden` preset's, is held out).
RANDOMIZED_TURBULENCE = ("none", "light")


@dataclasses.dataclass(frozen=True)
class RandomizedScenario(Scenario):
    """A distribution over every effect, for training: each episode includes each effect
    with probability `p`, its parameters drawn uniformly from `RANDOMIZED_RANGES`, which
    hold the evaluation presets' values out (docs/scenarios.md)."""

    name: str = "randomized"
    p: float = 0.5

    def realize(self, rng: np.random.Generator) -> Scenario:
        effects: list = []
        r = RANDOMIZED_RANGES

        def u(key: str) -> float:
            return float(rng.uniform(*r[key]))

        if rng.random() < self.p:
            at = 0.0 if rng.random() < 0.5 else u("onset_s")
            effects.append(Payload(mass_fraction=u("payload_mass_fraction"), at=at))
        if rng.random() < self.p:
            effects.append(InertiaScale(factor=u("inertia_factor")))
        if rng.random() < self.p:
            rotor = int(rng.integers(1, 5))
            effects.append(
                RotorFault(rotors=(rotor,), efficiency=u("rotor_efficiency"), at=u("onset_s"))
            )
        if rng.random() < self.p:
            effects.append(MotorLag(time_constant=u("motor_time_constant_s")))
        if rng.random() < self.p:
            effects.append(BatterySag(rate=u("battery_rate_per_s"), floor=0.7))
        if rng.random() < self.p:
            speed, heading = u("wind_speed_m_s"), float(rng.uniform(0.0, 2.0 * math.pi))
            level = RANDOMIZED_TURBULENCE[int(rng.integers(0, len(RANDOMIZED_TURBULENCE)))]
            effects.append(
                Wind(
                    mean=(speed * math.cos(heading), speed * math.sin(heading), 0.0),
                    turbulence=level,
                )
            )
        if rng.random() < self.p:
            s = u("sensor_noise_scale")
            effects.append(
                SensorNoise(
                    position_std=0.01 * s,
                    velocity_std=0.02 * s,
                    attitude_std=0.003 * s,
                    rate_std=0.02 * s,
                )
            )
        effects.append(InitialState())
        return Scenario(self.name, tuple(effects))

    def compose(self, other: Scenario) -> Scenario:
        raise ConfigError("the randomized scenario does not compose with others")

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "randomized": True, "p": self.p}


#: Named presets (documented in docs/scenarios.md).
PRESETS: dict[str, Scenario] = {
    "nominal": Scenario("nominal"),
    "payload_30": Scenario("payload_30", (Payload(0.3),)),
    "payload_60": Scenario("payload_60", (Payload(0.6),)),
    "payload_60_step": Scenario("payload_60_step", (Payload(0.6, at=30.0),)),
    "payload_drop_30": Scenario("payload_drop_30", (Payload(0.3, at=30.0, drop=True),)),
    "rotor_loss_60": Scenario("rotor_loss_60", (RotorFault((1,), 0.6, at=30.0),)),
    "inertia_200": Scenario("inertia_200", (InertiaScale(2.0),)),
    "wind_dryden": Scenario("wind_dryden", (Wind((3.0, 0.0, 0.0), turbulence="moderate"),)),
    "sensor_noise": Scenario(
        "sensor_noise",
        (
            SensorNoise(
                position_std=0.01,
                velocity_std=0.02,
                attitude_std=0.003,
                rate_std=0.02,
                latency_steps=1,
            ),
        ),
    ),
    "motor_lag": Scenario("motor_lag", (MotorLag(0.05),)),
    "battery_sag": Scenario("battery_sag", (BatterySag(0.003, 0.7),)),
    "randomized": RandomizedScenario(),
    # The validation set (docs/scenarios.md): values between the training ranges and the
    # held-out test presets, events at 8 s (inside a 20 s validation flight).
    "val_payload_50_step": Scenario("val_payload_50_step", (Payload(0.5, at=8.0),)),
    "val_rotor_70": Scenario("val_rotor_70", (RotorFault((3,), 0.7, at=8.0),)),
    "val_inertia_170": Scenario("val_inertia_170", (InertiaScale(1.7),)),
    "val_wind_2": Scenario("val_wind_2", (Wind((0.0, -2.75, 0.0), turbulence="light"),)),
    "val_lag_sag": Scenario("val_lag_sag", (MotorLag(0.04), BatterySag(0.0025, 0.7))),
}


def _neural_fly_winds() -> dict[str, Scenario]:
    """Neural-Fly's wind conditions (O'Connell et al., Science Robotics 2022, Table 1):
    steady 4.2, 8.5, 12.1 m/s and 8.5 + 2.4 sin(t) m/s, along world x; and the same
    conditions scaled to the same fractions of this vehicle's largest sustainable steady
    wind, `NEURAL_FLY_SCALE` (docs/baselines.md)."""
    out = {}
    for tag, scale in (("wind", 1.0), ("scaled", NEURAL_FLY_SCALE)):
        for name, (mean, amplitude) in NEURAL_FLY_CONDITIONS.items():
            effect = Wind((scale * mean, 0.0, 0.0), oscillation=(scale * amplitude, 0.0, 0.0))
            out[f"nf_{tag}_{name}"] = Scenario(f"nf_{tag}_{name}", (effect,))
    return out


#: Neural-Fly's conditions: name -> (steady wind, sinusoid amplitude), m/s.
NEURAL_FLY_CONDITIONS = {
    "4p2": (4.2, 0.0),
    "8p5": (8.5, 0.0),
    "12p1": (12.1, 0.0),
    "8p5_sin": (8.5, 2.4),
}
#: The largest steady horizontal wind the reference vehicle (0.65 kg) can hold still in
#: with the default drag (k = 0.03 N s^2/m^2) and the controllers' 25 deg tilt limit:
#: k w^2 = m g tan(25 deg), w = 9.955 m/s; over Neural-Fly's largest (12.1 m/s) it
#: scales their winds by 0.8227 (docs/baselines.md).
LARGEST_SUSTAINABLE_WIND = math.sqrt(0.65 * 9.81 * math.tan(math.radians(25.0)) / 0.03)
NEURAL_FLY_SCALE = LARGEST_SUSTAINABLE_WIND / 12.1
NEURAL_FLY_PRESETS = _neural_fly_winds()
PRESETS.update(NEURAL_FLY_PRESETS)

#: The three scenario sets, kept apart (`check_disjoint`): training draws from
#: TRAINING_PRESETS, checkpoint selection and the plateau rule fly VALIDATION_PRESETS,
#: reports fly the held-out test presets (EVALUATION_PRESETS), which nothing selects on.
TRAINING_PRESETS = ("randomized",)
VALIDATION_PRESETS = (
    "val_payload_50_step",
    "val_rotor_70",
    "val_inertia_170",
    "val_wind_2",
    "val_lag_sag",
)
#: What `--scenarios all` means: every preset but the training and validation sets and
#: the Neural-Fly winds (a study of their own, on the figure_eight_nf task).
EVALUATION_PRESETS = tuple(
    n
    for n in PRESETS
    if n not in TRAINING_PRESETS and n not in VALIDATION_PRESETS and n not in NEURAL_FLY_PRESETS
)


def _set_keys(spec: str) -> set[str]:
    """What identifies a scenario for `check_disjoint`: its preset names (the parts of a
    '+' composition, a file's scenario name) and its effects as JSON."""
    keys = {f"name:{p}" for p in str(spec).split("+")} if not str(spec).endswith(".json") else set()
    scenario = get_scenario(spec)
    keys.add(f"name:{scenario.name}")
    if not isinstance(scenario, RandomizedScenario):
        effects = [effect_to_dict(e) for e in scenario.effects]
        if effects:
            keys.add("effects:" + json.dumps(effects, sort_keys=True))
    return keys


def check_disjoint(training: Sequence[str], validation: Sequence[str], test: Sequence[str]) -> None:
    """`ConfigError` (one line) when a scenario is in two of the three sets: the same
    preset (also as part of a '+' composition) or the same effects under another name."""
    sets = {"training": training, "validation": validation, "test": test}
    keys = {name: {s: _set_keys(s) for s in specs} for name, specs in sets.items()}
    names = list(sets)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            for sa, ka in keys[a].items():
                for sb, kb in keys[b].items():
                    if ka & kb:
                        raise ConfigError(
                            f"scenario sets overlap: {a} scenario '{sa}' and {b} scenario "
                            f"'{sb}' overlap (a preset or its effects in both); the training, validation and test sets "
                            "must be kept apart"
                        )


def scenario_names() -> tuple[str, ...]:
    return tuple(PRESETS)


def scenario_from_dict(data: dict[str, Any]) -> Scenario:
    if not isinstance(data, dict):
        raise ConfigError("a scenario must be a JSON object with 'name' and 'effects'")
    if data.get("randomized"):
        return RandomizedScenario(name=data.get("name", "randomized"), p=float(data.get("p", 0.5)))
    effects = data.get("effects", [])
    if not isinstance(effects, list):
        raise ConfigError("scenario 'effects' must be a list")
    return Scenario(str(data.get("name", "custom")), tuple(effect_from_dict(e) for e in effects))


def get_scenario(spec: str | Scenario | None) -> Scenario:
    """A scenario from a preset name, names joined by '+', a JSON file, or itself."""
    if spec is None:
        return PRESETS["nominal"]
    if isinstance(spec, Scenario):
        return spec
    spec = str(spec)
    if spec.endswith(".json"):
        return scenario_from_dict(read_json_file(spec, "scenario file"))
    parts = spec.split("+")
    unknown = [p for p in parts if p not in PRESETS]
    if unknown:
        raise ConfigError(
            f"unknown scenario '{unknown[0]}'; choose from: {', '.join(PRESETS)}, "
            "names joined by '+', or a .json file"
        )
    scenario = PRESETS[parts[0]]
    for p in parts[1:]:
        scenario = scenario.compose(PRESETS[p])
    return scenario


# ------------------------------------------------------------------------------------
# Mass properties
@dataclasses.dataclass(frozen=True, eq=False)
class MassProperties:
    """The vehicle body's mass properties: mass kg, principal moments kg m^2, centre of
    mass (body frame, m) and principal axes (quaternion w, x, y, z, body frame)."""

    mass: float
    inertia: np.ndarray
    com: np.ndarray
    axes: np.ndarray

    def key(self) -> tuple:
        return (self.mass, *self.inertia.tolist(), *self.com.tolist(), *self.axes.tolist())


def mass_properties(
    params: QuadrotorParams, payloads: list[Payload], inertia_scale: float
) -> MassProperties:
    """Combined mass properties of the (inertia-scaled) vehicle and its payloads.

    Inertia about the combined centre of mass c by the parallel-axis theorem:
    J = sum_k [J_k + m_k (|r_k|^2 I - r_k r_k^T)], r_k = c_k - c; then its principal axes.
    """
    m0 = params.mass
    # The vehicle's own inertia tensor at its own centre of mass (body frame; the
    # reference vehicle's: diagonal, at the origin).
    j0 = np.asarray(params.inertia_tensor, float) * inertia_scale
    parts = [(m0, j0, np.asarray(params.com, float))]
    for p in payloads:
        frac = p.mass_fraction if p.inertia_fraction is None else p.inertia_fraction
        parts.append(
            (
                p.mass_fraction * m0,
                np.diag(np.asarray(params.inertia, float) * frac),
                np.asarray(p.com_offset, float),
            )
        )
    mass = sum(m for m, _, _ in parts)
    com = sum(m * c for m, _, c in parts) / mass
    tensor = np.zeros((3, 3))
    for m, j, c in parts:
        r = c - com
        tensor += j + m * (r @ r * np.eye(3) - np.outer(r, r))
    if np.allclose(tensor, np.diag(np.diag(tensor)), rtol=0, atol=1e-15 * np.trace(tensor)):
        moments, axes = np.diag(tensor).copy(), np.array([1.0, 0.0, 0.0, 0.0])
    else:
        import mujoco

        moments, vectors = np.linalg.eigh(tensor)
        if np.linalg.det(vectors) < 0:
            vectors[:, 0] = -vectors[:, 0]
        axes = np.empty(4)
        mujoco.mju_mat2Quat(axes, vectors.reshape(-1))
    return MassProperties(float(mass), moments, com, axes)


# ------------------------------------------------------------------------------------
# Dryden turbulence
class DrydenGust:
    """Dryden turbulence (u, v, w), exact discretisation at step h (Van Loan).

    Continuous filters (MIL-F-8785C), T = L / V, driven by white noise of two-sided
    intensity pi (the spec's unit one-sided spectrum), so that each output has variance
    sigma^2:
        H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + T_u s)
        H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) T_v s) / (1 + T_v s)^2
        H_w(s) likewise with L_w, sigma_w.
    """

    def __init__(self, sigma: np.ndarray, length: np.ndarray, airspeed: float, h: float, rng):
        self.rng = rng
        self.sigma = np.asarray(sigma, float)
        self.filters = []  # (Phi, chol(Qd), C) per component
        for i in range(3):
            a, b, c = dryden_state_space(
                self.sigma[i], float(length[i]), airspeed, first_order=i == 0
            )
            phi, qd = van_loan(a, b, math.pi, h)
            self.filters.append((phi, _safe_cholesky(qd), c))
        self.reset()

    def reset(self) -> None:
        """Start from the filters' stationary distribution."""
        self.states = []
        for phi, chol, _ in self.filters:
            n = phi.shape[0]
            p = stationary_covariance(phi, chol @ chol.T)
            self.states.append(_safe_cholesky(p) @ self.rng.standard_normal(n))

    def step(self) -> np.ndarray:
        """Advance one step; the gust (u, v, w), m/s."""
        out = np.empty(3)
        for i, (phi, chol, c) in enumerate(self.filters):
            x = phi @ self.states[i] + chol @ self.rng.standard_normal(phi.shape[0])
            self.states[i] = x
            out[i] = c @ x
        return out


def dryden_state_space(sigma: float, length: float, airspeed: float, *, first_order: bool):
    """(A, B, C) of the Dryden filter for one component (B for unit-intensity input)."""
    t = length / airspeed
    if first_order:
        k = sigma * math.sqrt(2.0 * length / (math.pi * airspeed))
        return np.array([[-1.0 / t]]), np.array([[1.0]]), np.array([k / t])
    k = sigma * math.sqrt(length / (math.pi * airspeed))
    # K (1 + sqrt3 T s) / (T s + 1)^2 in controllable canonical form.
    a = np.array([[0.0, 1.0], [-1.0 / t**2, -2.0 / t]])
    b = np.array([[0.0], [1.0]])
    c = np.array([k / t**2, k * math.sqrt(3.0) / t])
    return a, b, c


def van_loan(a: np.ndarray, b: np.ndarray, intensity: float, h: float):
    """Exact discretisation of x' = A x + B w, E[w(t) w(s)] = intensity delta(t - s):
    (Phi = e^{Ah}, Qd = int_0^h e^{At} B q B^T e^{A^T t} dt)."""
    from scipy.linalg import expm

    n = a.shape[0]
    m = np.zeros((2 * n, 2 * n))
    m[:n, :n] = -a
    m[:n, n:] = intensity * b @ b.T
    m[n:, n:] = a.T
    e = expm(m * h)
    phi = e[n:, n:].T
    return phi, phi @ e[:n, n:]


def stationary_covariance(phi: np.ndarray, qd: np.ndarray) -> np.ndarray:
    from scipy.linalg import solve_discrete_lyapunov

    return solve_discrete_lyapunov(phi, qd)


def _safe_cholesky(m: np.ndarray) -> np.ndarray:
    m = 0.5 * (m + m.T)
    w, v = np.linalg.eigh(m)
    return v @ np.diag(np.sqrt(np.clip(w, 0.0, None)))


# ------------------------------------------------------------------------------------
# Runtimes
class PlantRuntime:
    """The plant effects of one episode, stepped by the physics once per physics step.

    The physics calls `start(physics)` after its reset, then before every physics step
    `inputs(physics, command)` -> (rotor thrusts N (4,), world force N (3,) or None).
    """

    def __init__(self, scenario: Scenario, params: QuadrotorParams, rng: np.random.Generator):
        self.scenario = scenario
        self.params = params
        self.payloads = scenario.of_type(Payload)
        self.faults = scenario.of_type(RotorFault)
        self.inertia_scale = math.prod(e.factor for e in scenario.of_type(InertiaScale))
        lags = scenario.of_type(MotorLag)
        self.lag = lags[-1].time_constant if lags else None
        sags = scenario.of_type(BatterySag)
        self.sag = sags[-1] if sags else None
        winds = scenario.of_type(Wind)
        self.wind = winds[-1] if winds else None
        h = params.timestep
        self._lag_gain = 1.0 - math.exp(-h / self.lag) if self.lag else 1.0
        self.gust = None
        if self.wind is not None and self.wind.turbulent:
            sigma, length = self.wind.scales()
            mean = np.asarray(self.wind.mean, float)
            speed = math.hypot(mean[0], mean[1])
            self._gust_axes = np.array(
                [
                    [mean[0] / speed, mean[1] / speed, 0.0],
                    [-mean[1] / speed, mean[0] / speed, 0.0],
                    [0.0, 0.0, 1.0],
                ]
            )  # rows: u, v, w directions in the world frame
            self.gust = DrydenGust(sigma, length, speed, h, rng)
        # Mass-property and fault changes, in time order.
        self.change_times = sorted({e.at for e in self.payloads + self.faults if e.at > 0})
        self.reset()

    @property
    def per_step(self) -> bool:
        """Whether anything changes within a control period (lag, sag, wind)."""
        return self.lag is not None or self.sag is not None or self.wind is not None

    def reset(self) -> None:
        self._thrust: np.ndarray | None = None
        self._next_change = 0
        self.mass = self._mass_at(0.0)
        self.efficiency = self._efficiency_at(0.0)
        if self.gust is not None:
            self.gust.reset()

    def _mass_at(self, t: float) -> MassProperties:
        active = [p for p in self.payloads if (p.at <= t) != p.drop]
        return mass_properties(self.params, active, self.inertia_scale)

    def _efficiency_at(self, t: float) -> np.ndarray:
        eff = np.ones(self.params.n_rotors)
        for f in self.faults:
            if f.at <= t:
                for r in f.rotors:
                    eff[r - 1] = min(eff[r - 1], f.efficiency)
        return eff

    def start(self, physics) -> None:
        self.reset()
        physics.set_mass_properties(self.mass)

    def static_until(self, t: float, t_end: float) -> bool:
        """Whether nothing changes in [t, t_end): the step may run as one block."""
        if self.per_step:
            return False
        n = self._next_change
        return n >= len(self.change_times) or self.change_times[n] >= t_end - 1e-9

    def inputs(self, physics, command: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        t = physics.time()
        while (
            self._next_change < len(self.change_times)
            and self.change_times[self._next_change] <= t + 1e-9
        ):
            t_change = self.change_times[self._next_change]
            self._next_change += 1
            mass = self._mass_at(t_change)
            if mass.key() != self.mass.key():
                self.mass = mass
                physics.set_mass_properties(mass)
            self.efficiency = self._efficiency_at(t_change)
        p = self.params
        f = np.clip(command, p.thrust_min, p.thrust_max)
        if self.lag is not None:
            if self._thrust is None:
                self._thrust = f.copy()
            else:
                self._thrust += self._lag_gain * (f - self._thrust)
            f = self._thrust
        scale = self.efficiency
        if self.sag is not None:
            scale = scale * max(1.0 - self.sag.rate * t, self.sag.floor)
        thrusts = f * scale
        force = None
        if self.wind is not None:
            wind = np.asarray(self.wind.mean, float)
            if any(self.wind.oscillation):
                w = self.wind.oscillation_frequency
                wind = wind + np.asarray(self.wind.oscillation, float) * math.sin(w * t)
            if self.gust is not None:
                wind = wind + self.gust.step() @ self._gust_axes
            rel = physics.vehicle_velocity() - wind
            force = -self.wind.drag_coefficient * math.sqrt(rel @ rel) * rel
        return thrusts, force


class SensorRuntime:
    """Corrupts the measured state for one episode (bias, noise, latency in control steps)."""

    def __init__(self, sensor: SensorNoise, rng: np.random.Generator):
        self.sensor = sensor
        self.rng = rng
        self.history: collections.deque = collections.deque(maxlen=sensor.latency_steps + 1)

    def measure(self, position, velocity, euler, body_rates):
        """Measured (position, velocity, euler, euler_rates, body_rates) for the true state."""
        s, rng = self.sensor, self.rng
        pos = position + np.asarray(s.position_bias) + s.position_std * rng.standard_normal(3)
        vel = velocity + s.velocity_std * rng.standard_normal(3)
        eul = euler + np.asarray(s.attitude_bias) + s.attitude_std * rng.standard_normal(3)
        rates = body_rates + s.rate_std * rng.standard_normal(3)
        sample = (pos, vel, eul, euler_rates_from_body_rates(eul, rates), rates)
        if not self.history:
            self.history.extend([sample] * (s.latency_steps + 1))
        else:
            self.history.append(sample)
        return self.history[0]
