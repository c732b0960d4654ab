"""A matrix's results as a reader sees them: the runs summarized per cell (`summarize`,
crashes counted, never averaged in), the markdown table (`markdown`), the heat map and
event traces (`plot_matrix`) and the gain-trace panels; a crash reads as a crash
(`CRASH_MARK`, `CRASH_COLOUR`)."""

from __future__ import annotations

import math
from pathlib import Path


def gain_trace_panels(rows: list[dict], labels: list[str], task: str) -> dict[str, dict]:
    """Every traced event of `task` (seed 0's runs): panel title (scenario, event, time)
    -> label -> trace, for `mjpid.viz.plots.plot_gain_traces`."""
    panels: dict[str, dict] = {}
    for r in rows:
        if r["task"] != task or "traces" not in r:
            continue
        for tr in r["traces"]:
            kind = tr["kind"].replace("_", " ")
            title = f"{r['scenario']}: {kind} at {tr['event_time_s']:g} s"
            panels.setdefault(title, {})[r["label"]] = tr
    return {t: {k: p[k] for k in labels if k in p} for t, p in panels.items()}


def _mean_std(values: list[float]) -> tuple[float, float]:
    n = len(values)
    mean = sum(values) / n
    return mean, math.sqrt(sum((v - mean) ** 2 for v in values) / n)


def summarize(rows: list[dict], labels: list[str], tasks, scenarios) -> list[dict]:
    """Per (task, scenario, controller): mean and std of the headline cost over the cell's
    own finished runs (finished_cost_*; None when none finished), early-end count, event
    metrics. A cell reads its own runs only: an early end is counted, never scored with
    another run's cost (a study that needs one number per run scores each flight against
    its reference's: train/robustness_report.py `run_ratio`, the benchmark's scorecard)."""
    cells = []
    for t in tasks:
        for s in scenarios:
            row = [r for r in rows if r["task"] == t and r["scenario"] == s]
            for label in labels:
                runs = [r for r in row if r["label"] == label]
                own = [r["headline_cost_m"] for r in runs if not r["terminated"]]
                own_mean, own_std = _mean_std(own) if own else (None, None)
                cell = {
                    "task": t,
                    "scenario": s,
                    "label": label,
                    "runs": len(runs),
                    "terminated": sum(r["terminated"] for r in runs),
                    "finished": len(own),
                    "finished_cost_mean_m": own_mean,
                    "finished_cost_std_m": own_std,
                    "rmse_xyz_mean_m": _mean_std([r["rmse_m"]["xyz"] for r in runs])[0],
                    "max_tilt_deg": max(r["max_tilt_deg"] for r in runs),
                    "control_effort_mean": _mean_std([r["control_effort"] for r in runs])[0],
                }
                ok = [r for r in runs if not r["terminated"]]
                z_ss = [r["steady_state_error_m"]["z"] for r in ok]
                z_ss = [v for v in z_ss if v is not None]
                cell["steady_state_z_mean_m"] = _mean_std(z_ss)[0] if z_ss else None
                events = [e for r in ok for e in r["events"]]
                if events:
                    peaks = [e["peak_deviation_m"] for e in events]
                    rec = [e["recovery_s"] for e in events]
                    cell["event_peak_mean_m"] = _mean_std(peaks)[0]
                    done = [v for v in rec if v is not None]
                    cell["event_recovery_mean_s"] = _mean_std(done)[0] if done else None
                    cell["event_unrecovered"] = sum(v is None for v in rec)
                cells.append(cell)
    return cells


def _cell(cells, t, s, label) -> dict:
    return next(c for c in cells if c["task"] == t and c["scenario"] == s and c["label"] == label)


#: How a crashed run is marked in the tables and the figure (the benchmark's too).
CRASH_MARK = "✗"


#: The heat map's colour for a cell with a crashed run (not on the cost colour scale).
CRASH_COLOUR = "#4b0082"


def crash_text(crashed: int, runs: int) -> str:
    """The crash mark for `crashed` of `runs` episodes ending early: "✗ 2/4 crashed", or
    "" when none did."""
    return f"{CRASH_MARK} {crashed}/{runs} crashed" if crashed else ""


def crash_mark(cell: dict) -> str:
    """A matrix cell's crash mark (`crash_text` of its runs that ended early)."""
    return crash_text(cell["terminated"], cell["runs"])


