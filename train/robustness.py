"""Adaptation that pays? Train the learned variants on the randomized scenarios, fly them
with the baselines over the held-out scenarios on MuJoCo and on Eq. 1, and report.

    python train/robustness.py --out runs/robustness                  # the study (below)
    python train/robustness.py --out runs/robustness --skip-missing   # without the
        controllers or variants this checkout cannot build yet (listed in the report)
    python train/robustness.py --quick --out /tmp/r                   # a smoke test, ~2 min
    python train/robustness.py --out runs/robustness --engine ray [--address ADDR]
        # the training runs and the matrix episodes as Ray tasks (docs/ray.md)
    python train/robustness.py --out runs/xy --variants return_xy,return_xy_ff \
        --baselines pid,pid_dob4 --backends mujoco --no-online        # a part of the plan

Everything it trains and flies is data, `train/configs/robustness.json` (`--config`):

- variants: named agent-field overrides of `train/configs/<algo>.json` (objective, gain
  bounds, tuner inputs, feed-forward); each is trained with every algorithm (A3C with 2
  workers, A2C with 1 agent) and seed, on `train.scenario` (randomized: the evaluation
  values held out, docs/scenarios.md), `train.episodes` episodes of
  `train.episode_seconds` s;
- baselines: `make_controller` specs (static `pid`, `pid_dob`, best fixed gains files);
- oracles: scenario -> schedule file, flown on that scenario only (beside `pid`);
- the held-out scenarios, the backends (each says whether online learning flies there),
  the evaluation episode length and seeds.

Stages: (i) train every variant x algorithm x seed into OUT/runs/<algo>_<variant>_s<seed>;
(ii) `run_matrices` (mjpid matrix) of baselines + every checkpoint frozen (and `online:`
where the backend says so) over the scenarios, per backend into OUT/matrix/<backend>/,
and each oracle into OUT/matrix/<backend>/oracle_<scenario>/; (iii) OUT/report.md and
OUT/summary.json: the robustness matrix (mean +- std of the headline cost over training
seeds x evaluation seeds, relative to static pid, crash counts), peak deviation and
recovery after the events, the gain traces (OUT/gain_traces.png), the training cost and
the paper's three claims checked (how each is measured is written beside it).

Resumable, one writer: the study holds OUT/.lock while it runs (a second study into OUT
is refused) and records its plan in OUT/plan.json. Run again on OUT with the same plan,
it skips the training runs that finished, resumes the unfinished ones from their
checkpoints, flies only the matrix episodes OUT/matrix/.../episodes.jsonl lacks, and
writes the report; a folder whose plan differs is refused, naming the first differing
field. Results files are written atomically.

Run time on the 2-core reference machine: see docs/robustness.md; the
report states this run's own stage times. `--quick` shrinks every knob (1 seed, 2
episodes of 3 s, two scenarios, 35 s evaluations) for tests.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import sys
import time
from pathlib import Path

from mjpid.apps.matrix_write import CRASH_MARK
from mjpid.errors import ConfigError, MjpidError

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DEFAULT_CONFIG = HERE / "configs" / "robustness.json"
PLAN_KEYS = {
    "about", "task", "algos", "seeds", "train", "variants", "baselines", "oracles",
    "scenarios", "backends", "eval_seconds", "eval_seeds",
}  # fmt: skip
#: --quick: every knob small, for a test of the whole pipeline.
QUICK = {
    "seeds": 1,
    "train": {"episodes": 2, "episode_seconds": 3.0},
    "scenarios": ["nominal", "payload_60_step"],
    "eval_seconds": 35.0,
    "eval_seeds": 1,
}
REFERENCE = "pid"  # the relative cost is against the static PID
#: OUT/plan.json's marker: this study wrote the folder.
PLAN_FORMAT = "mjpid-robustness-plan"


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--out",
        type=Path,
        required=True,
        help="output folder: new, empty, or this study's own (then it resumes)",
    )
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="the study's JSON plan")
    p.add_argument("--seeds", type=int, help="training seeds 0..N-1 (default: the plan's)")
    p.add_argument("--episodes", type=int, help="training episodes per run (default: the plan's)")
    p.add_argument("--quick", action="store_true", help="a tiny run of every stage (tests)")
    p.add_argument(
        "--variants", type=_names, help="train only these variants of the plan (comma-separated)"
    )
    p.add_argument(
        "--baselines",
        type=_names,
        help="fly only these baselines of the plan, as the plan spells them (comma-separated; "
        f"'{REFERENCE}' must be among them)",
    )
    p.add_argument(
        "--backends", type=_names, help="only these backends of the plan (comma-separated)"
    )
    p.add_argument(
        "--no-online", action="store_true", help="fly the checkpoints frozen only, on every backend"
    )
    p.add_argument(
        "--skip-missing",
        action="store_true",
        help="leave out controllers and variants this checkout cannot build (else: refuse)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="matrix processes (default: the machine's cores, %(default)s)",
    )
    p.add_argument(
        "--engine",
        choices=["mp", "ray"],
        default="mp",
        help="the training runs one after another and the matrix in processes (mp), or both "
        "as Ray tasks (ray; needs mjpid[ray]) (default: %(default)s)",
    )
    p.add_argument("--address", help="Ray cluster to join (with --engine ray; default: local)")
    return p.parse_args(argv)


def _names(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",")]
    if not all(names):
        raise argparse.ArgumentTypeError(f"a comma-separated list of names, got '{text}'")
    return names


# ------------------------------------------------------------------------------------
# The plan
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
) -> dict:
    """The study's plan from its JSON file, with --quick / --seeds / --episodes applied
    and narrowed to the chosen variants, baselines and backends (None: all of the plan's;
    online False: no backend flies `online:`); `ConfigError` (one line) for a malformed
    one or a name the plan does not have."""
    from mjpid.files import read_json_file

    plan = read_json_file(path, "robustness plan")
    if not isinstance(plan, dict):
        raise ConfigError(f"{path}: the plan must be a JSON object")
    unknown = sorted(set(plan) - PLAN_KEYS)
    if unknown:
        raise ConfigError(f"{path}: unknown key(s) {', '.join(unknown)}")
    missing = sorted(PLAN_KEYS - {"about"} - set(plan))
    if missing:
        raise ConfigError(f"{path}: missing key(s) {', '.join(missing)}")
    plan = copy.deepcopy(plan)
    if quick:
        for key, value in QUICK.items():
            plan[key] = {**plan[key], **value} if isinstance(value, dict) else value
        plan["oracles"] = {s: c for s, c in plan["oracles"].items() if s in plan["scenarios"]}
    if seeds is not None:
        plan["seeds"] = seeds
    if episodes is not None:
        plan["train"] = {**plan["train"], "episodes": episodes}
    for key, chosen in (("variants", variants), ("baselines", baselines), ("backends", backends)):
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
        raise ConfigError("variants must be a non-empty object: name -> agent fields")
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


def train_config(plan: dict, variant: str, algo: str, seed: int):
    """The TrainConfig of one run: train/configs/<algo>.json, the variant's agent fields,
    the plan's training scenario, episodes and length, the seed."""
    from mjpid.files import read_json_file
    from mjpid.learning.config import TrainConfig

    base = read_json_file(HERE / "configs" / f"{algo}.json", "config file")
    agent = {**base.get("agent", {}), **plan["variants"][variant]}
    data = {**base, **plan["train"], "task": plan["task"], "seed": seed, "agent": agent}
    return TrainConfig.from_dict(data)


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


