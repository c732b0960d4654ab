"""`mjpid train`: set up (or resume) a run folder, run A3C or A2C, save on the way out.

DIR/config.json    everything needed to rerun (train config, static PID design, command),
                   marked "format": "mjpid-run"
DIR/metrics.jsonl  one line per finished episode: episode, worker, namespaced metrics
DIR/checkpoint.pt  nets, optimiser, progress; written atomically every N episodes, at
                   the end, on Ctrl-C, SIGTERM or SIGHUP and when a worker fails (once
                   at least one episode is done)
DIR/.lock          held (flock) by the one train writing the folder
DIR/best.pt        with validate_every: the best-on-validation weights (mjpid.learning.validation)
DIR/stopped.json   why the run ended: its budget, or the validation plateau

A3C runs on the `mp` engine (mjpid.learning.a3c) or on Ray (mjpid.learning.ray_engine);
`train_runs` trains a sweep of runs in turn or as Ray tasks.

On resume the log is cut back to the checkpoint's episodes, so episodes are 1..N, each
once, however the last run ended. A run that ended before its first checkpoint leaves a
folder that a fresh start or --resume begins again from episode 0.
"""

from __future__ import annotations

import dataclasses
import functools
import platform
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import torch

from mjpid.control import CascadeDesign
from mjpid.errors import CheckpointError, ConfigError
from mjpid.files import write_json
from mjpid.learning.a2c import train_a2c
from mjpid.learning.a3c import make_shared_optimizer, train_a3c
from mjpid.learning.checkpoint import load_checkpoint, nets_from_checkpoint
from mjpid.learning.config import TrainConfig, usable_cpus
from mjpid.learning.episodes import Stopped
from mjpid.learning.lr_schedule import set_learning_rates
from mjpid.learning.nets import AgentNets
from mjpid.learning.optim import make_optimizer
from mjpid.learning.ray_engine import (
    DEFAULT_MAX_RESTARTS,
    check_engine,
    map_tasks,
    session,
    train_ray,
)
from mjpid.learning.run_folder import Progress, RunFolder, RunState, make_env
from mjpid.learning.validation import Validator
from mjpid.tasks.quadrotor import DEFAULT_CONTROL_TIMESTEP

#: Config fields a resumed run may change (the rest must match the checkpoint).
RESUMABLE_CHANGES = (
    "episodes",
    "checkpoint_every",
    "validate_every",
    "plateau_min_steps",
    "plateau_fraction",
    "plateau_tolerance",
)
#: Signals that stop a run: save, then exit with 128 + the signal. They set a flag that
#: the trainers read between episodes and updates, so the episode count, the metrics log
#: and the checkpoint never disagree (an exception raised mid-bookkeeping could leave a
#: checkpoint counting an episode the log lacks).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Interrupted(Exception):
    """Ctrl-C, SIGTERM or SIGHUP: the run was saved (if it had an episode) and can go on."""

    def __init__(self, signum: int, episodes: int, path: Path, saved: bool):
        name = signal.Signals(signum).name
        if saved:
            text = f"interrupted by {name}; saved {path} at episode {episodes} (continue with --resume)"
        else:
            text = (
                f"interrupted by {name} before the first episode ended; nothing saved "
                f"({path.parent} can be started again)"
            )
        super().__init__(text)
        self.episodes = episodes
        self.exit_code = 128 + signum
        """The shell's convention for a process ended by `signum`."""


class _StopSignals:
    """While active, SIGINT, SIGTERM and SIGHUP set `received` (read through `__call__`,
    the trainers' should_stop) instead of interrupting wherever the process is. A second
    Ctrl-C while stopping raises KeyboardInterrupt at once. Only the main thread can
    install handlers; elsewhere the signals keep their handlers."""

    def __init__(self):
        self.received: int | None = None
        self._previous: dict = {}

    def __call__(self) -> bool:
        return self.received is not None

    def _handle(self, signum, frame) -> None:
        if signum == signal.SIGINT and self.received is not None:
            raise KeyboardInterrupt  # asked twice: stop now
        self.received = signum

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in STOP_SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def _check_resumable(saved: TrainConfig, wanted: TrainConfig, path: Path) -> None:
    a, b = saved.to_dict(), wanted.to_dict()
    for key in RESUMABLE_CHANGES:
        a.pop(key), b.pop(key)
    diffs = sorted(k for k in a if a[k] != b[k])
    if diffs:
        detail = ", ".join(f"{k}: {a[k]!r} in the checkpoint, {b[k]!r} now" for k in diffs)
        raise CheckpointError(f"{path} was made with a different config ({detail})")


