"""Learning curves of a study whose runs validate (issue 23): validation and held-out test
cost against control steps and wall time, and what the converged runs reach.

- Validation: each run's `validation/mean_ratio` lines (metrics.jsonl): the mean over the
  validation scenarios of cost / static PID's, a flight that ended early counting as at
  least `CRASH_RATIO` (docs/convergence.md). Selection (best.pt) and the plateau rule use it.
- Test: every validation's frozen weights (RUN/validated/steps_N.pt) flown afterwards on
  the study's held-out scenarios for `test_curve_seconds` s (evaluation seed 0) beside the
  static PID, through `mjpid matrix` (OUT/matrix/<backend>/curves); each point is the mean
  over the held-out scenarios other than `nominal` of the same ratio. Nothing selects on
  it: it is how the selected weights would have done had another point been chosen.
- Wall time: the run's `charts/elapsed_s` (training and validation) at that validation.
- Held: with the validation guard (`guard_factor`), the weights the run went on from after
  each validation (`validation.held_steps`): its own, or the best before it where the
  guard sent the run back. Its validation and test are those of that snapshot; without
  the guard it is the validation itself. "Ends within 2 % of its best" asks it of the
  weights the run ends with: the held point of its last validation.

Across seeds a curve is the mean +- std of the seeds' k-th validations (at about k x
`validate_every` steps), up to the last one every seed reached.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from robustness_plan import REFERENCE, frozen_label
from robustness_report import comparable
from robustness_report import mean_ratio as held_mean

#: Folder (under OUT/matrix/<backend>) of the test flights along the runs.
CURVES = "curves"
#: A curve "ends on its best" when its last validation is within this fraction of its best:
#: the plateau rule's tolerance (with one seed the run-to-run noise is not measured).
END_TOLERANCE = 0.02


def snapshot_specs(runs: list[dict]) -> list[str]:
    """Every run's kept validation weights (paths), in run then step order."""
    from mjpid.learning.validation import snapshot_paths

    return [str(p) for r in runs for _, p in snapshot_paths(r["path"])]


def fly_test_curves(plan: dict, runs: list[dict], out: Path, workers: int, engine: str) -> dict:
    """Fly every validation snapshot on the held-out scenarios (first backend of the plan);
    backend -> the curves matrix.json data ({} when the plan asks for none)."""
    from mjpid.apps.matrix import run_matrices

    seconds = plan.get("test_curve_seconds")
    specs = snapshot_specs(runs)
    if not seconds or not specs:
        return {}
    backend = next(iter(plan["backends"]))
    folder = out / "matrix" / backend / CURVES
    print(f"  {backend} test curves: {len(specs)} snapshots x {len(plan['scenarios'])} scenarios")
    run_matrices(
        controllers=[REFERENCE, *specs], scenarios=plan["scenarios"], tasks=[plan["task"]],
        seeds=1, seconds=seconds, workers=workers, progress=True, engine=engine,
        out=folder, backends=[backend],
    )  # fmt: skip
    import json

    return {backend: json.loads((folder / "matrix.json").read_text())}


def validation_points(metrics: list[dict]) -> list[dict]:
    """(steps, wall_s, mean ratio, crashes, restored) of each validation line of a run's
    metrics log (`load_run(...).metrics`)."""
    return [
        {
            "steps": int(m["validation/steps"]),
            "wall_s": float(m["charts/elapsed_s"]),
            "validation": float(m["validation/mean_ratio"]),
            "crashes": int(m.get("validation/crashes", 0)),
            "restored": bool(m.get("validation/restored")),
        }
        for m in metrics
        if "validation/mean_ratio" in m
    ]


def _validation_points(path: str | Path) -> list[dict]:
    """`validation_points` of the run in folder `path`."""
    from mjpid.viz.report import load_run

    return validation_points(load_run(path).metrics)


