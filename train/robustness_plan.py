"""The robustness study's plan (train/robustness.py): read from `train/configs/robustness.json`
and the command line's overrides, checked (keys, disjoint scenario sets, what this checkout
can build), turned into each run's `TrainConfig`, and recorded in (or checked against) the
output folder's plan.json, which makes the study resumable."""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path

from mjpid.errors import ConfigError, MjpidError

HERE = Path(__file__).resolve().parent


ROOT = HERE.parent


DEFAULT_CONFIG = HERE / "configs" / "robustness.json"


PLAN_KEYS = {
    "about", "task", "algos", "seeds", "train", "variants", "baselines", "oracles",
    "scenarios", "backends", "eval_seconds", "eval_seeds", "test_curve_seconds",
}  # fmt: skip
#: Keys a plan may leave out: test_curve_seconds (fly every validation's weights on the
#: held-out scenarios for that long: the test curves, train/robustness_curves.py).
OPTIONAL_KEYS = {"about", "test_curve_seconds"}


#: --quick: every knob small, for a test of the whole pipeline.
QUICK = {
    "seeds": 1,
    "train": {"episodes": 2, "episode_seconds": 3.0},
    "scenarios": ["nominal", "payload_60_step"],
    "eval_seconds": 35.0,
    "eval_seeds": 1,
}
#: --quick on a plan that validates: a short validation at every episode's end.
QUICK_VALIDATION = {"validate_every": 1, "validation_seconds": 3.5}


REFERENCE = "pid"  # the relative cost is against the static PID


#: OUT/plan.json's marker: this study wrote the folder.
PLAN_FORMAT = "mjpid-robustness-plan"


def load_plan(
    path: Path,
    *,
    quick: bool,
    seeds: int | None,
    episodes: int | None,
    variants: list[str] | None = None,
    baselines: list[str] | None = None,
    backends: list[str] | None = None,
    online: bool = True,
    algos: list[str] | None = None,
) -> dict:
    """The study's plan from its JSON file, with --quick / --seeds / --episodes applied
    and narrowed to the chosen variants, algorithms, baselines and backends (None: all of the plan's;
    online False: no backend flies `online:`); `ConfigError` (one line) for a malformed
    one or a name the plan does not have."""
    from mjpid.files import read_json_file

    plan = read_json_file(path, "robustness plan")
    if not isinstance(plan, dict):
        raise ConfigError(f"{path}: the plan must be a JSON object")
    unknown = sorted(set(plan) - PLAN_KEYS)
    if unknown:
        raise ConfigError(f"{path}: unknown key(s) {', '.join(unknown)}")
    missing = sorted(PLAN_KEYS - OPTIONAL_KEYS - set(plan))
    if missing:
        raise ConfigError(f"{path}: missing key(s) {', '.join(missing)}")
    plan = copy.deepcopy(plan)
    if quick:
        for key, value in QUICK.items():
            plan[key] = {**plan[key], **value} if isinstance(value, dict) else value
        plan["oracles"] = {s: c for s, c in plan["oracles"].items() if s in plan["scenarios"]}
        if plan["train"].get("validate_every"):  # validate (and keep best.pt) at every episode
            plan["train"] = {**plan["train"], **QUICK_VALIDATION}
            if plan.get("test_curve_seconds"):
                plan["test_curve_seconds"] = QUICK_VALIDATION["validation_seconds"]
    if seeds is not None:
        plan["seeds"] = seeds
    if episodes is not None:
        plan["train"] = {**plan["train"], "episodes": episodes}
    chosen_lists = (
        ("variants", variants),
        ("algos", algos),
        ("baselines", baselines),
        ("backends", backends),
    )
    for key, chosen in chosen_lists:
        if chosen is None or not isinstance(plan[key], dict | list):
            continue
        unknown = [n for n in chosen if n not in plan[key]]
        if unknown:
            have = ", ".join(plan[key])
            raise ConfigError(f"--{key}: not in the plan: {', '.join(unknown)} (it has: {have})")
        if isinstance(plan[key], dict):
            plan[key] = {n: v for n, v in plan[key].items() if n in chosen}
        else:
            plan[key] = [n for n in plan[key] if n in chosen]
    if not online and isinstance(plan["backends"], dict):
        plan["backends"] = {
            b: {**o, "online": False} if isinstance(o, dict) else o
            for b, o in plan["backends"].items()
        }
    # Files named in the plan are relative to the repository root, wherever it runs from.
    plan["baselines"] = [_rooted(c) for c in plan["baselines"]]
    plan["oracles"] = {s: _rooted(c) for s, c in plan["oracles"].items()}
    for key in ("seeds", "eval_seeds"):
        if not isinstance(plan[key], int) or plan[key] < 1:
            raise ConfigError(f"{key} must be a whole number >= 1, got {plan[key]!r}")
    if not isinstance(plan["variants"], dict) or not plan["variants"]:
        raise ConfigError("variants must be a non-empty object: name -> agent (or run) fields")
    if not isinstance(plan["backends"], dict) or not plan["backends"]:
        raise ConfigError("backends must be a non-empty object: backend -> {online: bool}")
    if REFERENCE not in plan["baselines"]:
        raise ConfigError(f"baselines must include '{REFERENCE}', the reference of the costs")
    for s in plan["oracles"]:
        if s not in plan["scenarios"]:
            raise ConfigError(f"oracle scenario '{s}' is not among the scenarios")
    check_scenario_sets(plan)
    return plan