# ------------------------------------------------------------------------------------
# Stages
def train_all(plan: dict, out: Path, engine: str = "mp") -> list[dict]:
    """Stage (i): every variant x algorithm x seed (in turn, or as Ray tasks); their run
    folders and training cost."""
    from mjpid.learning.train import RunJob, train_runs
    from mjpid.tasks.quadrotor import DEFAULT_CONTROL_TIMESTEP
    from mjpid.viz.report import load_run

    planned = [
        (variant, algo, seed)
        for variant in plan["variants"]
        for algo in plan["algos"]
        for seed in range(plan["seeds"])
    ]
    jobs = []
    for variant, algo, seed in planned:
        config = train_config(plan, variant, algo, seed)
        folder = out / "runs" / run_name(algo, variant, seed)
        jobs.append(
            RunJob(
                config,
                folder,
                resume=run_status(folder, config) == "unfinished",
                command=f"train/robustness.py ({run_name(algo, variant, seed)})",
            )
        )
    finished = [k for k, job in enumerate(jobs) if run_status(job.folder, job.config) == "finished"]
    runs: list[dict | None] = [None] * len(jobs)

    def done(k: int, figures: dict) -> None:
        variant, algo, seed = planned[k]
        job = jobs[k]
        last = load_run(job.folder).metrics[-1]
        runs[k] = {
            "name": run_name(algo, variant, seed),
            "variant": variant,
            "algo": algo,
            "seed": seed,
            "workers": job.config.workers,
            "path": str(job.folder),
            "episodes": int(last["episode"]),
            "env_steps": round(last["charts/sim_seconds_total"] / DEFAULT_CONTROL_TIMESTEP),
            "train_wall_s": float(last["charts/elapsed_s"]),
            "session_wall_s": figures["session_wall_s"],
        }  # fmt: skip
        how = "trained earlier" if k in finished else f"{figures['session_wall_s']:.0f} s"
        print(
            f"  {runs[k]['name']}: {runs[k]['episodes']} episodes, {runs[k]['env_steps']} "
            f"steps, {how}",
            flush=True,
        )

    for k in finished:
        done(k, {"session_wall_s": 0.0})
    todo = [k for k in range(len(jobs)) if k not in finished]
    if todo:
        train_runs([jobs[k] for k in todo], engine=engine, on_done=lambda i, f: done(todo[i], f))
    return runs


