"""The scenario effects and the `Scenario` that holds them: frozen dataclasses with their
units (`Payload`, `InertiaScale`, `RotorFault`, `MotorLag`, `BatterySag`, `Wind`,
`SensorNoise`, `InitialState`), their JSON form (`effect_to_dict`, `effect_from_dict`), and
a `Scenario`, a name and a tuple of effects that compose (docs/scenarios.md)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from mjpid.errors import ConfigError

KNOT = 0.514444  # m/s
FOOT = 0.3048  # m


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
        from mjpid.tasks.scenarios.randomized import RandomizedScenario  # its subclass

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
