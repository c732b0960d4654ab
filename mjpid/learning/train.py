"""`mjpid train`: set up (or resume) a run folder, run A3C or A2C, save on the way out.

DIR/config.json    everything needed to rerun (train config, static PID design, command)
DIR/metrics.jsonl  one line per finished episode: episode, worker, namespaced metrics
DIR/checkpoint.pt  nets, optimiser, progress; written atomically every N episodes, at
                   the end, on Ctrl-C and when a worker fails
"""

from __future__ import annotations

import dataclasses
import platform
import time
from pathlib import Path

import torch

from mjpid.control import CascadeDesign
from mjpid.errors import CheckpointError, ConfigError
from mjpid.learning.a2c import train_a2c
from mjpid.learning.a3c import make_shared_optimizer, train_a3c
from mjpid.learning.agent import make_optimizer
from mjpid.learning.checkpoint import load_checkpoint, nets_from_checkpoint
from mjpid.learning.config import TrainConfig
from mjpid.learning.episodes import Stopped
from mjpid.learning.nets import AgentNets
from mjpid.learning.run import Progress, RunFolder, RunState, make_env

#: Config fields a resumed run may change (the rest must match the checkpoint).
RESUMABLE_CHANGES = ("episodes", "checkpoint_every")


class Interrupted(Exception):
    """Ctrl-C: the run was saved and can be resumed."""

    def __init__(self, episodes: int, path: Path):
        super().__init__(
            f"interrupted; saved {path} at episode {episodes} (continue with --resume)"
        )
        self.episodes = episodes


def _check_resumable(saved: TrainConfig, wanted: TrainConfig, path: Path) -> None:
    a, b = saved.to_dict(), wanted.to_dict()
    for key in RESUMABLE_CHANGES:
        a.pop(key), b.pop(key)
    diffs = sorted(k for k in a if a[k] != b[k])
    if diffs:
        detail = ", ".join(f"{k}: {a[k]!r} in the checkpoint, {b[k]!r} now" for k in diffs)
        raise CheckpointError(f"{path} was made with a different config ({detail})")


def prepare(
    config: TrainConfig, out: str | Path, *, resume: bool, command: str = ""
) -> tuple[RunFolder, RunState]:
    """Validate the config, create or resume the run folder, build nets and optimiser."""
    run = RunFolder(out)
    make_env(config, seed=config.seed)  # fails fast (one line) on a bad task, backend or model
    payload = None
    if resume:
        if not run.checkpoint_path.exists():
            raise CheckpointError(f"nothing to resume: {run.checkpoint_path} does not exist")
        payload = load_checkpoint(run.checkpoint_path)
        _check_resumable(payload["config"], config, run.checkpoint_path)
    elif run.checkpoint_path.exists() or run.metrics_path.exists():
        raise ConfigError(
            f"{run.path} already holds a run; pass --resume to continue it, or choose another --out"
        )

    torch.manual_seed(config.seed)
    if payload is not None:
        design = payload["design"]
        nets = nets_from_checkpoint(payload, run.checkpoint_path)
    else:
        design = CascadeDesign.load()
        nets = AgentNets(config.agent.hidden)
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
            except (ValueError, KeyError, RuntimeError) as exc:
                raise CheckpointError(
                    f"{run.checkpoint_path}: optimiser state does not fit: {exc}"
                ) from None
        progress = payload["progress"]
        state.episodes = state.last_checkpoint = int(progress["episodes"])
        state.updates = int(progress["updates"])
        state.wall_s = float(progress["wall_s"])
        state.sim_seconds = float(progress.get("sim_seconds", 0.0))
        if state.episodes >= config.episodes:
            raise ConfigError(
                f"the run already has {state.episodes} episodes; ask for more with --episodes N (N > {state.episodes})"
            )
    run.path.mkdir(parents=True, exist_ok=True)
    run.write_config(
        config,
        design,
        {
            "command": command,
            "resumed_from_episode": state.episodes if payload is not None else None,
            "versions": {"python": platform.python_version(), "torch": torch.__version__},
        },
    )
    return run, state


def train(
    config: TrainConfig,
    out: str | Path,
    *,
    resume: bool = False,
    progress: bool = True,
    command: str = "",
) -> RunState:
    """Train; returns the final state. Raises `Interrupted` on Ctrl-C (after saving)."""
    run, state = prepare(config, out, resume=resume, command=command)
    session_start = time.perf_counter()
    bar = Progress(config.episodes, state.episodes, enabled=progress)
    t_run = state.wall_s

    def log(worker: int, metrics: dict) -> None:
        state.sim_seconds += metrics["charts/sim_seconds"]
        elapsed = t_run + (time.perf_counter() - session_start)
        line = {
            "episode": state.episodes,
            "worker": worker,
            "algo": config.algo,
            "objective": config.agent.objective,
            "charts/updates_total": state.updates,
            "charts/elapsed_s": elapsed,
            "charts/sim_seconds_total": state.sim_seconds,
            **metrics,
        }
        run.append_metrics(line)
        bar.update(state.episodes, metrics)

    def checkpoint() -> None:
        run.save(state, session_start)

    trainer = train_a3c if config.algo == "a3c" else train_a2c
    try:
        trainer(state, log=log, checkpoint=checkpoint, should_stop=lambda: False)
        checkpoint()
    except (KeyboardInterrupt, Stopped):
        checkpoint()
        raise Interrupted(state.episodes, run.checkpoint_path) from None
    except BaseException:
        checkpoint()  # keep what was learned; the error still propagates
        raise
    return state


def config_from_args(base: TrainConfig, **overrides) -> TrainConfig:
    """`base` with the given top-level and agent fields replaced (None means keep)."""
    agent_fields = {f.name for f in dataclasses.fields(base.agent)}
    top, agent = {}, {}
    for key, value in overrides.items():
        if value is None:
            continue
        (agent if key in agent_fields else top)[key] = value
    return dataclasses.replace(base, agent=dataclasses.replace(base.agent, **agent), **top)
