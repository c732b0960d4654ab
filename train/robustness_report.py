"""The robustness study's report (train/robustness.py, stage iii): the matrices' runs
aggregated over training and evaluation seeds relative to the static PID, the cost and
event tables, the training cost, the paper's three claims checked, the gain-trace figure,
and report.md's text."""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

from mjpid.apps.matrix_write import CRASH_MARK, crash_mark

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the study's modules beside it

from robustness_plan import REFERENCE, frozen_label


def groups_of(plan: dict, runs: list[dict]) -> dict[str, list[str]]:
    """Report column -> the matrix labels it averages: each baseline alone, each learned
    variant x algorithm (frozen, and online) over its training seeds."""
    from mjpid.apps.matrix_plan import controller_label

    groups = {controller_label(c): [controller_label(c)] for c in plan["baselines"]}
    for variant in plan["variants"]:
        for algo in plan["algos"]:
            members = [r for r in runs if r["variant"] == variant and r["algo"] == algo]
            frozen = [frozen_label(r) for r in members]
            groups[f"{algo.upper()} {variant}"] = frozen
            online = [controller_label(f"online:{r['path']}") for r in members]
            groups[f"{algo.upper()} {variant} (online)"] = online
    return groups


def run_ratio(run: dict, ref: dict | None) -> float | None:
    """One flight's cost relative to the static PID's flight of the same episode (task,
    scenario and seed), scored as validation and the test curves score it
    (`mjpid.learning.validation.ratio`: a flight that ended early counts as CRASH_RATIO
    at least), so that a cell depends on its own flights and pid's only; None where pid's
    flight is missing, ended early or has no cost (no settled part), or where this flight
    finished without one (nothing to compare)."""
    from mjpid.learning.validation import ratio

    if ref is None or ref["terminated"] or ref["headline_cost_m"] is None:
        return None
    cost = run["headline_cost_m"]
    if cost is None and not run["terminated"]:
        return None
    return ratio(math.inf if cost is None else cost, ref["headline_cost_m"], run["terminated"])


def reference_flights(matrix: dict) -> dict[tuple, dict]:
    """The static PID's flights of a matrix (matrix.json's runs), by (task, scenario, seed)."""
    return {
        (r["task"], r["scenario"], r["seed"]): r for r in matrix["runs"] if r["label"] == REFERENCE
    }