def run_status(folder: Path, config) -> str:
    """ "finished", "unfinished" or "new": `RunFolder.status`."""
    from mjpid.learning.run_folder import RunFolder

    return RunFolder(folder).status(config)


def learned_specs(runs: list[dict], online: bool) -> list[str]:
    """Each run's checkpoint to fly: its best-on-validation DIR/best.pt when it validated
    (docs/convergence.md), else its last one (the folder)."""
    specs = [str(Path(r["path"]) / "best.pt") if (Path(r["path"]) / "best.pt").exists() else r["path"]
             for r in runs]  # fmt: skip
    return specs + ([f"online:{r['path']}" for r in runs] if online else [])


def matrix_all(
    plan: dict, runs: list[dict], out: Path, workers: int, engine: str = "mp"
) -> dict[str, dict]:
    """Stage (ii): per backend the main matrix and one per oracle; backend -> loaded
    matrix.json data ("main", and "oracles": scenario -> data)."""
    from mjpid.apps.matrix import run_matrices

    common = {
        "tasks": [plan["task"]],
        "seeds": plan["eval_seeds"],
        "seconds": plan["eval_seconds"],
        "workers": workers,
        "progress": True,
        "engine": engine,
    }
    data: dict[str, dict] = {}
    for backend, options in plan["backends"].items():
        folder = out / "matrix" / backend
        controllers = plan["baselines"] + learned_specs(runs, bool(options.get("online")))
        print(f"  {backend}: {len(controllers)} controllers x {len(plan['scenarios'])} scenarios")
        run_matrices(
            controllers=controllers, scenarios=plan["scenarios"], out=folder,
            backends=[backend], **common,
        )  # fmt: skip
        data[backend] = {"main": _read(folder / "matrix.json"), "oracles": {}}
        for scenario, spec in plan["oracles"].items():
            sub = folder / f"oracle_{_slug(scenario)}"
            run_matrices(
                controllers=[REFERENCE, spec], scenarios=[scenario], out=sub,
                backends=[backend], **common,
            )  # fmt: skip
            data[backend]["oracles"][scenario] = _read(sub / "matrix.json")
    return data


def _slug(scenario: str) -> str:
    """A folder name for a scenario: a preset's name, a JSON file's stem."""
    return Path(scenario).stem if scenario.endswith(".json") else scenario


def _read(path: Path) -> dict:
    return json.loads(path.read_text())


# ------------------------------------------------------------------------------------
# The report
def groups_of(plan: dict, runs: list[dict]) -> dict[str, list[str]]:
    """Report column -> the matrix labels it averages: each baseline alone, each learned
    variant x algorithm (frozen, and online) over its training seeds."""
    from mjpid.apps.matrix_plan import controller_label

    groups = {controller_label(c): [controller_label(c)] for c in plan["baselines"]}
    for variant in plan["variants"]:
        for algo in plan["algos"]:
            members = [r for r in runs if r["variant"] == variant and r["algo"] == algo]
            frozen = [controller_label(r["path"]) for r in members]
            groups[f"{algo.upper()} {variant}"] = frozen
            groups[f"{algo.upper()} {variant} (online)"] = [f"{n} (online)" for n in frozen]
    return groups