def saved_config(out: str | Path) -> TrainConfig:
    """The config of the run in `out` (its checkpoint's, or, before the first checkpoint,
    its config.json's): what --resume continues with."""
    run = RunFolder(out)
    problem = run.foreign()
    if problem:
        raise ConfigError(problem)
    if run.checkpoint_path.exists():
        return load_checkpoint(run.checkpoint_path)["config"]
    saved = run.saved_train_config()
    if saved is None:
        raise CheckpointError(f"nothing to resume: {run.path} holds no mjpid run")
    return TrainConfig.from_dict(saved)


def prepare(
    config: TrainConfig, out: str | Path, *, resume: bool, command: str = ""
) -> tuple[RunFolder, RunState, list[str]]:
    """Validate the config, lock and create or resume the run folder, build nets and
    optimiser. Returns the folder (locked: the caller unlocks it), the state, and notes
    for the user."""
    run = RunFolder(out)
    make_env(config, seed=config.seed)  # fails fast (one line) on a bad task, backend or model
    problem = run.foreign()  # checked before creating anything, and again under the lock
    if problem:
        raise ConfigError(problem)
    run.lock()
    try:
        return _prepare_locked(run, config, resume=resume, command=command)
    except BaseException:
        run.unlock()
        raise


def _prepare_locked(
    run: RunFolder, config: TrainConfig, *, resume: bool, command: str
) -> tuple[RunFolder, RunState, list[str]]:
    problem = run.foreign()
    if problem:
        raise ConfigError(problem)
    notes = []
    payload = None
    if run.checkpoint_path.exists():
        if not resume:
            raise ConfigError(
                f"{run.path} already holds a run; pass --resume to continue it, or choose another --out"
            )
        payload = load_checkpoint(run.checkpoint_path)
        _check_resumable(payload["config"], config, run.checkpoint_path)
    elif resume:
        if not run.is_mjpid():
            raise CheckpointError(f"nothing to resume: {run.path} holds no mjpid run")
        notes.append(f"{run.path} has no checkpoint yet: starting from episode 0")

    torch.manual_seed(config.seed)
    if payload is not None:
        design = payload["design"]
        nets = nets_from_checkpoint(payload, run.checkpoint_path)
    else:
        design = CascadeDesign.load()
        nets = AgentNets.for_config(config.agent)
    optimizer = (
        make_shared_optimizer(nets, config)
        if config.algo == "a3c"
        else make_optimizer(nets, config.agent)
    )
    state = RunState(config=config, design=design, nets=nets, optimizer=optimizer)
    if payload is not None:
        if payload["optimizer"] is not None:
            try:
                optimizer.load_state_dict(payload["optimizer"])
            except (ValueError, KeyError, RuntimeError, TypeError) as exc:
                raise CheckpointError(
                    f"{run.checkpoint_path}: optimiser state does not fit: {exc}"
                ) from None
        progress = payload["progress"]
        state.episodes = state.last_checkpoint = progress["episodes"]
        state.updates = progress["updates"]
        state.wall_s = float(progress["wall_s"])
        state.sim_seconds = float(progress.get("sim_seconds", 0.0))
        if state.episodes >= config.episodes:
            raise ConfigError(
                f"the run already has {state.episodes} episodes; ask for more with --episodes N (N > {state.episodes})"
            )
    dropped = run.cut_metrics(state.episodes)
    if dropped:
        notes.append(
            f"dropped {dropped} line(s) of {run.metrics_path} that no checkpoint holds "
            f"(past episode {state.episodes})"
        )
    run.write_config(
        config,
        design,
        {
            "command": command,
            "resumed_from_episode": state.episodes if payload is not None else None,
            "versions": {"python": platform.python_version(), "torch": torch.__version__},
        },
    )
    return run, state, notes


