"""Where a study stands (train/robustness.py --status OUT): each run of the plan OUT
recorded, whether it finished (and why it stopped), is training now (the process holding
its folder), stopped unfinished or was never started, with its episodes, control steps and
validations so far. It reads the folder and writes nothing, so it is safe beside a study
that is running."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the study's modules beside it

from robustness_curves import validation_points
from robustness_plan import env_steps, planned_runs, run_name, saved_plan, train_config

from mjpid.errors import ConfigError, MjpidError


def run_line(folder: Path, config) -> tuple[str, str]:
    """(state, one line) for one planned run folder: state is "finished", "training",
    "unfinished", "new" or "unreadable" (a corrupt checkpoint or log, named in the line)."""
    from mjpid.files import writer_of
    from mjpid.learning.run_folder import RunFolder
    from mjpid.viz.report import load_run

    try:
        status = RunFolder(folder).status(config)
    except MjpidError as exc:
        return "unreadable", f"unreadable: {exc}"
    writer = writer_of(folder)
    state = "training" if writer is not None and status != "finished" else status
    text = {
        "finished": "finished",
        "training": f"training (pid {writer})",
        "unfinished": "stopped before its end",
        "new": "new",
    }[state]
    metrics = []
    if (folder / "metrics.jsonl").exists():
        try:
            metrics = load_run(folder).metrics
        except MjpidError as exc:
            return "unreadable", f"unreadable: {exc}"
    if not metrics:
        return state, text if state == "new" else f"{text}, no episode logged yet"
    last = metrics[-1]
    text += f", {int(last.get('episode', len(metrics)))} episodes"
    if "charts/sim_seconds_total" in last:
        text += f", {env_steps(last):,} steps"
    vals = validation_points(metrics)
    if vals:
        best = min(vals, key=lambda p: p["validation"])
        restores = sum(p["restored"] for p in vals)
        text += (
            f"; validation best {best['validation']:.3f} at {best['steps']:,} steps, "
            f"last {vals[-1]['validation']:.3f}"
        )
        if restores:
            text += f", guard went back {restores}×"
    if state == "finished":
        at_plateau = RunFolder(folder).stopped_at_plateau(int(last["episode"]))
        text += "; stopped at its validation plateau" if at_plateau else "; its whole budget"
    return state, text


def study_status(out: Path) -> str:
    """The status report of the study in `out`, from its plan.json; `ConfigError` (one
    line) when `out` holds no study."""
    from mjpid.files import writer_of

    saved = saved_plan(Path(out))
    if saved is None:
        raise ConfigError(f"{out} holds no study (no plan.json); give a study's --out folder")
    plan = saved["plan"]
    planned = planned_runs(plan)
    lines, counts = [], {}
    width = max(len(run_name(a, v, s)) for v, a, s in planned)
    for variant, algo, seed in planned:
        name = run_name(algo, variant, seed)
        state, text = run_line(Path(out) / "runs" / name, train_config(plan, variant, algo, seed))
        counts[state] = counts.get(state, 0) + 1
        lines.append(f"  {name:<{width}}  {text}")
    writer = writer_of(out)
    held = f"; the study is running (pid {writer})" if writer is not None else ""
    order = ["finished", "training", "unfinished", "new", "unreadable"]
    tally = ", ".join(f"{counts[k]} {k}" for k in order if counts.get(k))
    head = f"{out}: {len(planned)} runs ({tally}){held}"
    report = (Path(out) / "report.md").exists()
    tail = [f"  report: {Path(out) / 'report.md'}"] if report else []
    return "\n".join([head, *lines, *tail])