def _test_ratios(curves: dict, scenarios: list[str]) -> dict[str, float]:
    """Snapshot label -> mean over the non-nominal scenarios of cost / pid's (crash: at
    least CRASH_RATIO), from the curves matrix rows (seed 0)."""
    from mjpid.learning.validation import ratio

    pid = {r["scenario"]: r["headline_cost_m"] for r in curves["runs"] if r["label"] == REFERENCE}
    per: dict[str, list[float]] = {}
    for r in curves["runs"]:
        if r["label"] == REFERENCE or r["scenario"] == "nominal" or r["scenario"] not in scenarios:
            continue
        cost = r["headline_cost_m"] if r["headline_cost_m"] is not None else math.inf
        per.setdefault(r["label"], []).append(ratio(cost, pid[r["scenario"]], r["terminated"]))
    return {label: float(np.mean(v)) for label, v in per.items()}


def run_curves(plan: dict, runs: list[dict], curves: dict) -> list[dict]:
    """Per run: its name, variant, algo, seed, stop reason, and its points (validation, and
    test where flown: `test` None otherwise)."""
    import json

    test = {}
    if curves:
        test = _test_ratios(next(iter(curves.values())), plan["scenarios"])
    result = []
    for r in runs:
        points = _validation_points(r["path"])
        for p in points:
            p["test"] = test.get(f"{r['name']} @{p['steps']}")
        add_held(points)
        stopped = Path(r["path"]) / "stopped.json"
        reason = json.loads(stopped.read_text())["reason"] if stopped.exists() else "unfinished"
        result.append({**{k: r[k] for k in ("name", "variant", "algo", "seed")},
                       "stop_reason": reason, "points": points})  # fmt: skip
    return result


def add_held(points: list[dict]) -> list[dict]:
    """Give each point (in step order) the steps, validation and test of the weights its
    run went on from ("held_steps", "held_validation", "held_test")."""
    from mjpid.learning.validation import held_steps

    by_steps = {p["steps"]: p for p in points}
    history = [(p["steps"], p["validation"], p.get("restored", False)) for p in points]
    for p, held in zip(points, held_steps(history), strict=True):
        p["held_steps"] = held
        p["held_validation"] = by_steps[held]["validation"]
        p["held_test"] = by_steps[held]["test"]
    return points


def _group(curves: list[dict], variant: str, algo: str) -> list[dict]:
    return [c for c in curves if c["variant"] == variant and c["algo"] == algo and c["points"]]


def mean_curve(members: list[dict], key: str, x: str = "steps") -> tuple[np.ndarray, ...]:
    """x, mean, std of `key` over the members' k-th validations, k = 1 .. the fewest any
    member has; x is the members' mean steps (or wall time, x = "wall_s") there. A run
    validates at the first episode end past each multiple of `validate_every`, so seeds
    reach the k-th validation at slightly different step counts (400,000 and 401,289)."""
    n = min(len(m["points"]) for m in members)
    ordered = [sorted(m["points"], key=lambda p: p["steps"])[:n] for m in members]
    values = np.array([[p[key] for p in pts] for pts in ordered], dtype=float)
    xs = np.array([[p[x] for p in pts] for pts in ordered], dtype=float).mean(axis=0)
    return xs, values.mean(axis=0), values.std(axis=0)