def relative_cost(cells, t, s, label, ref) -> float | None:
    """Cost relative to the reference's, when neither cell has a crash (else None)."""
    c, b = _cell(cells, t, s, label), _cell(cells, t, s, ref)
    if c["terminated"] or b["terminated"]:
        return None
    return c["finished_cost_mean_m"] / max(b["finished_cost_mean_m"], 1e-12)


def cost_text(cells, t, s, label, ref) -> str:
    """One cell of the cost table: its own finished runs' cost, the ratio to the
    reference when neither crashed, the crash mark."""
    c = _cell(cells, t, s, label)
    if not c["finished"]:
        return f"**{crash_mark(c)}**"
    text = f"{c['finished_cost_mean_m']:.3f} ± {c['finished_cost_std_m']:.3f}"
    rel = relative_cost(cells, t, s, label, ref)
    if label != ref and rel is not None:
        text += f" ({rel:.2f}×)"
    if c["terminated"]:
        text += f" **{crash_mark(c)}** (cost of {c['finished']} finished)"
    return text


def markdown(cells, labels, tasks, scenarios, seeds) -> str:
    """The matrix as markdown: per task, headline cost mean +- std (m), early ends."""
    ref = labels[0]
    lines = [
        f"Headline cost (m): position RMSE without the first 3 s after each waypoint jump, "
        f"mean ± std over {seeds} seed(s); ×: cost relative to {ref}, shown only when "
        f"neither cell has a crash. {CRASH_MARK} n/N: n of the cell's N runs crashed "
        "(ended early: ground, attitude limit or non-finite state); the cost beside it is "
        "the mean over the cell's finished runs only, and a cell whose runs all crashed "
        "shows no cost.",
        "",
    ]
    for t in tasks:
        lines.append(f"**{t}**")
        lines.append("")
        lines.append("| scenario | " + " | ".join(labels) + " |")
        lines.append("|---|" + "---|" * len(labels))
        for s in scenarios:
            parts = [cost_text(cells, t, s, label, ref) for label in labels]
            lines.append(f"| {s} | " + " | ".join(parts) + " |")
        lines.append("")
    event_rows = [
        (t, s) for t in tasks for s in scenarios if "event_peak_mean_m" in _cell(cells, t, s, ref)
    ]
    if event_rows:
        lines.append("Scenario events: peak 3-D deviation (m) / time back within 5 cm (s), mean")
        lines.append("")
        lines.append("| task | scenario | " + " | ".join(labels) + " |")
        lines.append("|---|---|" + "---|" * len(labels))
        for t, s in event_rows:
            parts = []
            for label in labels:
                c = _cell(cells, t, s, label)
                if "event_peak_mean_m" not in c:
                    parts.append(f"**{crash_mark(c)}**" if not c["finished"] else "–")
                    continue
                rec = c["event_recovery_mean_s"]
                text = f"{c['event_peak_mean_m']:.3f} / " + ("–" if rec is None else f"{rec:.2f}")
                if c["event_unrecovered"]:
                    text += f" ({c['event_unrecovered']} not back)"
                if c["terminated"]:
                    text += f" **{crash_mark(c)}**"
                parts.append(text)
            lines.append(f"| {t} | {s} | " + " | ".join(parts) + " |")
        lines.append("")
    lines.append("z steady-state error (m), mean over holds and finished seeds")
    lines.append("")
    lines.append("| task | scenario | " + " | ".join(labels) + " |")
    lines.append("|---|---|" + "---|" * len(labels))
    for t in tasks:
        for s in scenarios:
            vals = [_cell(cells, t, s, label)["steady_state_z_mean_m"] for label in labels]
            lines.append(
                f"| {t} | {s} | "
                + " | ".join("–" if v is None else f"{v:+.3f}" for v in vals)
                + " |"
            )
    return "\n".join(lines) + "\n"


#: The most controllers the event panels of `plot_matrix` name in a legend.
LEGEND_MAX = 12


