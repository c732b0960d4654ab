"""The named scenarios (`PRESETS`, with Neural-Fly's winds) and the three sets they fall in:
training, validation and the held-out evaluation presets (docs/scenarios.md)."""

from __future__ import annotations

import math

from mjpid.tasks.scenarios.effects import (
    BatterySag,
    InertiaScale,
    MotorLag,
    Payload,
    RotorFault,
    Scenario,
    SensorNoise,
    Wind,
)
from mjpid.tasks.scenarios.randomized import RandomizedScenario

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


def scenario_names() -> tuple[str, ...]:
    return tuple(PRESETS)
