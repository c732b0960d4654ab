"""`mjpid report RUN_DIR [RUN_DIR ...] --out DIR`: the paper's figures and a metrics table.

A run folder is what `mjpid train` writes (config.json, metrics.jsonl, checkpoint.pt)
plus its evaluations in eval/<task>_<backend>.json|.npz (train/reproduce_paper.py writes
them, as does `mjpid eval --json ... --trajectory ...` into eval/). A folder holding only
eval/ and a config.json saying {"controller": "pid"} is the static-PID baseline.

Figures (PNG, per objective found): desired vs flown Z, X, Y (the paper's Figs. 6-8) and
roll, pitch, yaw (Figs. 9-11) for static PID, A2C and A3C; received reward per agent
(Fig. 12); loss of each agent's networks (Fig. 13); loss against updates and wall time;
gains over training. report.md: mean +- std over seeds, settings, commands.
"""

from __future__ import annotations

import dataclasses
import json
import math
import zipfile
from pathlib import Path

import numpy as np

from mjpid.errors import ConfigError, MjpidError
from mjpid.files import atomic_write_bytes, check_output_dir, writing
from mjpid.learning.run_folder import read_metrics_log

ALGO_LABELS = {"a3c": "A3C-PID", "a2c": "A2C-PID"}


class ReportError(MjpidError):
    """A folder given to `mjpid report` is not a run folder, or holds nothing to report."""