def plot_matrix(cells, rows, labels, tasks, scenarios, path: Path) -> None:
    """Heat map of cost relative to the first controller; traces around the events."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import ListedColormap

    ref = labels[0]
    pairs = [(t, s) for t in tasks for s in scenarios]
    names = [f"{t} / {s}" for t, s in pairs]
    rel = np.array(
        [
            [
                np.nan if (r := relative_cost(cells, t, s, label, ref)) is None else r
                for label in labels
            ]
            for t, s in pairs
        ]
    )
    crashed = np.array(
        [[_cell(cells, t, s, lb)["terminated"] > 0 for lb in labels] for t, s in pairs]
    )
    traced = [r for r in rows if "traces" in r and r["task"] == tasks[0]]
    event_scenarios = [s for s in scenarios if any(r["scenario"] == s for r in traced)]
    # Controllers across when they are fewer than the (task, scenario) rows, else down
    # (a study's 68 controllers across made a 67-inch-wide strip).
    across = len(labels) <= len(names)
    grid, marks = (rel, crashed) if across else (rel.T, crashed.T)
    n_rows, n_cols = grid.shape
    ncols = 1 + len(event_scenarios)
    heat_width = max(4.0, 1.5 + 0.8 * n_cols)  # inches: every ratio legible
    fig, axes = plt.subplots(
        2 if event_scenarios else 1,
        ncols,
        figsize=(2.5 + heat_width + 4.5 * len(event_scenarios), 0.35 * n_rows + 2.5),
        squeeze=False,
        gridspec_kw={"width_ratios": [heat_width] + [4.5] * len(event_scenarios)},
    )
    if event_scenarios and not across:  # the tall heat map takes the whole first column
        spec = axes[0, 0].get_subplotspec().get_gridspec()
        for a in axes[:, 0]:
            a.remove()
        axes[0, 0] = fig.add_subplot(spec[:, 0])
    ax = axes[0, 0]
    ax.set_facecolor("#d9d9d9")  # no ratio (the reference crashed): light grey
    im = ax.imshow(np.log2(grid), cmap="RdYlGn_r", vmin=-1, vmax=1, aspect="auto")
    ax.imshow(  # crashed cells on top, in a colour of their own, off the cost scale
        np.where(marks, 1.0, np.nan), cmap=ListedColormap([CRASH_COLOUR]), aspect="auto"
    )
    x_names, y_names = (labels, names) if across else (names, labels)
    ax.set_xticks(range(n_cols), x_names, rotation=30, ha="right")
    ax.set_yticks(range(n_rows), y_names, fontsize=7)
    for i, (t, s) in enumerate(pairs):
        for j, label in enumerate(labels):
            c = _cell(cells, t, s, label)
            if c["terminated"]:
                text, colour = f"{CRASH_MARK} {c['terminated']}/{c['runs']}", "white"
            elif np.isnan(rel[i, j]):
                text, colour = f"ref {CRASH_MARK}", "black"
            else:  # white on the dark ends of the scale
                dark = abs(np.log2(rel[i, j])) > 0.7
                text, colour = f"{rel[i, j]:.2f}", "white" if dark else "black"
            x, y = (j, i) if across else (i, j)
            ax.text(x, y, text, ha="center", va="center", fontsize=7, color=colour)
    ax.set_title(
        f"headline cost / {ref}'s\n({CRASH_MARK} n/N, purple: n of N runs crashed)", fontsize=9
    )
    fig.colorbar(im, ax=ax, label="log2 ratio", fraction=0.15 if across else 0.04)
    if event_scenarios and across:
        axes[1, 0].axis("off")
    for k, s in enumerate(event_scenarios, 1):
        for label in labels:
            runs = [r for r in traced if r["scenario"] == s and r["label"] == label]
            for r in runs[:1]:
                tr = r["traces"][0]
                axes[0, k].plot(tr["time_s"], tr["z_err_m"], label=label)
                axes[1, k].plot(tr["time_s"], tr["dist_m"], label=label)
        axes[0, k].set(
            title=f"{tasks[0]} / {s}: z error", xlabel="time from event, s", ylabel="z_ref - z, m"
        )
        axes[1, k].set(
            title="3-D distance from the reference", xlabel="time from event, s", ylabel="m"
        )
        axes[1, k].axhline(0.05, color="grey", lw=0.8, ls="--")
        if len(labels) <= LEGEND_MAX:  # more lines than colours: the heat map names them
            axes[0, k].legend(fontsize=7)
    from mjpid.files import atomic_savefig

    fig.tight_layout()
    try:
        atomic_savefig(fig, path, dpi=110)
    finally:
        plt.close(fig)