def aggregate(cells: list[dict], members: list[str], scenario: str) -> dict | None:
    """Mean +- std over the member labels' cells of one scenario (each cell: the mean over
    its evaluation seeds): cost, crashes, event peak and recovery; None if none flew."""
    from mjpid.viz.report import mean_std

    mine = [c for c in cells if c["scenario"] == scenario and c["label"] in members]
    if not mine:
        return None
    cost = mean_std([c["cost_mean_m"] for c in mine])
    out = {
        "cost_mean_m": cost[0],
        "cost_std_m": cost[1],
        "terminated": sum(c["terminated"] for c in mine),
        "runs": sum(c["runs"] for c in mine),
        "members": len(mine),
    }
    flown = [c for c in mine if "event_peak_mean_m" in c]  # cells with a finished run
    if flown:
        out["event_peak_m"] = mean_std([c["event_peak_mean_m"] for c in flown])
        rec = [c["event_recovery_mean_s"] for c in flown]
        rec = [v for v in rec if v is not None]
        out["event_recovery_s"] = mean_std(rec) if rec else (math.nan, math.nan)
        out["event_unrecovered"] = sum(c["event_unrecovered"] for c in flown)
    return out


def robustness_tables(plan: dict, runs: list[dict], data: dict) -> tuple[dict, str]:
    """Per backend: group x scenario aggregates (oracles on their own scenario) and the
    markdown of the cost matrix and of the event metrics."""
    from mjpid.apps.matrix_plan import controller_label
    from mjpid.viz.report import fmt

    groups = groups_of(plan, runs)
    oracle_labels = {s: controller_label(c) for s, c in plan["oracles"].items()}
    result: dict[str, dict] = {}
    lines = []
    for backend, d in data.items():
        cells = d["main"]["cells"]
        table: dict[str, dict] = {}
        for name, members in groups.items():
            table[name] = {s: aggregate(cells, members, s) for s in plan["scenarios"]}
        if oracle_labels:
            table["oracle"] = {
                s: aggregate(d["oracles"][s]["cells"], [oracle_labels[s]], s)
                if s in d["oracles"]
                else None
                for s in plan["scenarios"]
            }
        table = {g: row for g, row in table.items() if any(row.values())}
        result[backend] = table
        lines += _cost_markdown(table, plan["scenarios"], backend, fmt)
        lines += _event_markdown(table, plan["scenarios"], backend)
    return result, "\n".join(lines)


def _cost_markdown(table, scenarios, backend, fmt) -> list[str]:
    ref = table[REFERENCE]
    lines = [
        f"**{backend}**: headline cost (m), mean ± std over training seeds (× static pid's; "
        f"{CRASH_MARK} n/N: n of N runs crashed (ended early), each such run scored as its "
        "matrix row's worst finished cost, which the cell then says)",
        "",
        "| controller | " + " | ".join(scenarios) + " | mean × over held-out |",
        "|---|" + "---|" * (len(scenarios) + 1),
    ]
    for name, row in table.items():
        parts, ratios = [], []
        for s in scenarios:
            a = row[s]
            if a is None:
                parts.append("–")
                continue
            text = fmt(a["cost_mean_m"], a["cost_std_m"])
            base = ref[s]["cost_mean_m"] if ref[s] else math.nan
            if name != REFERENCE and base > 0:
                text += f" ({a['cost_mean_m'] / base:.2f}×)"
                if s != "nominal":
                    ratios.append(a["cost_mean_m"] / base)
            if a["terminated"]:
                text += f" **{CRASH_MARK} {a['terminated']}/{a['runs']} crashed** (scored at the row's worst)"
            parts.append(text)
        mean_ratio = f"{sum(ratios) / len(ratios):.2f}×" if ratios else "–"
        lines.append(f"| {name} | " + " | ".join(parts) + f" | {mean_ratio} |")
    return [*lines, ""]