def curves_figure(plan: dict, curves: list[dict], path: Path) -> Path | None:
    """One row per variant: validation (solid) and test (dashed) mean ratio against control
    steps (left) and wall time (right), a line per algorithm, mean +- std over seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    variants = [v for v in plan["variants"] if any(_group(curves, v, a) for a in plan["algos"])]
    if not variants:
        return None
    fig, axes = plt.subplots(len(variants), 2, figsize=(11, 2.6 * len(variants)), squeeze=False)
    colours = {"a3c": "tab:red", "a2c": "tab:blue"}
    for row, variant in zip(axes, variants, strict=True):
        for algo in plan["algos"]:
            members = _group(curves, variant, algo)
            if not members:
                continue
            for ax, x in zip(row, ("steps", "wall_s"), strict=True):
                for key, style in (("validation", "-"), ("test", "--")):
                    if any(p[key] is None for m in members for p in m["points"]):
                        continue
                    xs, mean, std = mean_curve(members, key, x)
                    xs = xs / (1e6 if x == "steps" else 60.0)
                    ax.plot(xs, mean, style, color=colours.get(algo), marker=".",
                            label=f"{algo.upper()} {key} ({len(members)} seed(s))")  # fmt: skip
                    if len(members) > 1:
                        ax.fill_between(xs, mean - std, mean + std, color=colours.get(algo),
                                        alpha=0.15)  # fmt: skip
                    if any(p.get("restored") for m in members for p in m["points"]):
                        xs, mean, _ = mean_curve(members, f"held_{key}", x)
                        xs = xs / (1e6 if x == "steps" else 60.0)
                        ax.plot(xs, mean, style, color=colours.get(algo), lw=3, alpha=0.35,
                                label=f"{algo.upper()} {key}, weights held (guard)")  # fmt: skip
        for ax in row:
            ax.axhline(1.0, color="grey", lw=0.8)
            ax.set_yscale("log")
            ax.set_ylabel(f"{variant}\ncost / static PID's")
            ax.grid(True, which="both", alpha=0.3)
        row[0].legend(fontsize=7)
    axes[-1][0].set_xlabel("control steps (millions)")
    axes[-1][1].set_xlabel("wall time (min)")
    fig.suptitle("validation (—) and held-out test (--) cost along training, mean over scenarios")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def convergence_markdown(plan: dict, curves: list[dict]) -> str:
    """Per variant x algorithm: steps, why it stopped, best and last validation, the test
    mean at the best and at the last validation, whether it ends on its best, and the
    lowest test along each curve (what a perfect selection among its validated weights
    could have had: a bound, which nothing selects on)."""
    lines = [
        "| variant | algorithm | seeds | steps (mean) | stopped | best validation (at steps) "
        "| last validation | test at best | test at last | guard's returns "
        "| held at the end (validation / test) | ends within 2 % of its best "
        "| lowest test on the curve |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for variant in plan["variants"]:
        for algo in plan["algos"]:
            members = _group(curves, variant, algo)
            if not members:
                continue
            best = [min(m["points"], key=lambda p: p["validation"]) for m in members]
            last = [m["points"][-1] for m in members]

            def avg(points, key):
                vals = [p[key] for p in points]
                return "–" if any(v is None for v in vals) else f"{np.mean(vals):.3f}"

            held = [
                {"validation": p.get("held_validation", p["validation"]),
                 "test": p.get("held_test", p["test"])}
                for p in last
            ]  # fmt: skip
            ends = sum(
                hp["validation"] <= bp["validation"] * (1 + END_TOLERANCE)
                for hp, bp in zip(held, best, strict=True)
            )
            returns = sum(p.get("restored", False) for m in members for p in m["points"])
            reasons = sorted({m["stop_reason"].split(":")[0] for m in members})
            tested = [[p for p in m["points"] if p["test"] is not None] for m in members]
            lowest = [min(t, key=lambda p: p["test"]) for t in tested if t]
            at = ", ".join(f"{p['steps']:,}" for p in best)
            lines.append(
                f"| {variant} | {algo.upper()} | {len(members)} | "
                f"{np.mean([p['steps'] for p in last]):,.0f} | {', '.join(reasons)} | "
                f"{avg(best, 'validation')} ({at}) | {avg(last, 'validation')} | "
                f"{avg(best, 'test')} | {avg(last, 'test')} | {returns} | "
                f"{avg(held, 'validation')} / {avg(held, 'test')} | {ends} of {len(members)} | "
                f"{avg(lowest, 'test') if len(lowest) == len(members) else '–'} |"
            )
    return "\n".join(lines)


def validation_level_times(plan: dict, curves: list[dict]) -> str:
    """A3C's speed to a validation level, per variant: the wall time and steps at which each
    algorithm's validation first reaches the level both reach (the worse of the two
    algorithms' mean best, + 2 %)."""
    if not {"a3c", "a2c"} <= set(plan["algos"]):
        return "(needs both A3C and A2C)"
    lines = [
        "| variant | level (validation mean ratio) | A3C wall s / steps to it | "
        "A2C wall s / steps to it | faster |",
        "|---|---|---|---|---|",
    ]
    for variant in plan["variants"]:
        groups = {a: _group(curves, variant, a) for a in ("a3c", "a2c")}
        if not all(groups.values()):
            continue
        best = {
            a: np.mean([min(p["validation"] for p in m["points"]) for m in g])
            for a, g in groups.items()
        }
        level = max(best.values()) * (1 + END_TOLERANCE)
        reach = {}
        for a, g in groups.items():
            hits = [next((p for p in m["points"] if p["validation"] <= level), None) for m in g]
            hits = [h for h in hits if h is not None]
            reach[a] = (
                (np.mean([h["wall_s"] for h in hits]), np.mean([h["steps"] for h in hits]))
                if hits
                else (math.nan, math.nan)
            )
        faster = "A3C" if reach["a3c"][0] < reach["a2c"][0] else "A2C"
        lines.append(
            f"| {variant} | {level:.3f} | {reach['a3c'][0]:.0f} / {reach['a3c'][1]:,.0f} | "
            f"{reach['a2c'][0]:.0f} / {reach['a2c'][1]:,.0f} | {faster} |"
        )
    return "\n".join(lines)