def aggregate(
    matrix: dict, members: list[str], scenario: str, reference: dict[tuple, dict]
) -> dict | None:
    """Mean +- std over the member labels (one per training seed; each the mean over its
    evaluation seeds) of one scenario of `matrix` (cells and runs of matrix.json): the
    headline cost of the runs that finished (None when none did), the cost relative to
    pid's flight of the same episode with crashes scored (`run_ratio`; None where pid has
    no comparable flight), crashes, event peak and recovery; None if none flew.
    `reference`: `reference_flights` of the main matrix."""
    from mjpid.viz.report import mean_std

    mine = [c for c in matrix["cells"] if c["scenario"] == scenario and c["label"] in members]
    if not mine:
        return None
    own = [c["finished_cost_mean_m"] for c in mine if c["finished_cost_mean_m"] is not None]
    cost = mean_std(own) if own else (None, None)
    per_member = []
    for label in members:
        flights = [r for r in matrix["runs"] if r["label"] == label and r["scenario"] == scenario]
        ratios = [run_ratio(r, reference.get((r["task"], scenario, r["seed"]))) for r in flights]
        if flights:
            per_member.append(None if None in ratios else sum(ratios) / len(ratios))
    ratio = mean_std(per_member) if per_member and None not in per_member else (None, None)
    out = {
        "finished_cost_mean_m": cost[0],
        "finished_cost_std_m": cost[1],
        "ratio_mean": ratio[0],
        "ratio_std": ratio[1],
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


def comparable(table: dict, scenarios: list[str]) -> list[str]:
    """The scenarios of `scenarios` where a backend's table (group -> scenario ->
    aggregate) has static pid flights to compare with (pid flew them and never crashed)."""
    ref = table[REFERENCE]
    return [s for s in scenarios if ref.get(s) and ref[s]["ratio_mean"] is not None]


def mean_ratio(row: dict, scenarios: list[str]) -> float | None:
    """A table row's mean relative cost over `scenarios` (None unless each has one)."""
    vals = [row[s]["ratio_mean"] if row.get(s) else None for s in scenarios]
    return None if not vals or None in vals else sum(vals) / len(vals)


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
        reference = reference_flights(d["main"])
        table: dict[str, dict] = {}
        for name, members in groups.items():
            table[name] = {
                s: aggregate(d["main"], members, s, reference) for s in plan["scenarios"]
            }
        if oracle_labels:
            table["oracle"] = {
                s: aggregate(d["oracles"][s], [oracle_labels[s]], s, reference)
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
    from mjpid.learning.validation import CRASH_RATIO

    held = comparable(table, [s for s in scenarios if s != "nominal"])
    lines = [
        f"**{backend}**: headline cost (m) of the runs that finished, mean ± std over "
        f"training seeds; in brackets the cost relative to static pid's flight of the same "
        f"episode, a run that crashed (ended early) counting {CRASH_RATIO:g}× "
        f"(`validation.ratio`, as in the test curves), mean over the seeds; {CRASH_MARK} "
        f"n/N: n of N runs crashed; the last column over the {len(held)} held-out "
        "scenarios (not nominal) where pid flies",
        "",
        "| controller | " + " | ".join(scenarios) + " | mean × over held-out |",
        "|---|" + "---|" * (len(scenarios) + 1),
    ]
    for name, row in table.items():
        parts = []
        for s in scenarios:
            a = row[s]
            if a is None:
                parts.append("–")
                continue
            cost = a["finished_cost_mean_m"]
            text = "–" if cost is None else fmt(cost, a["finished_cost_std_m"])
            if name != REFERENCE and a["ratio_mean"] is not None:
                text += f" ({a['ratio_mean']:.2f}×)"
            if a["terminated"]:
                text += f" **{crash_mark(a)}**"
            parts.append(text)
        m = mean_ratio(row, held)
        mean = "–" if name == REFERENCE or m is None else f"{m:.2f}×"
        lines.append(f"| {name} | " + " | ".join(parts) + f" | {mean} |")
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
                text += f" **{crash_mark(a)}**"
            parts.append(text)
        lines.append(f"| {name} | " + " | ".join(parts) + " |")
    return [*lines, ""]


def _ratio(value: float, base: float) -> str:
    ok = math.isfinite(value) and math.isfinite(base) and base > 0
    return f"{value / base:.2f}×" if ok else "–"


def training_table(plan: dict, runs: list[dict]) -> str:
    lines = [
        "| variant | algorithm | runs | episodes (each, or their range) | env steps (mean) "
        "| wall s (mean ± std) |",
        "|---|---|---|---|---|---|",
    ]
    from mjpid.viz.report import fmt, mean_std

    for variant in plan["variants"]:
        for algo in plan["algos"]:
            rs = [r for r in runs if r["variant"] == variant and r["algo"] == algo]
            if not rs:  # left out (--only-trained)
                continue
            wall = mean_std([r["train_wall_s"] for r in rs])
            steps = round(mean_std([r["env_steps"] for r in rs])[0])  # crashes end episodes early
            low, high = min(r["episodes"] for r in rs), max(r["episodes"] for r in rs)
            episodes = f"{low}" if low == high else f"{low}–{high}"  # plateaus differ
            lines.append(
                f"| {variant} | {algo.upper()} ({rs[0]['workers']} worker(s)) | {len(rs)} | "
                f"{episodes} | {steps:,} | {fmt(*wall, digits=1)} |"
            )
    return "\n".join(lines)


def paper_claims(plan: dict, runs: list[dict], data: dict, table: dict) -> tuple[list, str]:
    """The paper's three claims, A3C against A2C per variant (frozen weights, MuJoCo):
    faster convergence (wall time and updates to a loss level both reach), more
    oscillatory (max waypoint overshoot and max tilt on the nominal square), more accurate
    (lower mean cost relative to pid's over the scenarios, crashes scored: `run_ratio`)."""
    from mjpid.viz.report import load_run, loss_level, mean_std, time_to_level

    if not {"a3c", "a2c"} <= set(plan["algos"]):
        return [], "(needs both A3C and A2C)"
    backend = "mujoco" if "mujoco" in data else next(iter(data))
    matrix_runs = data[backend]["main"]["runs"]
    claims, unpaired = [], []
    for variant in plan["variants"]:
        loaded = {
            algo: [load_run(r["path"]) for r in runs if r["variant"] == variant and r["algo"] == algo]
            for algo in ("a3c", "a2c")
        }  # fmt: skip
        if not all(loaded.values()):  # runs left out (--only-trained): nothing to compare
            unpaired.append(variant)
            continue
        level = loss_level(loaded["a3c"] + loaded["a2c"])
        entry = {"variant": variant, "loss_level": level}
        for algo, members in loaded.items():
            reach = [time_to_level(r, level) for r in members]
            labels = {
                frozen_label(r) for r in runs if r["variant"] == variant and r["algo"] == algo
            }
            nominal = [
                m for m in matrix_runs if m["label"] in labels and m["scenario"] == "nominal"
            ]
            row = table[backend][f"{algo.upper()} {variant}"]
            entry[algo] = {
                "wall_s_to_level": mean_std([x["wall_s"] for x in reach]),
                "updates_to_level": mean_std([x["updates"] for x in reach]),
                "overshoot_pct": mean_std([m["max_overshoot_pct"] for m in nominal]),
                "max_tilt_deg": mean_std([m["max_tilt_deg"] for m in nominal]),
                "ratio": mean_ratio(row, comparable(table[backend], plan["scenarios"])),
            }
        a3c, a2c = entry["a3c"], entry["a2c"]
        entry["faster"] = a3c["wall_s_to_level"][0] < a2c["wall_s_to_level"][0]
        entry["more_oscillatory"] = a3c["overshoot_pct"][0] > a2c["overshoot_pct"][0]
        entry["more_accurate"] = None
        if a3c["ratio"] is not None and a2c["ratio"] is not None:
            entry["more_accurate"] = a3c["ratio"] < a2c["ratio"]
        claims.append(entry)
    lines = [
        f"Measured per variant, A3C (2 workers) against A2C (1 agent), frozen weights on "
        f"{backend}: **faster** = less wall time to the loss level both reach (1.2 × the "
        "worst final episode loss of the variant's runs; updates to it beside); **more "
        "oscillatory** = larger maximum waypoint overshoot on the nominal square (max tilt "
        "beside); **more accurate** = lower cost relative to the static PID's, mean over "
        "the scenarios (a crash counting as in the matrix).",
        "",
        "| variant | wall s to level A3C / A2C | updates A3C / A2C | faster? | overshoot % "
        "A3C / A2C | max tilt ° A3C / A2C | more oscillatory? | × pid A3C / A2C | "
        "more accurate? |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    if unpaired:
        lines[1:1] = [
            "",
            "Left out, without runs of both algorithms: " + ", ".join(unpaired) + ".",
        ]

    def pair(e, key, digits):
        values = [e[a][key] for a in ("a3c", "a2c")]
        return " / ".join(_num(v[0] if isinstance(v, tuple) else v, digits) for v in values)

    for e in claims:
        lines.append(
            f"| {e['variant']} | {pair(e, 'wall_s_to_level', 1)} | {pair(e, 'updates_to_level', 0)} "
            f"| {_yes(e['faster'])} | {pair(e, 'overshoot_pct', 1)} | {pair(e, 'max_tilt_deg', 1)} "
            f"| {_yes(e['more_oscillatory'])} | {pair(e, 'ratio', 3)} | {_yes(e['more_accurate'])} |"
        )  # fmt: skip
    return claims, "\n".join(lines)


def _num(value, digits: int) -> str:
    return "–" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _yes(flag: bool | None) -> str:
    return "–" if flag is None else "yes" if flag else "no"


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
        first = next((r for r in runs if r["variant"] == variant), None)
        if first is None:  # its runs were left out (--only-trained)
            continue
        labels += [frozen_label(first), controller_label(f"online:{first['path']}")]
    labels = [x for x in labels if x in main["labels"]]
    panels = gain_trace_panels(main["runs"], labels, plan["task"])
    if not panels:
        return None
    path = out / "gain_traces.png"
    plot_gain_traces(panels, path, title=f"{plan['task']}, {backend}, evaluation seed 0")
    return path


def format_report(
    plan,
    runs,
    missing,
    matrix_md,
    claims_md,
    figure,
    times,
    command,
    convergence=None,
    left_out=(),
) -> str:
    """The study's report.md; `convergence` (figure, table, levels, goals: from
    train/robustness_curves.py) when its runs validated; `left_out`: the plan's runs never
    trained (--only-trained)."""
    lines = [
        "# Robustness: does the adaptation pay?",
        "",
        f"`{command.strip()}`: {times['total_s'] / 60:.1f} min (training "
        f"{times['train_s'] / 60:.1f}, matrix {times['matrix_s'] / 60:.1f}, test curves "
        f"{times.get('curves_s', 0.0) / 60:.1f}, report "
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
    if left_out:
        lines += [
            f"Left out, never trained (`--only-trained`; the learning-curve table gives "
            f"each group's seeds): {', '.join(f'`{n}`' for n in left_out)}.",
            "",
        ]
    if missing:
        lines += ["Left out (not buildable in this checkout):", ""]
        lines += [f"- `{k}`: {v}" for k, v in missing.items()]
        lines.append("")
    if convergence is not None:
        lines += [
            "## Learning curves",
            "",
            "Validation (the `val_*` set, 20 s: what selects best.pt and stops the run) and "
            "held-out test (the scenarios below other than nominal, "
            f"{plan.get('test_curve_seconds') or 0:g} s, flown afterwards on every "
            "validation's weights; nothing selects on it): mean over the set of cost / "
            "static PID's, a flight that ended early counting as at least 10.",
            "",
        ]
        if convergence["figure"] is not None:
            lines += [f"![learning curves]({convergence['figure'].name})", ""]
        lines += [convergence["table"], ""]
        lines += ["## Goals (the best learned variant, main matrix)", "", convergence["goals"], ""]
    lines += ["## Robustness matrix", "", matrix_md, ""]
    if figure is not None:
        lines += ["## Gains around the events", "", f"![gain traces]({figure.name})", ""]
    lines += ["## Training cost", "", training_table(plan, runs), ""]
    lines += ["## The paper's claims", "", claims_md, ""]
    if convergence is not None:
        lines += [
            "A3C's speed to a validation level (the level both algorithms reach: the worse "
            "mean best + 2 %), wall time of training and validation:",
            "",
            convergence["levels"],
            "",
        ]
    return "\n".join(lines)
