"""The scorecard a controller earns on the benchmark protocol: each episode's ratio to the
reference's flight of the same episode (`episode_ratio`, crashes scored by the protocol's
penalty), the geometric means per scenario and over the held-out split (`scorecard`), and
the scorecard as markdown (docs/benchmark.md).

Every episode is scored against the reference's flight of the same episode (same task,
scenario and seed, so the same initial state and scenario draws):

    ratio = cost / reference cost      both finished (cost: `headline_cost_m`, m)
    ratio = P                          the controller ended early, the reference did not
    ratio = 1 / P                      the reference ended early, the controller did not
    ratio = 1                          both ended early

with P = `crash_penalty`. A scenario's relative cost is the geometric mean of its
episodes' ratios; the score is the geometric mean over the held-out split's episodes
(lower is better; the reference scores 1 unless it crashed, then also 1 against itself).
"""

from __future__ import annotations

import math

from mjpid.apps.benchmark_protocol import Protocol
from mjpid.apps.matrix_write import CRASH_MARK, crash_text


# Scoring
def _geomean(values: list[float]) -> float | None:
    return math.exp(sum(math.log(v) for v in values) / len(values)) if values else None


def _mean(values: list) -> float | None:
    values = [v for v in values if v is not None]
    return sum(values) / len(values) if values else None


def episode_ratio(run: dict, ref: dict, penalty: float) -> float:
    """One episode's ratio to the reference's flight of it (the module docstring)."""
    if run["terminated"] and ref["terminated"]:
        return 1.0
    if run["terminated"]:
        return penalty
    if ref["terminated"]:
        return 1.0 / penalty
    return run["headline_cost_m"] / max(ref["headline_cost_m"], 1e-12)


def scorecard(runs: list[dict], label: str, ref_label: str, protocol: Protocol) -> dict:
    """The scorecard of `label` from the matrix's runs (rows of matrix.json)."""
    key = {(r["label"], r["task"], r["scenario"], r["seed"]): r for r in runs}
    scenarios, ratios = [], {"tuning": [], "held_out": []}
    for s in protocol.scenarios:
        mine, rs = [], []
        for t in protocol.tasks:
            for seed in range(protocol.seeds):
                run, ref = key[(label, t, s, seed)], key[(ref_label, t, s, seed)]
                mine.append(run)
                rs.append(episode_ratio(run, ref, protocol.crash_penalty))
        ratios[protocol.split_of(s)] += rs
        ok = [r for r in mine if not r["terminated"]]
        events = [e for r in ok for e in r["events"]]
        recov = [e["recovery_s"] for e in events]
        scenarios.append(
            {
                "scenario": s,
                "split": protocol.split_of(s),
                "runs": len(mine),
                "crashed": sum(r["terminated"] for r in mine),
                "terminations": sorted({r["termination"] for r in mine if r["terminated"]}),
                "relative_cost": _geomean(rs),
                "finished": len(ok),
                "cost_m": _mean([r["headline_cost_m"] for r in ok]),
                "rmse_m": _mean([r["rmse_m"]["xyz"] for r in ok]),
                "overshoot_pct": _mean([r["waypoint_overshoot_pct"] for r in ok]),
                "event_peak_m": _mean([e["peak_deviation_m"] for e in events]) if events else None,
                "event_recovery_s": _mean(recov) if events else None,
                "event_unrecovered": sum(v is None for v in recov) if events else None,
            }
        )
    held = [c for c in scenarios if c["split"] == "held_out"]
    tune = [c for c in scenarios if c["split"] == "tuning"]
    return {
        "protocol": protocol.version,
        "protocol_fingerprint": protocol.fingerprint,
        "quick": protocol.quick,
        "reference": ref_label,
        "crash_penalty": protocol.crash_penalty,
        "backend": protocol.backend,
        "tasks": list(protocol.tasks),
        "seeds": protocol.seeds,
        "seconds": protocol.seconds,
        "score": _geomean(ratios["held_out"]),
        "tuning_score": _geomean(ratios["tuning"]),
        "crashed": {
            "held_out": sum(c["crashed"] for c in held),
            "tuning": sum(c["crashed"] for c in tune),
            "runs": sum(c["runs"] for c in scenarios),
        },
        "scenarios": scenarios,
    }


def format_number(value, fmt: str) -> str:
    return "–" if value is None else fmt.format(value)


def scorecard_markdown(card: dict) -> str:
    """The scorecard as markdown: the score, then one row per scenario."""
    c, run = card["controller"], card["run"]
    commit = run["git_commit"][:10] if run.get("git_commit") else "unknown"
    if run.get("git_dirty"):
        commit += " (with local changes)"
    p = card["crash_penalty"]
    lines = [
        f"# Scorecard: {c['label']}",
        "",
        f"Protocol {card['protocol']}"
        + (" (--quick subset: not a protocol result)" if card["quick"] else "")
        + f"; spec `{c['spec']}` ({c['class']}); mjpid {run['mjpid_version']}, commit {commit}; "
        f"{run['date']}, {run['wall_s']:.0f} s with {run['workers']} worker(s).",
        "",
        f"**Score {format_number(card['score'], '{:.3f}')}** — geometric mean over the held-out "
        f"episodes of the headline cost relative to {card['reference']}'s on the same "
        f"episode, an episode that ended early counted as {p:g}× (1/{p:g}× where only "
        f"{card['reference']} did). Tuning split: {format_number(card['tuning_score'], '{:.3f}')}. "
        f"Crashed: {card['crashed']['held_out']} held-out and {card['crashed']['tuning']} "
        f"tuning episodes of {card['crashed']['runs']}.",
        "",
        f"Tasks {', '.join(card['tasks'])}; {card['seeds']} seed(s); {card['seconds']:g} s "
        f"episodes on {card['backend']}. {CRASH_MARK}: episodes that ended early (crash, "
        "attitude limit, non-finite state); the cost, RMSE, overshoot and event columns "
        "are over the finished episodes only.",
        "",
        "| scenario | split | × " + card["reference"] + " | crashed | cost m | RMSE m | "
        "overshoot % | event peak m | recovery s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in card["scenarios"]:
        rel = format_number(s["relative_cost"], "{:.3f}")
        crashed = crash_text(s["crashed"], s["runs"])
        if s["crashed"]:
            rel += f" ({CRASH_MARK} at {p:g}×)"
        rec = format_number(s["event_recovery_s"], "{:.2f}")
        if s["event_unrecovered"]:
            rec += f" ({s['event_unrecovered']} not back)"
        all_crashed = s["finished"] == 0
        lines.append(
            f"| {s['scenario']} | {s['split'].replace('_', '-')} | {rel} | {crashed or '0'} | "
            + " | ".join(
                "–" if all_crashed else v
                for v in (
                    format_number(s["cost_m"], "{:.3f}"),
                    format_number(s["rmse_m"], "{:.3f}"),
                    format_number(s["overshoot_pct"], "{:.1f}"),
                    format_number(s["event_peak_m"], "{:.3f}"),
                    rec if s["event_peak_m"] is not None else "–",
                )
            )
            + " |"
        )
    return "\n".join(lines) + "\n"