@dataclasses.dataclass
class Run:
    """One run folder, loaded."""

    path: Path
    kind: str
    """"trained" or "static"."""
    config: dict
    metrics: list[dict]
    evals: dict[str, dict]
    """eval name (e.g. "square_mujoco") -> metrics JSON."""

    @property
    def train(self) -> dict:
        return self.config.get("train", {})

    @property
    def algo(self) -> str:
        return self.train.get("algo", "static")

    @property
    def objective(self) -> str:
        return self.train.get("agent", {}).get("objective", "-")

    @property
    def seed(self) -> int:
        return int(self.train.get("seed", 0))

    @property
    def label(self) -> str:
        if self.kind == "static":
            return "static PID"
        workers = self.train.get("workers", 1)
        who = (
            f"{workers} workers"
            if self.algo == "a3c"
            else ("1 agent" if workers == 1 else f"{workers} envs")
        )
        return f"{ALGO_LABELS.get(self.algo, self.algo)} ({who})"

    def trajectory(self, name: str) -> dict[str, np.ndarray] | None:
        path = self.path / "eval" / f"{name}.npz"
        if not path.exists():
            return None
        try:
            with np.load(path) as data:
                return {k: data[k] for k in data.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise ReportError(f"{path} is not a readable trajectory (.npz): {exc}") from None


def load_run(path: str | Path) -> Run:
    """Read a run folder, or raise `ReportError` saying what is missing."""
    path = Path(path)
    if not path.is_dir():
        raise ReportError(f"{path} is not a folder")
    config_path = path / "config.json"
    if not config_path.exists():
        raise ReportError(
            f"{path} is not a run folder (no config.json; expected what `mjpid train` writes)"
        )
    config = _read_json(config_path)
    if not isinstance(config, dict):
        raise ReportError(f"{config_path} must hold a JSON object")
    evals = {}
    for file in sorted((path / "eval").glob("*.json")):
        evals[file.stem] = _read_json(file)
    try:
        metrics = read_metrics_log(path / "metrics.jsonl")
    except ConfigError as exc:
        raise ReportError(str(exc)) from None
    if config.get("controller") == "pid":
        kind = "static"
        if not evals:
            raise ReportError(f"{path}: a static-PID folder needs evaluations in eval/")
    elif "train" in config:
        kind = "trained"
        if not metrics:
            raise ReportError(f"{path}: no training metrics (metrics.jsonl is missing or empty)")
    else:
        raise ReportError(
            f"{path}/config.json is neither a training config nor a static-PID marker"
        )
    return Run(path=path, kind=kind, config=config, metrics=metrics, evals=evals)


def expand_run_folders(paths) -> list[Path]:
    """Run folders as given; a folder without config.json that holds run folders (like
    the output of train/reproduce_paper.py) stands for all of them."""
    out = []
    for p in map(Path, paths):
        if p.is_dir() and not (p / "config.json").exists():
            children = sorted(c for c in p.iterdir() if (c / "config.json").exists())
            if children:
                out += children
                continue
        out.append(p)
    return out


def _read_json(path: Path):
    """The JSON value in `path`, or `ReportError` (one line) when it cannot be read or parsed."""
    try:
        return json.loads(path.read_bytes().decode("utf-8"))
    except OSError as exc:
        raise ReportError(f"cannot read {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ReportError(f"{path} is not text (byte {exc.start} is not UTF-8)") from None
    except json.JSONDecodeError as exc:
        raise ReportError(f"{path} is not valid JSON: {exc}") from None


# --------------------------------------------------------------------------------------
# Numbers


def mean_std(values) -> tuple[float, float]:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if len(v) == 0:
        return math.nan, math.nan
    return float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else 0.0


def fmt(mean: float, std: float, digits: int = 3) -> str:
    if not math.isfinite(mean):
        return "-"
    return f"{mean:.{digits}f} ± {std:.{digits}f}" if std else f"{mean:.{digits}f}"


def loss_level(runs: list[Run], factor: float = 1.2) -> float:
    """A loss level every run reaches: factor x the worst final-episode loss."""
    finals = [r.metrics[-1].get("losses/total", math.nan) for r in runs]
    finals = [f for f in finals if math.isfinite(f)]
    return factor * max(finals) if finals else math.nan


def time_to_level(run: Run, level: float) -> dict:
    """Episodes, updates and wall time until the episode loss first drops below `level`."""
    for m in run.metrics:
        if m.get("losses/total", math.inf) <= level:
            return {
                "episode": m["episode"],
                "updates": m["charts/updates_total"],
                "wall_s": m["charts/elapsed_s"],
            }
    return {"episode": None, "updates": None, "wall_s": None}


def training_rtf(run: Run) -> tuple[float, float]:
    """(simulated seconds per wall second over the run, mean per-worker episode rate)."""
    last = run.metrics[-1]
    total = last["charts/sim_seconds_total"] / last["charts/elapsed_s"]
    per_worker = float(np.mean([m["charts/realtime_factor"] for m in run.metrics]))
    return total, per_worker


def group_runs(runs: list[Run]) -> dict[tuple[str, str], list[Run]]:
    groups: dict[tuple[str, str], list[Run]] = {}
    for r in runs:
        if r.kind == "trained":
            groups.setdefault((r.objective, r.algo), []).append(r)
    for members in groups.values():
        members.sort(key=lambda r: r.seed)
    return dict(sorted(groups.items()))


def validation_curve(runs: list[Run], x_key: str = "validation/steps") -> dict | None:
    """The validation mean ratio (`validation/mean_ratio`) of `runs` against `x_key`
    (control steps, or "charts/elapsed_s" for wall time): every run's curve linearly
    interpolated onto the union of their x values, within its own range; at each x the
    mean and std (ddof 1; 0 for one run) over the runs that reach it and their count.
    None when no run validated."""
    curves = []
    for r in runs:
        pts = [
            (m[x_key], m["validation/mean_ratio"])
            for m in r.metrics
            if "validation/mean_ratio" in m
        ]
        if pts:
            curves.append((np.array([p[0] for p in pts], float), np.array([p[1] for p in pts])))
    if not curves:
        return None
    grid = np.unique(np.concatenate([x for x, _ in curves]))
    mean, std, count = [], [], []
    for g in grid:
        vals = [np.interp(g, x, y) for x, y in curves if x[0] <= g <= x[-1]]
        m, sd = mean_std(vals)
        mean.append(m)
        std.append(sd)
        count.append(len(vals))
    return {"x": grid, "mean": np.array(mean), "std": np.array(std), "count": np.array(count)}


def plot_validation_curves(groups: dict[str, list[Run]], path: Path, title: str) -> bool:
    """Validation mean ratio ± std over seeds against control steps and wall time, one
    line per group; False (nothing drawn) when no run validated."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    drawn = False
    for name, rs in groups.items():
        for ax, key, xlabel in (
            (axes[0], "validation/steps", "control steps"),
            (axes[1], "charts/elapsed_s", "wall time, s"),
        ):
            c = validation_curve(rs, key)
            if c is None:
                continue
            drawn = True
            (line,) = ax.plot(c["x"], c["mean"], label=f"{name} ({len(rs)} seed(s))")
            ax.fill_between(c["x"], c["mean"] - c["std"], c["mean"] + c["std"], alpha=0.2,
                            color=line.get_color())  # fmt: skip
            ax.set_xlabel(xlabel)
    if drawn:
        for ax in axes:
            ax.axhline(1.0, color="k", lw=0.8)
            ax.set_ylabel("validation cost / static PID's (mean over the set)")
        axes[0].legend(fontsize=8)
        fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
    plt.close(fig)
    return drawn


# --------------------------------------------------------------------------------------


def build_report(paths: list[str | Path], out: str | Path, command: str = "") -> Path:
    """Load the runs, draw every figure, write report.md; returns its path."""
    from mjpid.viz.plots import (
        plot_attitude_comparison,
        plot_gains_over_training,
        plot_loss_convergence,
        plot_losses_per_agent,
        plot_rewards_per_agent,
        plot_xyz_comparison,
    )

    if not paths:
        raise ReportError("give at least one run folder")
    out = check_output_dir(out)
    runs = [load_run(p) for p in expand_run_folders(paths)]
    static = next((r for r in runs if r.kind == "static"), None)
    groups = group_runs(runs)
    if not groups:
        raise ReportError("no training runs among the folders given (only static-PID evaluations)")
    objectives = sorted({obj for obj, _ in groups})
    figures: dict[str, list[tuple[str, str]]] = {}
    for objective in objectives:
        members = {algo: rs for (obj, algo), rs in groups.items() if obj == objective}
        flown = [] if static is None else [(static.label, static.trajectory("square_mujoco"))]
        for algo in ("a2c", "a3c"):
            if algo in members:
                first = members[algo][0]
                flown.append(
                    (f"{first.label}, seed {first.seed}", first.trajectory("square_mujoco"))
                )
        flown = [(label, traj) for label, traj in flown if traj is not None]
        figs = []
        if flown:
            f = out / f"tracking_xyz_{objective}.png"
            _draw(
                plot_xyz_comparison,
                flown,
                f,
                title=f"Square trajectory, desired vs flown ({objective} objective, MuJoCo)",
            )
            figs.append(("Desired vs flown Z, X, Y (paper Figs. 6-8)", f.name))
            f = out / f"attitude_{objective}.png"
            _draw(
                plot_attitude_comparison,
                flown,
                f,
                title=f"Roll, pitch, yaw on the square ({objective} objective)",
            )
            figs.append(("Roll, pitch and yaw (paper Figs. 9-11)", f.name))
        series = {
            members[a][0].label: [r.metrics for r in members[a]]
            for a in ("a2c", "a3c")
            if a in members
        }
        f = out / f"reward_{objective}.png"
        _draw(
            plot_rewards_per_agent,
            series,
            f,
            title=f"Received reward of each agent ({objective} objective)",
        )
        figs.append(("Received reward per agent (paper Fig. 12)", f.name))
        f = out / f"loss_{objective}.png"
        _draw(
            plot_losses_per_agent,
            series,
            f,
            title=f"Loss of each agent's networks ({objective} objective)",
        )
        figs.append(("Loss of each agent's networks (paper Fig. 13)", f.name))
        level = loss_level([r for rs in members.values() for r in rs])
        f = out / f"convergence_{objective}.png"
        _draw(
            plot_loss_convergence,
            series,
            level,
            f,
            title=f"Total loss against updates and wall time ({objective})",
        )
        figs.append(("Loss convergence against updates and wall time", f.name))
        static_gains = None if static is None else _static_gains(static)
        f = out / f"gains_{objective}.png"
        _draw(
            plot_gains_over_training,
            series,
            static_gains,
            f,
            title=f"PID gains over training ({objective} objective)",
        )
        figs.append(("Mean PID gains per episode over training", f.name))
        f = out / f"validation_{objective}.png"
        by_algo = {members[a][0].label: members[a] for a in ("a2c", "a3c") if a in members}
        title = f"Validation cost over training ({objective} objective), mean ± std over seeds"
        if plot_validation_curves(by_algo, f, title):
            figs.append(("Validation cost against control steps and wall time", f.name))
        figures[objective] = figs
    report = out / "report.md"
    with writing(report):
        atomic_write_bytes(
            report, format_markdown(runs, static, groups, figures, command).encode("utf-8")
        )
    return report


def _draw(plot, *args, **kwargs) -> None:
    """plot(*args, **kwargs), whose last positional argument is the figure's path; an
    OSError while writing it becomes a one-line `OutputError`."""
    with writing(args[-1]):
        plot(*args, **kwargs)


def _static_gains(static: Run) -> np.ndarray | None:
    traj = static.trajectory("square_mujoco")
    return None if traj is None else traj["gains"][0]


def format_markdown(runs, static, groups, figures, command: str = "") -> str:
    lines = ["# mjpid results report", ""]
    if command:
        lines += [f"Made by `{command}` from the run folders listed at the end.", ""]
    first = next(r for rs in groups.values() for r in rs)
    t = first.train
    a = t.get("agent", {})
    seeds = sorted({r.seed for rs in groups.values() for r in rs})
    lines += [
        "## Settings",
        "",
        f"- task `{t.get('task')}` on `{t.get('backend')}`, {len(first.metrics)} episodes per run "
        f"(episode length {t.get('episode_seconds') or 'the task default'}), random initial states: "
        f"{t.get('random_init')}; seeds {seeds}",
        f"- rollout length L = {a.get('rollout_length')}, hidden {a.get('hidden')}, gain bounds {a.get('gain_bounds', a.get('gain_range'))}·K^s, "
        f"gamma {a.get('gamma')}, kappa {a.get('kappa')}, lambda {a.get('lambdas')}, zeta {a.get('zeta')}, "
        f"learning rates tuner {a.get('lr_tuner')} / sysid {a.get('lr_sysid')}",
        "- evaluation: one 100 s episode of the square from the nominal start, weights frozen",
        "",
        "## Metrics (mean ± std over seeds)",
        "",
    ]
    header = (
        "| controller | objective | runs | RMSE x (m) | RMSE y (m) | RMSE z (m) | RMSE xyz (m) | roll (rad) | pitch (rad) "
        "| xyz on Eq. 1 (m) | xyz, learned gains held (m) | train RTF per worker | train RTF total | updates to loss level | wall s to loss level |"
    )
    lines += [header, "|" + "---|" * (header.count("|") - 1)]
    if static is not None:
        s = static.evals.get("square_mujoco", {})
        e = static.evals.get("square_eq1", {})
        r = s.get("rmse_m", {})
        lines.append(
            f"| static PID | - | 1 | {r.get('x', math.nan):.3f} | {r.get('y', math.nan):.3f} | {r.get('z', math.nan):.3f} "
            f"| {r.get('xyz', math.nan):.3f} | {s.get('rmse_rad', {}).get('roll', math.nan):.4f} "
            f"| {s.get('rmse_rad', {}).get('pitch', math.nan):.4f} | {e.get('rmse_m', {}).get('xyz', math.nan):.3f} | - | - | - | - | - |"
        )
    for (objective, _algo), rs in groups.items():
        level = loss_level([r for (o, _), g in groups.items() if o == objective for r in g])

        def ev(name, *keys, rs=rs):
            out = []
            for r in rs:
                v = r.evals.get(name, {})
                for k in keys:
                    v = v.get(k, {}) if isinstance(v, dict) else math.nan
                out.append(v if isinstance(v, int | float) else math.nan)
            return mean_std(out)

        rtf = [training_rtf(r) for r in rs]
        reach = [time_to_level(r, level) for r in rs]
        row = [
            rs[0].label,
            objective,
            str(len(rs)),
            fmt(*ev("square_mujoco", "rmse_m", "x")),
            fmt(*ev("square_mujoco", "rmse_m", "y")),
            fmt(*ev("square_mujoco", "rmse_m", "z")),
            fmt(*ev("square_mujoco", "rmse_m", "xyz")),
            fmt(*ev("square_mujoco", "rmse_rad", "roll"), digits=4),
            fmt(*ev("square_mujoco", "rmse_rad", "pitch"), digits=4),
            fmt(*ev("square_eq1", "rmse_m", "xyz")),
            fmt(*ev("square_mujoco_held_gains", "rmse_m", "xyz")),
            fmt(*mean_std([x[1] for x in rtf]), digits=1),
            fmt(*mean_std([x[0] for x in rtf]), digits=1),
            fmt(*mean_std([x["updates"] for x in reach]), digits=0),
            fmt(*mean_std([x["wall_s"] for x in reach]), digits=1),
        ]
        lines.append("| " + " | ".join(row) + " |")
    lines += [
        "",
        "Loss level: 1.2 × the worst final-episode total loss among the runs of that objective (every run reaches it); "
        "updates and wall time are counted from the start of training. Train RTF: simulated seconds per wall second, "
        "per worker (each episode's own rate) and in total (all workers together).",
        "",
    ]
    for objective, figs in figures.items():
        lines += [f"## Figures: {objective} objective", ""]
        for caption, name in figs:
            lines += [f"### {caption}", "", f"![{caption}]({name})", ""]
    lines += ["## Runs", ""]
    for r in runs:
        command = r.config.get("command") or ""
        lines.append(
            f"- `{r.path}`: {r.label}, objective {r.objective}, seed {r.seed}"
            + (f" — `{command}`" if command else "")
        )
    lines.append("")
    return "\n".join(lines)