def check_scenario_sets(plan: dict) -> None:
    """The training scenario, the validation set its runs select on (the train section's
    `validation_scenarios`, default the `val_*` presets) and the held-out scenarios must
    not overlap (docs/scenarios.md); `ConfigError` (one line) if they do."""
    from mjpid.learning.config import VALIDATION_SET
    from mjpid.tasks.scenarios import check_disjoint

    train = plan["train"]
    validation = train.get("validation_scenarios", VALIDATION_SET)
    check_disjoint([train.get("scenario", "nominal")], validation, plan["scenarios"])


def _rooted(spec: str) -> str:
    """`spec` with a relative file (plain, or after a `kind:` prefix) made absolute against
    the repository root when it is there."""
    prefix, _, path = spec.rpartition(":")
    if path and not Path(path).is_absolute() and (ROOT / path).exists():
        return f"{prefix}:{ROOT / path}" if prefix else str(ROOT / path)
    return spec


def portable(spec: str) -> str:
    """`_rooted` undone: a file under the repository root named relative to it again, so
    what a study records (plan.json, summary.json) holds for any checkout."""
    prefix, _, path = spec.rpartition(":")
    if path and Path(path).is_absolute() and Path(path).is_relative_to(ROOT):
        rel = Path(path).relative_to(ROOT).as_posix()
        return f"{prefix}:{rel}" if prefix else rel
    return spec


def portable_plan(plan):
    """The plan with its controller files `portable` (the form plan.json and summary.json
    keep); anything but a plan's dict as it is."""
    if not isinstance(plan, dict):
        return plan
    out = dict(plan)
    if isinstance(plan.get("baselines"), list):
        out["baselines"] = [portable(c) if isinstance(c, str) else c for c in plan["baselines"]]
    if isinstance(plan.get("oracles"), dict):
        out["oracles"] = {
            s: portable(c) if isinstance(c, str) else c for s, c in plan["oracles"].items()
        }
    return out


def train_config(plan: dict, variant: str, algo: str, seed: int):
    """The TrainConfig of one run: train/configs/<algo>.json, the plan's training section
    (scenario, episodes, length, validation), the variant's fields (agent fields, or the
    run's own such as the validation guard's), the seed."""
    from mjpid.files import read_json_file
    from mjpid.learning.config import AgentConfig, TrainConfig

    base = read_json_file(HERE / "configs" / f"{algo}.json", "config file")
    fields = plan["variants"][variant]
    own = {f.name for f in dataclasses.fields(TrainConfig)} - {
        f.name for f in dataclasses.fields(AgentConfig)
    }
    top = {k: v for k, v in fields.items() if k in own}
    agent = {**base.get("agent", {}), **{k: v for k, v in fields.items() if k not in own}}
    data = {**base, **plan["train"], **top, "task": plan["task"], "seed": seed, "agent": agent}
    return TrainConfig.from_dict(data)


def learned_specs(runs: list[dict], online: bool) -> list[str]:
    """Each run's checkpoint to fly: its best-on-validation DIR/best.pt when it validated
    (docs/convergence.md), else its last one (the folder)."""
    specs = [str(Path(r["path"]) / "best.pt") if (Path(r["path"]) / "best.pt").exists() else r["path"]
             for r in runs]  # fmt: skip
    return specs + ([f"online:{r['path']}" for r in runs] if online else [])


def frozen_label(run: dict) -> str:
    """The matrix label of a run's frozen flight (of the checkpoint `learned_specs` flies)."""
    from mjpid.apps.matrix_plan import controller_label

    return controller_label(learned_specs([run], False)[0])


