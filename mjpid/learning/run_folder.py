"""What A3C and A2C share: the run's mutable state, environment construction, the run
folder (config, metrics log, checkpoint, lock) and the progress line."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from pathlib import Path

import torch

from mjpid.control import CascadeDesign
from mjpid.errors import CheckpointError, ConfigError
from mjpid.files import LOCK_NAME, PROBE_PREFIX, atomic_write_bytes, one_writer, write_json, writing
from mjpid.learning.checkpoint import CHECKPOINT_NAME, load_checkpoint, save_checkpoint
from mjpid.learning.config import TrainConfig
from mjpid.learning.nets import AgentNets
from mjpid.paths import DEFAULT_SCENE
from mjpid.tasks import load


def make_env(config: TrainConfig, seed: int):
    """The training environment of one worker."""
    kwargs = {"random_init": config.random_init}
    if config.episode_seconds is not None:
        kwargs["time_limit"] = config.episode_seconds
    return load(
        config.task,
        backend=config.backend,
        seed=seed,
        model_path=config.model or DEFAULT_SCENE,
        scenario=config.scenario,
        **kwargs,
    )


def make_batched_env(config: TrainConfig, seed: int, num_envs: int, nthread: int = 2):
    """`num_envs` training environments in lockstep on one batched plant; environment i
    flies the episodes `make_env(config, seed + i)` flies. nthread: MuJoCo's rollout
    threads (0: the calling thread only)."""
    from mjpid.tasks.batched import BatchedTrackingEnv

    kwargs = {"random_init": config.random_init}
    if config.episode_seconds is not None:
        kwargs["time_limit"] = config.episode_seconds
    return BatchedTrackingEnv(
        config.task,
        num_envs,
        backend=config.backend,
        seed=seed,
        model_path=config.model or DEFAULT_SCENE,
        scenario=config.scenario,
        nthread=nthread,
        **kwargs,
    )


def read_metrics_log(path: str | Path) -> list[dict]:
    """The episode records of a metrics.jsonl; [] when there is none.

    A last line that is not a whole record (cut short by a crash) is dropped; any other
    line that is not a JSON object (binary bytes, a broken record) is a `ConfigError`
    naming it, since reporting without it would silently count fewer episodes.
    """
    path = Path(path)
    try:
        lines = path.read_bytes().splitlines()
    except FileNotFoundError:
        return []
    except OSError as exc:
        raise ConfigError(f"cannot read {path}: {exc.strerror or exc}") from None
    out = []
    for number, raw in enumerate(lines, start=1):
        try:
            record = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError):
            record = None
        if isinstance(record, dict):
            out.append(record)
        elif number == len(lines):
            continue  # torn by a crash mid-write
        else:
            raise ConfigError(
                f"{path} line {number} is not a JSON record (corrupt run file; "
                "remove or repair that line)"
            )
    return out


@dataclasses.dataclass
class RunState:
    """The run as it stands: nets, optimiser, and how far it has got."""

    config: TrainConfig
    design: CascadeDesign
    nets: AgentNets
    optimizer: torch.optim.Optimizer
    episodes: int = 0
    """Episodes completed (over all workers)."""
    updates: int = 0
    """Optimiser steps taken."""
    wall_s: float = 0.0
    """Training wall time before this session, s."""
    sim_seconds: float = 0.0
    """Simulated seconds flown, over all workers."""
    last_checkpoint: int = 0
    stop_reason: str | None = None
    """Why the run ended ("budget: ...", "plateau: ..."), once it has (DIR/stopped.json)."""
    lr_factor: float = 1.0
    """The learning rates' factor now, the schedule's times the validation guard's
    (`lr_schedule`, `Validator.guard_scale`); A3C's workers read it from shared memory
    before each update."""
    exclusive: Callable[[], AbstractContextManager] = contextlib.nullcontext
    """A context in which nothing else writes the nets (A3C: the workers' update lock),
    for the validation guard's return to the best weights."""

    def progress(self, session_start: float) -> dict:
        return {
            "episodes": self.episodes,
            "updates": self.updates,
            "wall_s": self.wall_s + (time.perf_counter() - session_start),
            "sim_seconds": self.sim_seconds,
        }


#: The marker in a run folder's config.json that says mjpid train wrote the folder.
RUN_FORMAT = "mjpid-run"


class RunFolder:
    """DIR/config.json, DIR/metrics.jsonl (one line per episode), DIR/checkpoint.pt, and
    DIR/.lock, flock-ed by the one `mjpid train` writing the folder (the kernel drops the
    lock when that process dies, however it dies)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.config_path = self.path / "config.json"
        self.metrics_path = self.path / "metrics.jsonl"
        self.checkpoint_path = self.path / CHECKPOINT_NAME
        self.lock_path = self.path / LOCK_NAME
        self._lock: contextlib.ExitStack | None = None

    # ownership ------------------------------------------------------------------------
    def lock(self) -> None:
        """Create the folder if needed and take its lock (`mjpid.files.one_writer`);
        `ConfigError` if another process holds it."""
        stack = contextlib.ExitStack()
        stack.enter_context(one_writer(self.path, "mjpid train"))
        self._lock = stack

    def unlock(self) -> None:
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def is_mjpid(self) -> bool:
        """Whether config.json carries the run marker."""
        try:
            data = json.loads(self.config_path.read_bytes())
        except (OSError, ValueError):
            return False
        return isinstance(data, dict) and data.get("format") == RUN_FORMAT

    def foreign(self) -> str | None:
        """Why mjpid may not write into this folder, or None: it is absent or empty, or
        mjpid's (the marker in config.json; a folder from before the marker, with a
        checkpoint, is taken for mjpid's and its checkpoint is checked on loading)."""
        if not self.path.exists():
            return None
        if not self.path.is_dir():
            return f"{self.path} is not a folder"
        names = sorted(
            p.name
            for p in self.path.iterdir()
            if p.name != LOCK_NAME and not p.name.startswith(PROBE_PREFIX)  # another start's
        )
        if not names or self.is_mjpid() or self.checkpoint_path.exists():
            return None
        if self.config_path.exists():
            return f"{self.config_path} was not written by mjpid train; choose another --out"
        shown = ", ".join(names[:3]) + (", ..." if len(names) > 3 else "")
        return f"{self.path} holds files mjpid train did not write ({shown}); choose another --out"

    def status(self, config: TrainConfig) -> str:
        """Where a run of `config` stands in this folder: "finished" (its checkpoint holds
        `config.episodes` episodes, or the run stopped at its validation plateau),
        "unfinished" (an mjpid run to resume: `mjpid train
        --resume` checks its config against the checkpoint's) or "new" (no run yet).
        `CheckpointError` for a corrupt checkpoint or one of another config."""
        if self.checkpoint_path.exists():
            saved = load_checkpoint(self.checkpoint_path)
            if saved["config"].to_dict() != config.to_dict():
                if saved["progress"]["episodes"] >= config.episodes:
                    raise CheckpointError(
                        f"{self.checkpoint_path} holds a run of another config; choose another --out"
                    )
                return "unfinished"  # train --resume names the differing fields
            episodes = saved["progress"]["episodes"]
            done = episodes >= config.episodes or self.stopped_at_plateau(episodes)
            return "finished" if done else "unfinished"
        return "unfinished" if self.is_mjpid() else "new"

    def stopped_at_plateau(self, episodes: int) -> bool:
        """Whether DIR/stopped.json says the run ended at its validation plateau after
        `episodes` episodes (the checkpoint's): a normal end before the budget."""
        try:
            stopped = json.loads((self.path / "stopped.json").read_bytes())
        except (OSError, ValueError):
            return False
        return (
            isinstance(stopped, dict)
            and str(stopped.get("reason", "")).startswith("plateau")
            and stopped.get("episodes") == episodes
        )

    def saved_train_config(self) -> dict | None:
        """The train config a run that never reached a checkpoint recorded, or None."""
        if not self.is_mjpid():
            return None
        saved = json.loads(self.config_path.read_bytes()).get("train")
        return saved if isinstance(saved, dict) else None

    # files ----------------------------------------------------------------------------
    def write_config(self, config: TrainConfig, design: CascadeDesign, extra: dict) -> None:
        write_json(
            self.config_path,
            {
                "format": RUN_FORMAT,
                "train": config.to_dict(),
                "static_pid": design.to_dict(),
                **extra,
            },
        )

    def append_metrics(self, line: dict) -> None:
        """Append one line. JSON has no NaN or infinity: such a value (a diverged loss, the
        cost of a flight with no settled part) is written as null, and the line's
        `charts/nonfinite_keys` names the keys that held one, so the run goes on and the
        log says what happened."""
        bad = sorted(k for k, v in line.items() if _has_nonfinite(v))
        if bad:
            line = {k: _finite_or_none(v) for k, v in line.items()}
            line["charts/nonfinite_keys"] = bad
        with writing(self.metrics_path), self.metrics_path.open("a") as f:
            f.write(json.dumps(line, allow_nan=False) + "\n")
            f.flush()

    def read_metrics(self) -> list[dict]:
        """The log's records in order (`read_metrics_log`)."""
        return read_metrics_log(self.metrics_path)

    def cut_metrics(self, episodes: int) -> int:
        """Make the log hold exactly episodes 1..`episodes`, once each (atomically); returns
        how many lines were dropped. `ConfigError` if some of those episodes are missing."""
        lines = self.read_metrics()
        kept = []
        for line in lines:
            if len(kept) == episodes:
                break
            if type(line.get("episode")) is int and line["episode"] == len(kept) + 1:
                kept.append(line)
        if len(kept) < episodes:
            raise ConfigError(
                f"{self.metrics_path} lacks episodes {len(kept) + 1}..{episodes} of the checkpoint; "
                "the log and the checkpoint cannot be made to agree"
            )
        raw = self.metrics_path.read_bytes() if self.metrics_path.exists() else b""
        text = "".join(json.dumps(line) + "\n" for line in kept).encode()
        if text != raw:
            if episodes == 0:
                self.metrics_path.unlink()
            else:
                atomic_write_bytes(self.metrics_path, text)
        return sum(1 for segment in raw.split(b"\n") if segment) - len(kept)

    def save(self, state: RunState, session_start: float) -> None:
        """Checkpoint the run, the metrics log on disk first (so the log never holds
        fewer episodes than a checkpoint, even after a power cut)."""
        if self.metrics_path.exists():
            with self.metrics_path.open("rb") as f:
                os.fsync(f.fileno())
        optimizer_state = state.optimizer.state_dict()
        save_checkpoint(
            self.checkpoint_path,
            config=state.config,
            design=state.design,
            nets=state.nets,
            optimizer_state=optimizer_state,
            progress=state.progress(session_start),
        )
        state.last_checkpoint = state.episodes


class Progress:
    """A one-line progress display on stderr: episodes, reward, RMSE, elapsed time."""

    def __init__(self, total: int, enabled: bool = True):
        self.total = total
        self.enabled = enabled
        self.start = time.perf_counter()
        self.tty = sys.stderr.isatty()

    def update(self, done: int, metrics: dict) -> None:
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.start
        width = 24
        filled = int(width * done / max(self.total, 1))
        bar = "#" * filled + "." * (width - filled)
        reward = sum(v for k, v in metrics.items() if k.startswith("reward/"))
        loss = metrics.get("losses/total", math.nan)
        line = (
            f"[{bar}] episode {done}/{self.total}  reward {reward:+.4f}  loss {loss:.4f}  "
            f"rmse {metrics.get('charts/rmse_xyz', math.nan):.3f} m  "
            f"{metrics.get('charts/realtime_factor', math.nan):.0f}x real time  {_clock(elapsed)}"
        )
        end = "\r" if self.tty and done < self.total else "\n"
        print(line, end=end, file=sys.stderr, flush=True)


def _clock(seconds: float) -> str:
    m, s = divmod(int(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h:d}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


def _has_nonfinite(value) -> bool:
    if isinstance(value, float):
        return not math.isfinite(value)
    if isinstance(value, list | tuple):
        return any(_has_nonfinite(v) for v in value)
    if isinstance(value, dict):
        return any(_has_nonfinite(v) for v in value.values())
    return False


def _finite_or_none(value):
    """`value` with every NaN or infinite float replaced by None (lists and dicts too)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, list | tuple):
        return [_finite_or_none(v) for v in value]
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    return value