def _event_markdown(table, scenarios, backend) -> list[str]:
    events = [s for s in scenarios if table[REFERENCE][s] and "event_peak_m" in table[REFERENCE][s]]
    if not events:
        return []
    lines = [
        f"**{backend}**: after the events, peak 3-D deviation (m) / time back within 5 cm "
        "(s), mean over training seeds (× static pid's)",
        "",
        "| controller | " + " | ".join(events) + " |",
        "|---|" + "---|" * len(events),
    ]
    for name, row in table.items():
        parts = []
        for s in events:
            a, ref = row[s], table[REFERENCE][s]
            if a is None or "event_peak_m" not in a:
                parts.append("–" if a is None else f"**{CRASH_MARK} all crashed**")
                continue
            peak, rec = a["event_peak_m"][0], a["event_recovery_s"][0]
            text = f"{peak:.3f} / " + ("–" if math.isnan(rec) else f"{rec:.2f}")
            if name != REFERENCE:
                text += f" ({_ratio(peak, ref['event_peak_m'][0])} / "
                text += f"{_ratio(rec, ref['event_recovery_s'][0])})"
            if a["event_unrecovered"]:
                text += f" ({a['event_unrecovered']} not back)"
            if a["terminated"]:
                text += f" **{CRASH_MARK} {a['terminated']}/{a['runs']} crashed**"
            parts.append(text)
        lines.append(f"| {name} | " + " | ".join(parts) + " |")
    return [*lines, ""]


def _ratio(value: float, base: float) -> str:
    ok = math.isfinite(value) and math.isfinite(base) and base > 0
    return f"{value / base:.2f}×" if ok else "–"


def training_table(plan: dict, runs: list[dict]) -> str:
    lines = [
        "| variant | algorithm | runs | episodes (each) | env steps (mean) | wall s (mean ± std) |",
        "|---|---|---|---|---|---|",
    ]
    from mjpid.viz.report import fmt, mean_std

    for variant in plan["variants"]:
        for algo in plan["algos"]:
            rs = [r for r in runs if r["variant"] == variant and r["algo"] == algo]
            wall = mean_std([r["train_wall_s"] for r in rs])
            steps = round(mean_std([r["env_steps"] for r in rs])[0])  # crashes end episodes early
            lines.append(
                f"| {variant} | {algo.upper()} ({rs[0]['workers']} worker(s)) | {len(rs)} | "
                f"{rs[0]['episodes']} | {steps:,} | {fmt(*wall, digits=1)} |"
            )
    return "\n".join(lines)


def paper_claims(plan: dict, runs: list[dict], data: dict, table: dict) -> tuple[list, str]:
    """The paper's three claims, A3C against A2C per variant (frozen weights, MuJoCo):
    faster convergence (wall time and updates to a loss level both reach), more
    oscillatory (max waypoint overshoot and max tilt on the nominal square), more accurate
    (mean headline cost over the scenarios)."""
    from mjpid.apps.matrix_plan import controller_label
    from mjpid.viz.report import load_run, loss_level, mean_std, time_to_level

    if not {"a3c", "a2c"} <= set(plan["algos"]):
        return [], "(needs both A3C and A2C)"
    backend = "mujoco" if "mujoco" in data else next(iter(data))
    matrix_runs = data[backend]["main"]["runs"]
    claims = []
    for variant in plan["variants"]:
        loaded = {
            algo: [load_run(r["path"]) for r in runs if r["variant"] == variant and r["algo"] == algo]
            for algo in ("a3c", "a2c")
        }  # fmt: skip
        level = loss_level(loaded["a3c"] + loaded["a2c"])
        entry = {"variant": variant, "loss_level": level}
        for algo, members in loaded.items():
            reach = [time_to_level(r, level) for r in members]
            labels = {controller_label(str(r.path)) for r in members}
            nominal = [
                m for m in matrix_runs if m["label"] in labels and m["scenario"] == "nominal"
            ]
            row = table[backend][f"{algo.upper()} {variant}"]
            entry[algo] = {
                "wall_s_to_level": mean_std([x["wall_s"] for x in reach]),
                "updates_to_level": mean_std([x["updates"] for x in reach]),
                "overshoot_pct": mean_std([m["max_overshoot_pct"] for m in nominal]),
                "max_tilt_deg": mean_std([m["max_tilt_deg"] for m in nominal]),
                "cost_m": mean_std([a["cost_mean_m"] for a in row.values() if a]),
            }
        a3c, a2c = entry["a3c"], entry["a2c"]
        entry["faster"] = a3c["wall_s_to_level"][0] < a2c["wall_s_to_level"][0]
        entry["more_oscillatory"] = a3c["overshoot_pct"][0] > a2c["overshoot_pct"][0]
        entry["more_accurate"] = a3c["cost_m"][0] < a2c["cost_m"][0]
        claims.append(entry)
    lines = [
        f"Measured per variant, A3C (2 workers) against A2C (1 agent), frozen weights on "
        f"{backend}: **faster** = less wall time to the loss level both reach (1.2 × the "
        "worst final episode loss of the variant's runs; updates to it beside); **more "
        "oscillatory** = larger maximum waypoint overshoot on the nominal square (max tilt "
        "beside); **more accurate** = lower headline cost, mean over the scenarios.",
        "",
        "| variant | wall s to level A3C / A2C | updates A3C / A2C | faster? | overshoot % "
        "A3C / A2C | max tilt ° A3C / A2C | more oscillatory? | cost m A3C / A2C | "
        "more accurate? |",
        "|---|---|---|---|---|---|---|---|---|",
    ]

    def pair(e, key, digits):
        return " / ".join(_num(e[a][key][0], digits) for a in ("a3c", "a2c"))

    for e in claims:
        lines.append(
            f"| {e['variant']} | {pair(e, 'wall_s_to_level', 1)} | {pair(e, 'updates_to_level', 0)} "
            f"| {_yes(e['faster'])} | {pair(e, 'overshoot_pct', 1)} | {pair(e, 'max_tilt_deg', 1)} "
            f"| {_yes(e['more_oscillatory'])} | {pair(e, 'cost_m', 4)} | {_yes(e['more_accurate'])} |"
        )  # fmt: skip
    return claims, "\n".join(lines)