def check_buildable(plan: dict) -> dict[str, str]:
    """What this checkout cannot build: 'variant NAME' / controller spec -> why."""
    from mjpid.apps.controllers import make_controller
    from mjpid.paths import DEFAULT_SCENE
    from mjpid.sim.vehicle import load_model
    from mjpid.tasks.quadrotor import DEFAULT_CONTROL_TIMESTEP

    missing = {}
    for variant in plan["variants"]:
        for algo in plan["algos"]:
            try:
                train_config(plan, variant, algo, 0)
            except ConfigError as exc:
                missing[f"variant {variant}"] = str(exc)
    params = load_model(DEFAULT_SCENE)[1]
    for spec in [*plan["baselines"], *plan["oracles"].values()]:
        try:
            make_controller(spec, params, DEFAULT_CONTROL_TIMESTEP)
        except MjpidError as exc:
            missing[spec] = str(exc)
    return missing


def drop_missing(plan: dict, missing: dict[str, str]) -> dict:
    plan = copy.deepcopy(plan)
    plan["variants"] = {v: a for v, a in plan["variants"].items() if f"variant {v}" not in missing}
    plan["baselines"] = [c for c in plan["baselines"] if c not in missing]
    plan["oracles"] = {s: c for s, c in plan["oracles"].items() if c not in missing}
    if not plan["variants"]:
        raise ConfigError("no variant of the plan can be trained in this checkout")
    return plan


def run_name(algo: str, variant: str, seed: int) -> str:
    return f"{algo}_{variant}_s{seed}"


def planned_runs(plan: dict) -> list[tuple[str, str, int]]:
    """Every (variant, algo, seed) of the plan, in the order the study trains them."""
    return [
        (variant, algo, seed)
        for variant in plan["variants"]
        for algo in plan["algos"]
        for seed in range(plan["seeds"])
    ]


def env_steps(line: dict) -> int:
    """The control steps a run had flown at a line of its metrics log."""
    from mjpid.tasks.quadrotor import DEFAULT_CONTROL_TIMESTEP

    return round(line["charts/sim_seconds_total"] / DEFAULT_CONTROL_TIMESTEP)


def saved_plan(out: Path) -> dict | None:
    """OUT/plan.json's record (format, plan, missing), or None when OUT has none;
    `ConfigError` (one line) for a file train/robustness.py did not write."""
    from mjpid.files import read_json_file

    path = out / "plan.json"
    if not path.exists():
        return None
    saved = read_json_file(path, "study plan")
    if not isinstance(saved, dict) or saved.get("format") != PLAN_FORMAT:
        raise ConfigError(f"{path} was not written by train/robustness.py; give another --out")
    return saved


def first_difference(a, b, where: str = "") -> tuple[str, object, object] | None:
    """The first field where two JSON values differ, as (dotted path, value in a, value in
    b; a missing field is None), or None when they are equal."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in [*a, *(k for k in b if k not in a)]:
            found = first_difference(a.get(key), b.get(key), f"{where}{key}.")
            if found:
                return found
        return None
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for n, (x, y) in enumerate(zip(a, b, strict=True)):
            found = first_difference(x, y, f"{where}{n}.")
            if found:
                return found
        return None
    return None if a == b else (where.rstrip("."), a, b)


def _short(value, width: int = 60) -> str:
    text = json.dumps(value)
    return text if len(text) <= width else text[: width - 3] + "..."


def _what_runs(plan):
    """A plan without its prose (`about`) and with its files `portable`: what the study
    runs, which a resumed folder must share; rewording the description, or a folder
    recorded with the checkout's absolute paths, does not strand a study."""
    plan = portable_plan(plan)
    return {k: v for k, v in plan.items() if k != "about"} if isinstance(plan, dict) else plan


def claim_folder(out: Path, plan: dict, missing: dict) -> bool:
    """Record the plan in OUT/plan.json, or check it against the one there; whether the
    study resumes. `ConfigError` (one line) for a folder holding other files or another
    plan (naming its first differing field; `about` is not compared, files are compared
    relative to the repository root). Called holding OUT's lock."""
    from mjpid.files import LOCK_NAME, PROBE_PREFIX, to_jsonable, write_json

    record = to_jsonable({"format": PLAN_FORMAT, "plan": portable_plan(plan), "missing": missing})
    saved = saved_plan(out)
    if saved is not None:
        found = first_difference(
            _what_runs(saved.get("plan")), _what_runs(record["plan"])
        ) or first_difference(saved.get("missing"), record["missing"], "missing.")
        if found is not None:
            field, there, now = found
            raise ConfigError(
                f"{out} holds a study with another plan: {field or 'the plan'} is "
                f"{_short(there)} there, {_short(now)} now; run it with the options "
                "it was started with, or give another --out"
            )
        return True
    others = [
        p.name for p in out.iterdir() if p.name != LOCK_NAME and not p.name.startswith(PROBE_PREFIX)
    ]
    if others:
        raise ConfigError(
            f"{out} is not empty and holds no study plan; remove it or give another --out"
        )
    write_json(out / "plan.json", record)
    return False
