"""From a scenario spec to a `Scenario`: a preset name, presets joined by '+', a JSON file or
its dict (`get_scenario`, `scenario_from_dict`); and whether the training, validation and
test sets name the same scenario twice (`check_disjoint`)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

from mjpid.errors import ConfigError
from mjpid.files import read_json_file
from mjpid.tasks.scenarios.effects import Scenario, effect_from_dict, effect_to_dict
from mjpid.tasks.scenarios.presets import PRESETS
from mjpid.tasks.scenarios.randomized import RandomizedScenario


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