def goals_markdown(plan: dict, runs: list[dict], table: dict, data: dict) -> str:
    """Issue 23's goals, measured on the main matrix (first backend): the best learned group
    by its mean ratio over the held-out scenarios (not nominal) against the best fixed
    gains and every non-learned baseline; its crashes where pid flies; its nominal cost
    against pid's; its worst waypoint overshoot on the nominal square."""
    from mjpid.apps.matrix_plan import controller_label

    backend = next(iter(table))
    t = table[backend]
    held = comparable(t, [s for s in plan["scenarios"] if s != "nominal"])

    def mean_ratio(name):
        m = held_mean(t.get(name, {}), held)
        return math.nan if m is None else m

    baselines = [controller_label(c) for c in plan["baselines"]]
    learned = [
        f"{a.upper()} {v}"
        for v in plan["variants"]
        for a in plan["algos"]
        if t.get(f"{a.upper()} {v}")
    ]
    if not learned:
        return "(no learned variant flew)"
    best = min(learned, key=mean_ratio)
    fixed = [b for b in baselines if b.startswith("best_fixed")]
    others = {b: mean_ratio(b) for b in baselines if b != REFERENCE}
    pid_crash = {s for s in plan["scenarios"] if t[REFERENCE][s] and t[REFERENCE][s]["terminated"]}
    crashes = sum(t[best][s]["terminated"] for s in plan["scenarios"] if s not in pid_crash)
    members = [frozen_label(r) for r in runs if f"{r['algo'].upper()} {r['variant']}" == best]
    nominal = [m for m in data[backend]["main"]["runs"]
               if m["label"] in members and m["scenario"] == "nominal"]  # fmt: skip
    overshoot = max((m.get("max_overshoot_pct") or 0.0) for m in nominal) if nominal else math.nan
    b = mean_ratio(best)
    lines = [
        f"The best learned variant on the held-out scenarios (mean × pid's over {len(held)}, "
        f"not nominal): **{best}**, {b:.3f}×.",
        "",
        "| goal | measured | met |",
        "|---|---|---|",
    ]
    if fixed:
        f = min(mean_ratio(x) for x in fixed)
        lines.append(f"| ≥ 15 % below the best fixed gains ({f:.3f}×) | {b / f - 1:+.1%} | "
                     f"{'yes' if b <= 0.85 * f else 'no'} |")  # fmt: skip
    beaten = [n for n, r in others.items() if not b < r]
    lines.append(
        f"| below every non-learned controller ({', '.join(f'{n} {r:.3f}×' for n, r in others.items())}) "
        f"| {'below all' if not beaten else 'not below ' + ', '.join(beaten)} | {'no' if beaten else 'yes'} |"
    )  # fmt: skip
    lines.append(f"| no crash where pid flies | {crashes} | {'yes' if not crashes else 'no'} |")
    nom = t[best]["nominal"]["ratio_mean"]
    lines.append(f"| nominal square no more than 2 % above pid's cost | {nom:.3f}× | {'yes' if nom <= 1.02 else 'no'} |")  # fmt: skip
    lines.append(f"| waypoint overshoot ≤ 5 % (nominal) | {overshoot:.1f} % | {'yes' if overshoot <= 5 else 'no'} |")  # fmt: skip
    return "\n".join(lines)
