"""`mjpid matrix --controllers pid[,pid_band,RUN,online:RUN...] --scenarios all|NAME,...
--tasks square,figure_eight --seeds N --out DIR [--backend B[,B...]] [--workers W]
[--seconds S] [--engine mp|ray [--address ADDR]]`: every controller x task x scenario x
seed, in parallel over the machine's cores (mp) or as Ray tasks (ray; on a cluster the
files the controller specs name must be at the same path on every node).

Controllers are `make_controller` specs (names, checkpoints, `sb3:PATH`, ...), and
`online:RUN`: checkpoint RUN learning online during each episode (labelled "RUN
(online)"; plain RUN flies frozen weights).

Writes DIR/matrix.json (every run's metrics), DIR/matrix.md (mean +- std of the headline
cost per cell, crash counts, event metrics), DIR/matrix.png (heat map of the cost
relative to the first controller, and z / 3-D deviation traces around the scenario
events) and, when a scenario has events, DIR/gain_traces.png (gain multipliers K / K^s
and feed-forward around each event, `mjpid.viz.plots.plot_gain_traces`). Several backends
(`--backend mujoco,eq1`) give one such folder each, DIR/<backend>/. Seed s flies from a
random initial state (seed s) and seeds the scenario's draws.

One writer per folder, and resumable: a matrix holds DIR/.lock while it runs (a second
matrix into the folder is refused), appends each finished episode to DIR/episodes.jsonl
and, run again on the folder, flies only the episodes that log lacks (an episode is
known by its controller spec and the bytes of the file it names, task, scenario
definition, seed, backend and length). The results files are written atomically.

The headline cost of a run is `headline_cost_m` (the position RMSE with the first 3 s
after each waypoint jump left out; smooth references count whole). A crash reads as a
crash: a cell with runs that ended early is marked "✗ n/N crashed" (`CRASH_MARK`) in
matrix.md and drawn in `CRASH_COLOUR` in matrix.png, and shows only its own finished
runs' cost (none when all crashed), never another run's. matrix.json's cells keep, for
aggregates, cost_mean_m with an early end scored as the worst finished cost of its
(task, scenario) row, beside finished_cost_mean_m.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

from mjpid.errors import ConfigError

#: Around each event, the traces in the figure: from 2 s before to 8 s after (or the next
#: waypoint jump), s.
TRACE_WINDOW = (-2.0, 8.0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--controllers",
        default="pid",
        help="comma-separated controller specs ({controllers}, gains:FILE.json, checkpoints, "
        "sb3:PATH, module.path:factory, FILE.py:factory) "
        "or online:RUN (checkpoint RUN learning online); the first is the reference of the "
        "relative cost (default: %(default)s)",
    )
    parser.add_argument(
        "--scenarios",
        default="all",
        help="'all' (every preset but randomized) or comma-separated presets, '+' "
        "compositions or JSON files (default: %(default)s)",
    )
    parser.add_argument(
        "--tasks", default="square,figure_eight", help="comma-separated (default: %(default)s)"
    )
    parser.add_argument("--seeds", type=int, default=3, help="seeds per cell (default: 3)")
    parser.add_argument(
        "--backend",
        default="mujoco",
        help="plant, or several comma-separated (one output folder each, DIR/<backend>/) "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--seconds", type=float, help="episode length, s (default: each task's own)"
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="parallel processes (default: the machine's cores, %(default)s)",
    )
    parser.add_argument(
        "--engine",
        choices=("mp", "ray"),
        default="mp",
        help="run the episodes in processes of this machine (mp) or as Ray tasks, one CPU "
        "each (ray; needs mjpid[ray]; --workers is then Ray's to choose) (default: %(default)s)",
    )
    parser.add_argument(
        "--address",
        metavar="ADDR",
        help="Ray cluster to join (with --engine ray; default: a local Ray instance)",
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")


def _split(text: str) -> list[str]:
    return [p.strip() for p in text.split(",") if p.strip()]


def run(args: argparse.Namespace) -> int:
    if args.seeds < 1:
        raise ConfigError(f"--seeds must be >= 1, got {args.seeds}")
    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    from mjpid.files import check_output_dir
    from mjpid.learning.ray_engine import check_engine

    check_engine(args.engine, args.address)

    backends = _split(args.backend)
    controllers, scenarios, tasks = _plan_all(
        _split(args.controllers), _split(args.scenarios), _split(args.tasks), backends, args.seconds
    )
    check_output_dir(args.out, "--out")  # bad input first, then the folder, then the work
    summaries = run_matrices(
        controllers=controllers,
        scenarios=scenarios,
        tasks=tasks,
        seeds=args.seeds,
        out=args.out,
        backends=backends,
        seconds=args.seconds,
        workers=args.workers,
        progress=True,
        engine=args.engine,
        address=args.address,
    )
    for backend, summary in summaries.items():
        if len(summaries) > 1:
            print(f"\n## backend {backend}\n")
        print(summary)
    return 0


def _plan_all(controllers, scenarios, tasks, backends, seconds):
    """`plan_matrix` for several backends (each checked, named once)."""
    from mjpid.sim.physics import BACKENDS

    if not backends:
        raise ConfigError("--backend needs at least one entry")
    if len(set(backends)) != len(backends):
        raise ConfigError(f"--backend names a backend twice: {','.join(backends)}")
    for b in backends:
        if b not in BACKENDS:
            raise ConfigError(f"unknown backend '{b}'; choose from: {', '.join(BACKENDS)}")
    return plan_matrix(controllers, scenarios, tasks, backends[0], seconds)


def matrix_folder(out: str | Path, backend: str, backends: list[str]) -> Path:
    """Where the matrix of `backend` goes: OUT itself for one backend, OUT/<backend> else."""
    return Path(out) if len(backends) == 1 else Path(out) / backend


def run_matrices(
    *,
    backends: list[str],
    out: str | Path,
    engine: str = "mp",
    address: str | None = None,
    **kwargs,
) -> dict[str, str]:
    """`run_matrix` once per backend, into `matrix_folder`; backend -> markdown summary.
    engine "ray": the episodes as Ray tasks, Ray connected to `address` (None: the open
    connection, or a local instance) for all the backends."""
    from mjpid.learning.ray_engine import session

    with session(engine, address):
        return {
            b: run_matrix(backend=b, out=matrix_folder(out, b, backends), engine=engine, **kwargs)
            for b in backends
        }


# ------------------------------------------------------------------------------------
ONLINE_PREFIX = "online:"


def parse_controller(controller: str) -> tuple[str, bool]:
    """(the `make_controller` spec, online) of a matrix controller: `online:RUN` flies
    checkpoint RUN learning online, anything else as `make_controller` builds it."""
    if controller.startswith(ONLINE_PREFIX):
        return controller[len(ONLINE_PREFIX) :], True
    return controller, False


def controller_label(controller: str) -> str:
    """A short name for tables: names stay, files give their name (without a .json
    suffix), plug-ins "module:factory" (the module's last part, a file's stem),
    `online:RUN` gives "RUN (online)"."""
    spec, online = parse_controller(controller)
    if online:
        return f"{controller_label(spec)} (online)"

    from mjpid.apps.controllers import is_named, is_plugin_spec

    if is_named(spec):
        return spec
    if is_plugin_spec(spec):  # module.path:factory -> path:factory, FILE.py:f -> FILE:f
        module, factory = spec.rsplit(":", 1)
        stem = Path(module).stem if module.endswith(".py") else module.rsplit(".", 1)[-1]
        return f"{stem}:{factory}"
    path = spec.split(":", 1)[1] if ":" in spec else spec  # sb3:PATH, gains:FILE
    name = Path(path).name
    return name[: -len(".json")] if name.endswith(".json") else name


def _static_gains(ctrl, params):
    """K^s, (Kp, Ki, Kd) per axis (roll, pitch, yaw, z), shape=(4, 3): the static design a
    controller scales; a controller that records none scales the committed static PID."""
    import numpy as np

    from mjpid.control import CascadePID

    gains = getattr(ctrl, "static_gains", None)
    if gains is None:
        gains = CascadePID(params).static_gains
    return np.asarray(gains, dtype=float)


def _one_thread() -> None:
    """Worker start-up: one torch/OpenMP thread per process (the pool already fills the
    cores; two intra-op threads per worker made an online-learning episode take 2.6x the
    CPU time and 3.5x the wall time on 2 cores). Read by torch when a job imports it."""
    os.environ["OMP_NUM_THREADS"] = "1"


def _numpy_scalar(value):
    """JSON for the numpy scalars a row may hold."""
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON: {type(value).__name__}")


def _cell_of(job_or_row: dict) -> tuple:
    """(task, scenario, controller, seed): which episode of one matrix a job or its row is."""
    return tuple(job_or_row[k] for k in ("task", "scenario", "controller", "seed"))


def _run_job(job: dict) -> dict:
    """One episode (in a worker process): its compact metrics, and traces for events."""
    import numpy as np

    from mjpid.apps.controllers import make_controller
    from mjpid.apps.evaluate import evaluate

    spec, online = parse_controller(job["controller"])
    built = {}

    def build(params, dt):
        built["ctrl"] = make_controller(spec, params, dt, online=online, seed=job["seed"])
        built["params"] = params
        return built["ctrl"]

    result, episode = evaluate(
        task=job["task"],
        controller=build,
        backend=job["backend"],
        seed=job["seed"],
        seconds=job["seconds"],
        random_init=True,
        scenario=job["scenario"],
    )
    keep = (
        "headline_cost_m",
        "settled_rmse_m",
        "rmse_m",
        "steady_state_error_m",
        "events",
        "terminated",
        "crashed",
        "termination",
        "seconds",
        "max_tilt_deg",
        "control_effort",
        "saturation_frac",
        "wall_s",
    )
    row = {k: job[k] for k in ("controller", "task", "scenario", "seed")}
    row["label"] = controller_label(job["controller"])
    row["learning"] = "online" if online else "frozen"
    row.update({k: result[k] for k in keep})
    row["max_overshoot_pct"] = result["step_response"]["max_overshoot_pct"]
    # the waypoint jumps only: a random start's jump of a few cm gives thousands of %
    jumps = [s["overshoot_pct"] for s in result["step_response"]["steps"] if s["time_s"] > 0]
    row["waypoint_overshoot_pct"] = max(jumps) if jumps else None
    if result["events"] and job["seed"] == job["trace_seed"]:
        traj = episode.trajectory
        err = traj.reference_position - traj.position
        static = _static_gains(built["ctrl"], built["params"])
        with np.errstate(divide="ignore", invalid="ignore"):
            mult = np.where(static != 0, traj.gains / static, 1.0)  # K / K^s
        ff = traj.feedforward  # per axis (zeros for controllers without one)
        ff = np.zeros((len(traj), 4)) if ff is None else ff
        traces = []
        for e in result["events"]:
            t0 = e["time_s"]
            end = t0 + min(TRACE_WINDOW[1], e["window_s"])  # not into the next waypoint jump
            w = (traj.time >= t0 + TRACE_WINDOW[0]) & (traj.time < end)
            sl = np.nonzero(w)[0][::5]  # 20 Hz is plenty for a figure
            traces.append(
                {
                    "time_s": (traj.time[sl] - t0).tolist(),
                    "z_err_m": err[sl, 2].tolist(),
                    "dist_m": np.linalg.norm(err[sl], axis=1).tolist(),
                    "kind": e["kind"],
                    "event_time_s": t0,
                    "gain_multiplier": mult[sl].tolist(),
                    "feedforward": ff[sl].tolist(),
                }
            )
        row["traces"] = traces
    return row


#: The log of finished episodes in a matrix folder: one JSON line {"key", "row"} each.
EPISODES_NAME = "episodes.jsonl"


def _controller_file(spec: str) -> Path | None:
    """The file a controller spec names (a checkpoint, gains or sb3 file), if any."""
    spec, _ = parse_controller(spec)
    path = Path(spec.split(":", 1)[1] if ":" in spec else spec)
    if path.is_dir():
        path = path / "checkpoint.pt"
    return path if path.is_file() else None


def episode_key(job: dict) -> str:
    """What identifies one episode of the matrix (a cell: controller x task x scenario x
    seed, on a backend, for a length): a digest of the job, the scenario's definition
    and the bytes of the file the controller spec names (a retrained checkpoint is a new
    controller)."""
    import hashlib
    import json

    from mjpid.tasks.scenarios import get_scenario

    file = _controller_file(job["controller"])
    identity = {
        **job,
        "scenario_definition": get_scenario(job["scenario"]).to_dict(),
        "controller_sha256": None
        if file is None
        else hashlib.sha256(file.read_bytes()).hexdigest(),
    }
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()


def read_episodes(folder: str | Path) -> dict[str, dict]:
    """The episodes a matrix folder's log holds: key -> row (a line torn by a crash is
    dropped; `read_metrics_log` refuses any other broken line)."""
    from mjpid.learning.run_folder import read_metrics_log

    return {
        r["key"]: r["row"]
        for r in read_metrics_log(Path(folder) / EPISODES_NAME)
        if isinstance(r.get("key"), str) and isinstance(r.get("row"), dict)
    }


def _cut_torn_line(log: Path) -> None:
    """Drop a last line a crash cut short (atomically), so the next one starts a line."""
    from mjpid.files import atomic_write_bytes, writing

    try:
        raw = log.read_bytes()
    except FileNotFoundError:
        return
    if raw and not raw.endswith(b"\n"):
        with writing(log):
            atomic_write_bytes(log, raw[: raw.rfind(b"\n") + 1])


def run_matrix(
    *,
    controllers: list[str],
    scenarios: list[str],
    tasks: list[str],
    seeds: int,
    out: str | Path,
    backend: str = "mujoco",
    seconds: float | None = None,
    workers: int = 1,
    progress: bool = False,
    engine: str = "mp",
) -> str:
    """Fly every combination, write matrix.json, matrix.md, matrix.png into `out`; returns
    the markdown table. engine "mp": a pool of `workers` processes; "ray": Ray tasks (Ray
    connected), the same episodes, the same rows. Holds `out` as its one writer; the
    episodes its log (`EPISODES_NAME`) already holds are not flown again."""
    from mjpid.files import one_writer

    controllers, scenarios, tasks = plan_matrix(controllers, scenarios, tasks, backend, seconds)
    with one_writer(out, "mjpid matrix"):
        return _run_matrix(
            controllers=controllers, scenarios=scenarios, tasks=tasks, seeds=seeds,
            out=Path(out), backend=backend, seconds=seconds, workers=workers,
            progress=progress, engine=engine,
        )  # fmt: skip


def _run_matrix(
    *, controllers, scenarios, tasks, seeds, out: Path, backend, seconds, workers, progress, engine
) -> str:
    import json
    import multiprocessing

    from mjpid.files import write_json, write_text, writing
    from mjpid.tasks.scenarios import get_scenario

    labels = [controller_label(c) for c in controllers]

    jobs = [
        {
            "controller": c,
            "task": t,
            "scenario": s,
            "seed": seed,
            "backend": backend,
            "seconds": seconds,
            "trace_seed": 0,
        }
        for t in tasks
        for s in scenarios
        for c in controllers
        for seed in range(seeds)
    ]
    keys = {_cell_of(j): episode_key(j) for j in jobs}
    log = out / EPISODES_NAME
    _cut_torn_line(log)
    done = read_episodes(out)
    rows = [done[k] for k in keys.values() if k in done]
    pending = [j for j in jobs if keys[_cell_of(j)] not in done]
    if rows and progress:
        print(
            f"{len(rows)} of {len(jobs)} episodes already flown ({out / EPISODES_NAME})",
            file=sys.stderr,
        )
    t0 = time.perf_counter()

    def arrived(row: dict) -> None:
        # Logged as it arrives (the parent is the log's one writer): a stopped matrix
        # keeps every episode it finished.
        # NaN stays NaN (Python's json reads it back), so a resumed matrix sums the same rows.
        line = json.dumps({"key": keys[_cell_of(row)], "row": row}, default=_numpy_scalar)
        with writing(log), log.open("a") as f:
            f.write(line + "\n")
        rows.append(row)
        if progress:
            print(
                f"\r[{len(rows)}/{len(jobs)}] {time.perf_counter() - t0:.0f} s",
                end="",
                file=sys.stderr,
                flush=True,
            )

    if pending and engine == "ray":
        from mjpid.learning.ray_engine import map_tasks

        map_tasks(_run_job, pending, on_result=lambda k, row: arrived(row))
    elif pending:
        # spawn: MuJoCo and torch state must not be forked mid-flight.
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(processes=min(workers, len(pending)), initializer=_one_thread) as pool:
            for row in pool.imap_unordered(_run_job, pending):
                arrived(row)
    if progress:
        print(file=sys.stderr)
    order = {cell: n for n, cell in enumerate(keys)}
    rows.sort(key=lambda r: order[_cell_of(r)])
    cells = summarize(rows, labels, tasks, scenarios)
    write_json(
        out / "matrix.json",
        {
            "controllers": controllers,
            "labels": labels,
            "tasks": tasks,
            "scenarios": scenarios,
            "scenario_definitions": {s: get_scenario(s).to_dict() for s in scenarios},
            "seeds": seeds,
            "backend": backend,
            "seconds": seconds,
            "wall_s": time.perf_counter() - t0,
            "workers": workers,
            "cells": cells,
            "runs": rows,
        },
    )
    table = markdown(cells, labels, tasks, scenarios, seeds)
    write_text(out / "matrix.md", table)
    plot_matrix(cells, rows, labels, tasks, scenarios, out / "matrix.png")
    written = [out / "matrix.json", out / "matrix.md", out / "matrix.png"]
    panels = gain_trace_panels(rows, labels, tasks[0])
    if panels:
        from mjpid.viz.plots import plot_gain_traces

        plot_gain_traces(panels, out / "gain_traces.png", title=f"{tasks[0]}, {backend}")
        written.append(out / "gain_traces.png")
    return table + "\nwrote " + ", ".join(str(p) for p in written)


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


def plan_matrix(
    controllers: list[str],
    scenarios: list[str],
    tasks: list[str],
    backend: str,
    seconds: float | None,
) -> tuple[list[str], list[str], list[str]]:
    """Check the matrix's inputs (one-line `ConfigError`s); expand --scenarios all."""
    from mjpid.errors import ConfigError
    from mjpid.sim.physics import BACKENDS
    from mjpid.tasks import task_names
    from mjpid.tasks.scenarios import EVALUATION_PRESETS, get_scenario

    if scenarios == ["all"]:
        scenarios = list(EVALUATION_PRESETS)
    if not controllers or not scenarios or not tasks:
        raise ConfigError("--controllers, --scenarios and --tasks each need at least one entry")
    for s in scenarios:
        get_scenario(s)  # refuse a bad name before starting anything
    for t in tasks:
        if t not in task_names():
            raise ConfigError(f"unknown task '{t}'; choose from: {', '.join(task_names())}")
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend '{backend}'; choose from: {', '.join(BACKENDS)}")
    if seconds is not None and not seconds > 0:
        raise ConfigError(f"--seconds must be positive, got {seconds:g}")
    _check_controllers(controllers)
    labels = [controller_label(c) for c in controllers]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"controllers need distinct names, got {', '.join(labels)}")
    return controllers, scenarios, tasks