def train(
    config: TrainConfig,
    out: str | Path,
    *,
    resume: bool = False,
    progress: bool = True,
    command: str = "",
    engine: str = "mp",
    address: str | None = None,
    max_restarts: int = DEFAULT_MAX_RESTARTS,
    tensorboard: bool = False,
) -> RunState:
    """Train; returns the final state. Raises `Interrupted` on Ctrl-C, SIGTERM or SIGHUP
    (after saving). tensorboard: also write every metrics line as TensorBoard scalars in
    DIR/tensorboard (`mjpid.learning.tensorboard`; needs the optional extra).

    engine: "mp" (A3C workers as processes of this machine) or "ray" (A3C workers as Ray
    actors: `mjpid.learning.ray_engine`, connected to `address`, None for a local Ray
    instance or the connection already open; a lost worker is replaced up to
    `max_restarts` times). A2C runs in this process either way; "ray" refuses it.
    """
    check_engine(engine, address, config.algo)
    if max_restarts < 0:
        raise ConfigError(f"--max-restarts must be >= 0, got {max_restarts}")
    board = None
    if tensorboard:  # refuse a missing package before anything is written
        from mjpid.learning.tensorboard import ScalarLog

        ScalarLog.check()
    run, state, notes = prepare(config, out, resume=resume, command=command)
    if tensorboard:
        board = ScalarLog(run.path)
    cpus = max(usable_cpus(), config.workers)
    try:
        # Ray first: ray.init installs a SIGTERM handler; the stop signals' go over it.
        with session(engine, address, num_cpus=cpus), _StopSignals() as stop:
            try:
                for note in notes:
                    print(f"mjpid train: {note}", file=sys.stderr)
                _run(
                    run,
                    state,
                    config,
                    progress=progress,
                    should_stop=stop,
                    trainer=_trainer(config, engine, max_restarts),
                    board=board,
                )
            except (KeyboardInterrupt, Stopped):
                signum = stop.received or signal.SIGINT
                raise Interrupted(
                    signum, state.episodes, run.checkpoint_path, state.episodes > 0
                ) from None
    finally:
        if board is not None:
            board.close()
        run.unlock()
    return state


def _trainer(config: TrainConfig, engine: str, max_restarts: int):
    if config.algo == "a2c":
        return train_a2c
    if engine == "ray":
        return functools.partial(train_ray, max_restarts=max_restarts)
    return train_a3c


