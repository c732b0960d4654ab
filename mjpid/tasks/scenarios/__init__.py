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

The package, one idea a module; the names below are its public API:
- `effects`: the effects (frozen dataclasses) and `Scenario`, their JSON form;
- `randomized`: `RandomizedScenario`, the training distribution, and its ranges;
- `presets`: the named scenarios and the training, validation and evaluation sets;
- `load`: a spec (preset, '+' composition, JSON file) to a `Scenario`; `check_disjoint`;
- `dryden`: Dryden turbulence as a discrete filter;
- `runtime`: `PlantRuntime` and `SensorRuntime`, the effects at work in an episode.
"""

from __future__ import annotations

from mjpid.tasks.scenarios.dryden import (
    DrydenGust,
    dryden_state_space,
    stationary_covariance,
    van_loan,
)
from mjpid.tasks.scenarios.effects import (
    EFFECTS,
    FOOT,
    KNOT,
    PLANT_EFFECTS,
    TURBULENCE_W20_KNOTS,
    BatterySag,
    InertiaScale,
    InitialState,
    MotorLag,
    Payload,
    RotorFault,
    Scenario,
    SensorNoise,
    Wind,
    effect_from_dict,
    effect_to_dict,
)
from mjpid.tasks.scenarios.load import check_disjoint, get_scenario, scenario_from_dict
from mjpid.tasks.scenarios.presets import (
    EVALUATION_PRESETS,
    LARGEST_SUSTAINABLE_WIND,
    NEURAL_FLY_CONDITIONS,
    NEURAL_FLY_PRESETS,
    NEURAL_FLY_SCALE,
    PRESETS,
    TRAINING_PRESETS,
    VALIDATION_PRESETS,
    scenario_names,
)
from mjpid.tasks.scenarios.randomized import (
    RANDOMIZED_RANGES,
    RANDOMIZED_TURBULENCE,
    RandomizedScenario,
)
from mjpid.tasks.scenarios.runtime import (
    MassProperties,
    PlantRuntime,
    SensorRuntime,
    mass_properties,
)

__all__ = [
    "EFFECTS",
    "EVALUATION_PRESETS",
    "FOOT",
    "KNOT",
    "LARGEST_SUSTAINABLE_WIND",
    "NEURAL_FLY_CONDITIONS",
    "NEURAL_FLY_PRESETS",
    "NEURAL_FLY_SCALE",
    "PLANT_EFFECTS",
    "PRESETS",
    "RANDOMIZED_RANGES",
    "RANDOMIZED_TURBULENCE",
    "TRAINING_PRESETS",
    "TURBULENCE_W20_KNOTS",
    "VALIDATION_PRESETS",
    "BatterySag",
    "DrydenGust",
    "InertiaScale",
    "InitialState",
    "MassProperties",
    "MotorLag",
    "Payload",
    "PlantRuntime",
    "RandomizedScenario",
    "RotorFault",
    "Scenario",
    "SensorNoise",
    "SensorRuntime",
    "Wind",
    "check_disjoint",
    "dryden_state_space",
    "effect_from_dict",
    "effect_to_dict",
    "get_scenario",
    "mass_properties",
    "scenario_from_dict",
    "scenario_names",
    "stationary_covariance",
    "van_loan",
]