def _check_controllers(controllers: list[str]) -> None:
    """Build each controller once (on the bundled vehicle) so that a bad spec is refused,
    by `make_controller`'s own message, before anything is flown."""
    from mjpid.apps.controllers import make_controller
    from mjpid.paths import DEFAULT_SCENE
    from mjpid.sim.vehicle import load_model
    from mjpid.tasks.quadrotor import DEFAULT_CONTROL_TIMESTEP

    params = load_model(DEFAULT_SCENE)[1]
    for c in controllers:
        spec, online = parse_controller(c)
        make_controller(spec, params, DEFAULT_CONTROL_TIMESTEP, online=online)


def _mean_std(values: list[float]) -> tuple[float, float]:
    n = len(values)
    mean = sum(values) / n
    return mean, math.sqrt(sum((v - mean) ** 2 for v in values) / n)


def summarize(rows: list[dict], labels: list[str], tasks, scenarios) -> list[dict]:
    """Per (task, scenario, controller): mean and std of the headline cost with early ends
    scored as the worst finished cost of the row (cost_*; for aggregates that need a
    number), the same over the cell's own finished runs only (finished_cost_*; None
    when none finished: what the tables show), early-end count, event metrics."""
    cells = []
    for t in tasks:
        for s in scenarios:
            row = [r for r in rows if r["task"] == t and r["scenario"] == s]
            finished = [r["headline_cost_m"] for r in row if not r["terminated"]]
            worst = max(finished) if finished else max(r["headline_cost_m"] for r in row)
            for label in labels:
                runs = [r for r in row if r["label"] == label]
                costs = [worst if r["terminated"] else r["headline_cost_m"] for r in runs]
                mean, std = _mean_std(costs)
                own = [r["headline_cost_m"] for r in runs if not r["terminated"]]
                own_mean, own_std = _mean_std(own) if own else (None, None)
                cell = {
                    "task": t,
                    "scenario": s,
                    "label": label,
                    "runs": len(runs),
                    "terminated": sum(r["terminated"] for r in runs),
                    "cost_mean_m": mean,
                    "cost_std_m": std,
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


def crash_mark(cell: dict) -> str:
    """'✗ n/N crashed' for a cell with runs that ended early, '' else."""
    n = cell["terminated"]
    return f"{CRASH_MARK} {n}/{cell['runs']} crashed" if n else ""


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
    ncols = 1 + len(event_scenarios)
    fig, axes = plt.subplots(
        2 if event_scenarios else 1,
        ncols,
        figsize=(4 + 4.5 * len(event_scenarios), 0.35 * len(names) + 2.5),
        squeeze=False,
    )
    ax = axes[0, 0]
    ax.set_facecolor("#d9d9d9")  # no ratio (the reference crashed): light grey
    im = ax.imshow(np.log2(rel), cmap="RdYlGn_r", vmin=-1, vmax=1, aspect="auto")
    ax.imshow(  # crashed cells on top, in a colour of their own, off the cost scale
        np.where(crashed, 1.0, np.nan), cmap=ListedColormap([CRASH_COLOUR]), aspect="auto"
    )
    ax.set_xticks(range(len(labels)), labels, rotation=30, ha="right")
    ax.set_yticks(range(len(names)), names, fontsize=7)
    for i, (t, s) in enumerate(pairs):
        for j, label in enumerate(labels):
            c = _cell(cells, t, s, label)
            if c["terminated"]:
                text, colour = f"{CRASH_MARK} {c['terminated']}/{c['runs']}", "white"
            elif np.isnan(rel[i, j]):
                text, colour = f"ref {CRASH_MARK}", "black"
            else:
                text, colour = f"{rel[i, j]:.2f}", "black"
            ax.text(j, i, text, ha="center", va="center", fontsize=7, color=colour)
    ax.set_title(f"headline cost / {ref}'s ({CRASH_MARK} n/N, purple: n of N runs crashed)")
    fig.colorbar(im, ax=ax, label="log2 ratio")
    if event_scenarios:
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
        axes[0, k].legend(fontsize=7)
    from mjpid.files import atomic_savefig

    fig.tight_layout()
    try:
        atomic_savefig(fig, path, dpi=110)
    finally:
        plt.close(fig)