def _num(value, digits: int) -> str:
    return "–" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _yes(flag: bool) -> str:
    return "yes" if flag else "no"


def gain_figure(plan: dict, runs: list[dict], data: dict, out: Path) -> Path | None:
    """Gain multipliers and feed-forward around the events (MuJoCo): the baselines, and
    each variant's first A3C seed (first algorithm's), frozen and online."""
    from mjpid.apps.matrix_plan import controller_label
    from mjpid.apps.matrix_write import gain_trace_panels
    from mjpid.viz.plots import plot_gain_traces

    backend = "mujoco" if "mujoco" in data else next(iter(data))
    main = data[backend]["main"]
    labels = [controller_label(c) for c in plan["baselines"]]
    for variant in plan["variants"]:
        first = next(r for r in runs if r["variant"] == variant)
        labels += [controller_label(first["path"]), f"{controller_label(first['path'])} (online)"]
    labels = [x for x in labels if x in main["labels"]]
    panels = gain_trace_panels(main["runs"], labels, plan["task"])
    if not panels:
        return None
    path = out / "gain_traces.png"
    plot_gain_traces(panels, path, title=f"{plan['task']}, {backend}, evaluation seed 0")
    return path


# ------------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    from mjpid.learning.train import Interrupted

    try:
        return _main(args, "python train/robustness.py " + " ".join(argv))
    except MjpidError as exc:
        print(f"train/robustness.py: error: {exc}", file=sys.stderr)
        return 2
    except Interrupted as exc:  # the run in training saved its checkpoint
        print(f"train/robustness.py: {exc}; run the same command to resume", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("train/robustness.py: interrupted; run the same command to resume", file=sys.stderr)
        return 130


def _main(args, command: str) -> int:
    from mjpid.learning.ray_engine import check_engine, session

    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    check_engine(args.engine, args.address)
    with session(args.engine, args.address):
        return _study(args, command)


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


def claim_folder(out: Path, plan: dict, missing: dict) -> bool:
    """Record the plan in OUT/plan.json, or check it against the one there; whether the
    study resumes. `ConfigError` (one line) for a folder holding other files or another
    plan (naming its first differing field). Called holding OUT's lock."""
    from mjpid.files import LOCK_NAME, PROBE_PREFIX, read_json_file, to_jsonable, write_json

    record = to_jsonable({"format": PLAN_FORMAT, "plan": plan, "missing": missing})
    path = out / "plan.json"
    if path.exists():
        saved = read_json_file(path, "study plan")
        if not isinstance(saved, dict) or saved.get("format") != PLAN_FORMAT:
            raise ConfigError(f"{path} was not written by train/robustness.py; give another --out")
        found = first_difference(saved.get("plan"), record["plan"]) or first_difference(
            saved.get("missing"), record["missing"], "missing."
        )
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
    write_json(path, record)
    return False


def _study(args, command: str) -> int:
    from mjpid.files import check_output_dir, one_writer

    plan = load_plan(
        args.config,
        quick=args.quick,
        seeds=args.seeds,
        episodes=args.episodes,
        variants=args.variants,
        baselines=args.baselines,
        backends=args.backends,
        online=not args.no_online,
    )
    missing = check_buildable(plan)
    if missing and not args.skip_missing:
        what = "; ".join(f"{k}: {v}" for k, v in missing.items())
        raise ConfigError(f"cannot build {what} (--skip-missing leaves them out)")
    plan = drop_missing(plan, missing)
    out = check_output_dir(args.out, "--out")
    with one_writer(out, "train/robustness.py"):
        resumed = claim_folder(out, plan, missing)
        if resumed:
            print(f"resuming the study in {out}", flush=True)
        return _stages(args, command, plan, missing, out)


def _stages(args, command: str, plan: dict, missing: dict, out: Path) -> int:
    from mjpid.files import write_json, write_text

    times = {"load_start": os.getloadavg()[0]}
    t0 = time.perf_counter()

    n = len(plan["variants"]) * len(plan["algos"]) * plan["seeds"]
    print(f"(i) training {n} runs", flush=True)
    runs = train_all(plan, out, args.engine)
    times["train_s"] = time.perf_counter() - t0

    print("(ii) the matrix", flush=True)
    t1 = time.perf_counter()
    data = matrix_all(plan, runs, out, args.workers, args.engine)
    times["matrix_s"] = time.perf_counter() - t1

    print("(iii) the report", flush=True)
    t2 = time.perf_counter()
    table, matrix_md = robustness_tables(plan, runs, data)
    claims, claims_md = paper_claims(plan, runs, data, table)
    figure = gain_figure(plan, runs, data, out)
    times["report_s"] = time.perf_counter() - t2
    times["total_s"] = time.perf_counter() - t0
    summary = {
        "command": command.strip(),
        "plan": plan,
        "missing": missing,
        "runs": runs,
        "matrix": table,
        "claims": claims,
        "times_s": times,
    }
    write_json(out / "summary.json", summary)
    text = format_report(plan, runs, missing, matrix_md, claims_md, figure, times, command)
    write_text(out / "report.md", text)
    print(text)
    print(f"wrote {out / 'report.md'}, {out / 'summary.json'}")
    return 0


def format_report(plan, runs, missing, matrix_md, claims_md, figure, times, command) -> str:
    lines = [
        "# Robustness: does the adaptation pay?",
        "",
        f"`{command.strip()}`: {times['total_s'] / 60:.1f} min (training "
        f"{times['train_s'] / 60:.1f}, matrix {times['matrix_s'] / 60:.1f}, report "
        f"{times['report_s']:.0f} s) on {os.cpu_count()} CPU(s), load average "
        f"{times['load_start']:.1f} at the start, {os.getloadavg()[0]:.1f} at the end "
        "(other jobs on the machine stretch these times).",
        "",
        f"Trained on `{plan['train']['scenario']}` ({plan['train']['episodes']} episodes of "
        f"{plan['train']['episode_seconds']:g} s of the {plan['task']} per run, "
        f"{plan['seeds']} seed(s)); evaluated on {', '.join(plan['scenarios'])} "
        f"({plan['eval_seconds']:g} s, {plan['eval_seeds']} evaluation seed(s) from random "
        "initial states), frozen weights and online learning (`online:`) as the backends say: "
        + ", ".join(f"{b} {'frozen + online' if o.get('online') else 'frozen'}" for b, o in plan["backends"].items())
        + ". Oracle schedules fly only the scenario they know.",
        "",
    ]  # fmt: skip
    if missing:
        lines += ["Left out (not buildable in this checkout):", ""]
        lines += [f"- `{k}`: {v}" for k, v in missing.items()]
        lines.append("")
    lines += ["## Robustness matrix", "", matrix_md, ""]
    if figure is not None:
        lines += ["## Gains around the events", "", f"![gain traces]({figure.name})", ""]
    lines += ["## Training cost", "", training_table(plan, runs), ""]
    lines += ["## The paper's claims", "", claims_md, ""]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
