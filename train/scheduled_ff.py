"""The tuner that schedules the observer (issue 23 item 6): a run with
`feedforward_gain: "learned"` against the same run without it.

    python train/scheduled_ff.py RUN_FIXED RUN_SCHEDULED [--out docs/robustness/scheduled_ff]

For each run folder: its validation log (the validation mean relative to `pid` at each
validation, `validation/mean_ratio` of DIR/metrics.jsonl), and its last and
best-on-validation checkpoints (DIR/checkpoint.pt, DIR/best.pt), frozen, flown 40 s
(seed 0) on held-out scenarios beside `pid` and `pid_dob4`: the headline cost of each
flight relative to `pid`'s. For the scheduled run's checkpoints, the applied feed-forward
gain per axis over each flight (`AdaptivePID.ff_gain`), and an ablation, `@g0.5`: the
same weights with the gain output zeroed (a constant gain 0.5), which tells what the
state-dependent schedule adds to merely halving the feed-forward. Writes OUT.json and
OUT.png.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from mjpid.apps.controllers import make_controller
from mjpid.eval.metrics import disturbance_metrics
from mjpid.eval.rollout import run_episode
from mjpid.files import write_json
from mjpid.learning.validation import ratio
from mjpid.tasks import load

#: Held-out scenarios (docs/scenarios.md): none is in the validation set.
SCENARIOS = ("nominal", "payload_60_step", "sensor_noise", "motor_lag")
SECONDS = 40.0
BASELINES = ("pid", "pid_dob4")
AXES = ("roll", "pitch", "yaw", "z")


def fly(spec: str, scenario: str, constant_gain: bool = False) -> dict:
    """One 40 s flight of the square, seed 0: its headline cost (m), whether it ended
    early, and the applied feed-forward gain per step (A, T) if the controller has one.
    constant_gain: the scheduled controller with its gain output zeroed (the ablation:
    g = feedforward_gain_init, 0.5, at every state)."""
    env = load("square", seed=0, scenario=scenario, random_init=True, time_limit=SECONDS)
    controller = make_controller(spec, env.physics.params, env.control_timestep())
    if constant_gain:
        with torch.no_grad():  # the controller reads these weights live
            controller.nets.tuner.mlp.out.weight[..., 3] = 0.0
            controller.nets.tuner.mlp.out.bias[..., 3] = 0.0
    trace = []

    def after_step(_):
        gain = getattr(controller, "ff_gain", None)
        if gain is not None:
            trace.append(gain[:4, 0].copy())

    episode = run_episode(env, controller, after_step=after_step)
    m = disturbance_metrics(
        episode.trajectory,
        env.task.reference,
        episode.start_position,
        env.task.episode_scenario.events,
    )
    out = {"cost_m": float(m["headline_cost_m"]), "terminated": bool(episode.terminated)}
    if trace:
        out["ff_gain"] = np.array(trace).T
    return out


def validation_log(run: Path) -> list[tuple[int, float, dict]]:
    """(steps, validation mean ratio, the policy mean's feed-forward gain per axis or {})
    of each validation in DIR/metrics.jsonl."""
    out = []
    for line in (run / "metrics.jsonl").read_text().splitlines():
        row = json.loads(line)
        if "validation/mean_ratio" in row:
            gain = {a: row[f"diag/ff_gain/{a}"] for a in AXES if f"diag/ff_gain/{a}" in row}
            out.append((int(row["validation/steps"]), float(row["validation/mean_ratio"]), gain))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("fixed", type=Path, help="run folder without scheduling")
    parser.add_argument("scheduled", type=Path, help="run folder with feedforward_gain learned")
    parser.add_argument("--out", type=Path, default=Path("docs/robustness/scheduled_ff"))
    args = parser.parse_args(argv)
    pid = {s: fly("pid", s) for s in SCENARIOS}
    rows, traces = {}, {}
    specs = {b: b for b in BASELINES[1:]}
    for name, run in (("fixed", args.fixed), ("scheduled", args.scheduled)):
        for which in ("checkpoint", "best"):
            path = run / f"{which}.pt"
            if path.is_file():
                specs[f"{name}/{which}"] = str(path)
                if name == "scheduled":
                    specs[f"{name}/{which}@g0.5"] = str(path)
    for label, spec in specs.items():
        flights = {s: fly(spec, s, label.endswith("@g0.5")) for s in SCENARIOS}
        ratios = {
            s: ratio(f["cost_m"], pid[s]["cost_m"], f["terminated"]) for s, f in flights.items()
        }
        rows[label] = {"ratio": ratios, "mean_ratio": float(np.mean(list(ratios.values())))}
        if label.startswith("scheduled/") and not label.endswith("@g0.5"):
            traces[label] = {s: f["ff_gain"] for s, f in flights.items()}
            rows[label]["ff_gain_mean"] = {
                s: dict(zip(AXES, np.round(f["ff_gain"].mean(axis=1), 4).tolist(), strict=True))
                for s, f in flights.items()
            }
        print(label, json.dumps(rows[label]["ratio"]), f"mean {rows[label]['mean_ratio']:.3f}")
    report = {
        "scenarios": list(SCENARIOS),
        "seconds": SECONDS,
        "pid_cost_m": {s: pid[s]["cost_m"] for s in SCENARIOS},
        "validation": {
            "fixed": validation_log(args.fixed),
            "scheduled": validation_log(args.scheduled),
        },
        "flights": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out.with_suffix(".json"), report)
    _plot(report, traces, args.out.with_suffix(".png"))
    return 0


def _plot(report: dict, traces: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    label = "scheduled/best" if "scheduled/best" in traces else "scheduled/checkpoint"
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.2))
    for name, log in report["validation"].items():
        if log:
            steps = np.array([row[0] for row in log]) / 1e3
            axes[0].plot(steps, [row[1] for row in log], "o-", label=name)
            if log[0][2]:
                for axis in AXES:
                    axes[1].plot(steps, [row[2][axis] for row in log], "o-", label=axis)
    axes[0].axhline(1.0, color="gray", lw=0.8)
    axes[0].set(xlabel="control steps (k)", ylabel="validation mean (x pid)", title="validation")
    axes[0].legend()
    axes[1].set(xlabel="control steps (k)", ylabel="ff gain (policy mean)", ylim=(-0.02, 1.02))
    axes[1].set_title("scheduled: gain while training")
    axes[1].legend(fontsize=7, ncol=4)
    for ax, scenario in zip(axes[2:], ("payload_60_step", "sensor_noise"), strict=True):
        gain = traces.get(label, {}).get(scenario)
        if gain is None:
            continue
        t = np.arange(gain.shape[1]) * 0.01
        for a, axis in enumerate(AXES):
            ax.plot(t, gain[a], lw=0.9, label=axis)
        if scenario == "payload_60_step":
            ax.axvline(30.0, color="gray", ls="--", lw=0.8)
        ax.set(xlabel="t (s)", ylabel="applied ff gain", ylim=(-0.02, 1.02))
        ax.set_title(f"{label}: {scenario}")
        ax.legend(fontsize=7, ncol=4)
    fig.tight_layout()
    fig.savefig(path, dpi=90)


if __name__ == "__main__":
    sys.exit(main())
