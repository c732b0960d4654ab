"""The randomized scenario, the training distribution: each episode draws every effect with
probability `p`, its parameters uniformly from `RANDOMIZED_RANGES`, which stop short of the
held-out evaluation presets (docs/scenarios.md)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from mjpid.errors import ConfigError
from mjpid.tasks.scenarios.effects import (
    BatterySag,
    InertiaScale,
    InitialState,
    MotorLag,
    Payload,
    RotorFault,
    Scenario,
    SensorNoise,
    Wind,
)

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