def _run(
    run: RunFolder,
    state: RunState,
    config: TrainConfig,
    *,
    progress,
    should_stop,
    trainer,
    board=None,
) -> None:
    """The trainer, with logging, and a checkpoint however it ends (once an episode is
    done: a run that never finished one leaves a folder that starts again from zero)."""
    session_start = time.perf_counter()
    bar = Progress(config.episodes, enabled=progress)
    t_run = state.wall_s
    validator = None
    if config.validate_every:
        validator = Validator(run.path, config, state.design)
        validator.resume(run.read_metrics())
    scheduled = bool(config.agent.lr_decay_steps or config.guard_factor)

    def guard_scale() -> float:
        return 1.0 if validator is None else validator.guard_scale

    def log(worker: int, metrics: dict) -> None:
        before = state.sim_seconds
        try:
            line = _line(worker, metrics)
            run.append_metrics(line)
        except BaseException:
            # The line was not written, so the checkpoint saved on the way out must not
            # count this episode (its weights keep the episode's updates): the log and
            # the checkpoint agree, and the run can resume.
            state.sim_seconds = before
            state.episodes -= 1
            raise
        if board is not None:
            board.write(line)
        bar.update(state.episodes, metrics)

    def _line(worker: int, metrics: dict) -> dict:
        state.sim_seconds += metrics["charts/sim_seconds"]
        steps = round(state.sim_seconds / DEFAULT_CONTROL_TIMESTEP)
        line = {
            "episode": state.episodes,
            "worker": worker,
            "algo": config.algo,
            "objective": config.agent.objective,
            "charts/updates_total": state.updates,
            "charts/env_steps_total": steps,
            "charts/sim_seconds_total": state.sim_seconds,
            **metrics,
        }
        if validator is not None:  # the one hook: validation, best.pt, guard, plateau rule
            line.update(validator.step(state, steps))
        if scheduled:  # for the next episode's updates
            state.lr_factor = set_learning_rates(
                state.optimizer, config.agent, steps, guard_scale()
            )
            line["charts/lr_factor"] = state.lr_factor
        line["charts/elapsed_s"] = t_run + (time.perf_counter() - session_start)
        return line

    def checkpoint() -> None:
        run.save(state, session_start)

    if scheduled:
        steps = round(state.sim_seconds / DEFAULT_CONTROL_TIMESTEP)
        state.lr_factor = set_learning_rates(state.optimizer, config.agent, steps, guard_scale())

    def stop() -> bool:
        return should_stop() or (validator is not None and validator.stop_reason is not None)

    try:
        trainer(state, log=log, checkpoint=checkpoint, should_stop=stop)
    except Stopped:
        if should_stop() or validator is None or validator.stop_reason is None:
            raise
        state.stop_reason = validator.stop_reason  # the plateau: a normal end
    finally:  # keep what was learned; an error or interruption still propagates
        if state.episodes > 0:
            checkpoint()
    if state.stop_reason is None:
        state.stop_reason = f"budget: {state.episodes} episodes"
    write_json(
        run.path / "stopped.json",
        {
            "reason": state.stop_reason,
            "episodes": state.episodes,
            "env_steps": round(state.sim_seconds / DEFAULT_CONTROL_TIMESTEP),
        },
    )


@dataclasses.dataclass(frozen=True)
class RunJob:
    """One run of a sweep: train `config` into `folder`."""

    config: TrainConfig
    folder: Path
    resume: bool = False
    command: str = ""
    progress: bool = False
    """Show the progress line (the run's process prints it on stderr)."""


def _train_job(job: RunJob) -> dict:
    """Train one sweep run (A3C on this node's processes); its training figures."""
    started = time.perf_counter()
    state = train(
        job.config, job.folder, resume=job.resume, progress=job.progress, command=job.command
    )
    return {
        "episodes": state.episodes,
        "updates": state.updates,
        "session_wall_s": time.perf_counter() - started,
    }


def train_runs(
    jobs: list[RunJob],
    *,
    engine: str = "mp",
    on_done: Callable[[int, dict], None] | None = None,
) -> list[dict]:
    """Train every job: one after another in this process (engine "mp"; A3C runs use the
    `mp` engine), or all at once as Ray tasks (engine "ray", Ray connected: `session`),
    each holding a CPU per worker. Returns each run's figures (episodes, updates,
    session_wall_s) in job order; on_done(k, figures) as each run ends. The runs are
    independent, so A2C runs come out bit for bit the same either way."""
    if engine != "ray":
        results = []
        for k, job in enumerate(jobs):
            results.append(_train_job(job))
            if on_done is not None:
                on_done(k, results[-1])
        return results
    cpus = [job.config.workers if job.config.algo == "a3c" else 1 for job in jobs]
    # No retries: a run whose process died mid-way holds a checkpoint; resume it instead.
    return map_tasks(_train_job, jobs, cpus=cpus, retries=0, on_result=on_done)


def config_from_args(base: TrainConfig, **overrides) -> TrainConfig:
    """`base` with the given top-level and agent fields replaced (None means keep)."""
    agent_fields = {f.name for f in dataclasses.fields(base.agent)}
    top, agent = {}, {}
    for key, value in overrides.items():
        if value is None:
            continue
        (agent if key in agent_fields else top)[key] = value
    return dataclasses.replace(base, agent=dataclasses.replace(base.agent, **agent), **top)
