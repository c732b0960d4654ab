"""Flying a matrix: every controller x task x scenario x seed, in parallel over the
machine's cores (mp) or as Ray tasks (ray), behind `mjpid matrix` and `mjpid benchmark`;
the planning is `matrix_plan`'s, the episode log `matrix_log`'s, the results files
`matrix_write`'s.

Controllers are `make_controller` specs (names, checkpoints, `sb3:PATH`, ...), and
`online:RUN`: checkpoint RUN learning online during each episode (labelled "RUN
(online)"; plain RUN flies frozen weights).

Batched (the default; `batch=False`, `mjpid matrix --no-batch`: every episode alone): the
episodes of a `batchable` controller (built-in names, gains files, frozen checkpoints)
fly in work units of up to `MAX_BATCH` (`plan_units`: per controller x task, its
scenarios x seeds), each unit one `BatchedTrackingEnv` stepped in lockstep with the
controllers the single path builds made one (`mjpid.learning.frozen.batch_of`: a frozen
checkpoint as one agent over E, the plain static PID as the batched cascade, any other
one scalar controller per environment, `ControllerRows`), in the same pool; the rest
one episode per job as before. A vehicle of a batch flies the episode it flies alone (its seed's start and
scenario draws, its own controller), so the rows are the same, bit for bit in
`tests/test_matrix_batched.py`, except `wall_s`, a batch's wall time shared equally by
its episodes.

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
runs' cost (none when all crashed), never another run's; so do matrix.json's cells
(finished_cost_mean_m, beside the count that ended early).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from mjpid.apps.matrix_log import EPISODES_NAME, cut_torn_line, episode_key, read_episodes
from mjpid.apps.matrix_plan import controller_label, parse_controller, plan_matrix
from mjpid.apps.matrix_write import gain_trace_panels, markdown, plot_matrix, summarize

#: Around each event, the traces in the figure: from 2 s before to 8 s after (or the next
#: waypoint jump), s.
TRACE_WINDOW = (-2.0, 8.0)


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


def _static_gains(ctrl, params):
    """K^s, (Kp, Ki, Kd) per axis (roll, pitch, yaw, z), shape=(4, 3): the static design a
    controller scales; a controller that records none scales the committed static PID."""
    import numpy as np

    from mjpid.control import CascadePID

    gains = getattr(ctrl, "static_gains", None)
    if gains is None:
        gains = CascadePID(params).static_gains
    return np.asarray(gains, dtype=float)


def _worker_start() -> None:
    """Worker start-up: one torch/OpenMP thread per process (the pool already fills the
    cores; two intra-op threads per worker made an online-learning episode take 2.6x the
    CPU time and 3.5x the wall time on 2 cores; read by torch when a job imports it), and
    Ctrl-C left to the parent, which stops the pool."""
    from mjpid.stopping import ignore_interrupts

    os.environ["OMP_NUM_THREADS"] = "1"
    ignore_interrupts()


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
    return _episode_row(job, result, episode, _static_gains(built["ctrl"], built["params"]))


def batchable(controller: str) -> bool:
    """Whether the matrix flies this controller spec's episodes in batches (`_run_batch`):
    the built-in controllers, gains files and frozen checkpoints. Online learning, sb3
    policies and plug-ins (whose state is theirs to keep) fly one episode per job
    (`_run_job`)."""
    from mjpid.apps.controllers import (
        CONTROLLER_NAMES,
        installed_controllers,
        is_plugin_spec,
        shipped_checkpoints,
    )

    spec, online = parse_controller(controller)
    if online or spec.startswith("sb3:"):
        return False
    if spec in CONTROLLER_NAMES or spec.startswith("gains:") or spec in shipped_checkpoints():
        return True
    # what is left: a checkpoint path, or a plug-in's spec or name
    return not (":" in spec or is_plugin_spec(spec) or spec in installed_controllers())


def _run_batch(jobs: list[dict]) -> list[dict]:
    """The episodes of `jobs` (one controller, task, backend and length; any scenarios
    and seeds) flown together on one batched plant (in a worker process): the rows
    `_run_job` gives for each, in order. Each vehicle is the single episode's (its seed's
    initial state and scenario draws, `BatchedTrackingEnv`), each controller the one
    `_run_job` builds, the E of them one batched controller (`batch_of`)."""
    from mjpid.apps.controllers import make_controller
    from mjpid.eval.metrics import episode_metrics
    from mjpid.eval.rollout import run_batch
    from mjpid.learning.frozen import batch_of
    from mjpid.tasks.batched import BatchedTrackingEnv

    first = jobs[0]
    spec, online = parse_controller(first["controller"])
    options = {"random_init": True}
    if first["seconds"] is not None:
        options["time_limit"] = first["seconds"]
    env = BatchedTrackingEnv(
        first["task"],
        len(jobs),
        backend=first["backend"],
        seeds=[j["seed"] for j in jobs],
        scenarios=[j["scenario"] for j in jobs],
        nthread=0,  # the pool fills the cores
        **options,
    )
    try:
        params, dt = env.params, env.control_timestep
        ctrls = [make_controller(spec, params, dt, online=online, seed=j["seed"]) for j in jobs]
        episodes = run_batch(env, batch_of(ctrls, params, dt))
        rows = []
        for i, (job, episode) in enumerate(zip(jobs, episodes, strict=True)):
            events = env.episode_scenarios[i].events
            result = episode_metrics(episode, env.task.reference, params.hover_thrust, events)
            rows.append(_episode_row(job, result, episode, _static_gains(ctrls[i], params)))
        return rows
    finally:
        env.close()


def _episode_row(job: dict, result: dict, episode, static_gains) -> dict:
    """A matrix row (the log's and matrix.json's) of one flown episode, whichever way it
    was flown: its compact metrics from `result` (`episode_metrics`' dict), and for the
    trace seed's episodes with events, the traces around each event (K / K^s against
    `static_gains`, shape=(4, 3))."""
    import numpy as np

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
    _, online = parse_controller(job["controller"])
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
        static = static_gains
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
    batch: bool = True,
) -> str:
    """Fly every combination, write matrix.json, matrix.md, matrix.png into `out`; returns
    the markdown table. engine "mp": a pool of `workers` processes; "ray": Ray tasks (Ray
    connected), the same episodes, the same rows. batch: fly the episodes of `batchable`
    controllers in batches (`plan_units`; the same rows, faster), else every episode
    alone. Holds `out` as its one writer; the episodes its log (`EPISODES_NAME`) already
    holds are not flown again."""
    from mjpid.files import one_writer

    controllers, scenarios, tasks = plan_matrix(controllers, scenarios, tasks, backend, seconds)
    with one_writer(out, "mjpid matrix"):
        return _run_matrix(
            controllers=controllers, scenarios=scenarios, tasks=tasks, seeds=seeds,
            out=Path(out), backend=backend, seconds=seconds, workers=workers,
            progress=progress, engine=engine, batch=batch,
        )  # fmt: skip


#: The most episodes one batch flies: larger batches gain little (the per-vehicle Python
#: of the task and controllers dominates), log their rows later and hold more recorded
#: steps (a 100 s episode: about 3 MB per environment).
MAX_BATCH = 32


def plan_units(jobs: list[dict], workers: int, batch: bool = True) -> list[list[dict]]:
    """The matrix's work units, largest first: the jobs of each batchable controller and
    task (all their scenarios and seeds) in batches of at most `MAX_BATCH`, split further
    so that there are at least `workers` units where the jobs allow, and every other job
    alone (a unit of one, `_run_job`)."""
    import math

    groups: dict[tuple, list[dict]] = {}
    alone = []
    together = {c: batch and batchable(c) for c in {j["controller"] for j in jobs}}
    for j in jobs:
        if together[j["controller"]]:
            groups.setdefault((j["controller"], j["task"]), []).append(j)
        else:
            alone.append([j])
    batched = sum(len(g) for g in groups.values())
    size = max(1, min(MAX_BATCH, math.ceil(batched / max(1, workers - len(alone)))))
    units = []
    for group in groups.values():
        parts = math.ceil(len(group) / size)
        step = math.ceil(len(group) / parts)
        units += [group[k : k + step] for k in range(0, len(group), step)]
    return sorted(units, key=len, reverse=True) + alone


def _run_unit(unit: list[dict]) -> list[dict]:
    """A work unit's rows (in a worker process): a batch (`_run_batch`) or one job."""
    if len(unit) == 1 and not batchable(unit[0]["controller"]):
        return [_run_job(unit[0])]
    return _run_batch(unit)


def _run_matrix(
    *,
    controllers,
    scenarios,
    tasks,
    seeds,
    out: Path,
    backend,
    seconds,
    workers,
    progress,
    engine,
    batch,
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
    cut_torn_line(log)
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

    # A unit's rows arrive together when it has finished: a stopped batch logs nothing.
    units = plan_units(pending, workers, batch)
    if units and engine == "ray":
        from mjpid.learning.ray_engine import map_tasks

        def arrived_unit(k: int, unit_rows: list[dict]) -> None:
            for row in unit_rows:
                arrived(row)

        map_tasks(_run_unit, units, on_result=arrived_unit)
    elif units:
        # spawn: MuJoCo and torch state must not be forked mid-flight.
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(processes=min(workers, len(units)), initializer=_worker_start) as pool:
            for unit_rows in pool.imap_unordered(_run_unit, units):
                for row in unit_rows:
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
            "batched": batch,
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
