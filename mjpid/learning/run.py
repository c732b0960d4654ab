"""What A3C and A2C share: the run's mutable state, environment construction, the run
folder (config, metrics log, checkpoint) and the progress line."""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import torch

from mjpid.control import CascadeDesign
from mjpid.io import write_json
from mjpid.learning.checkpoint import CHECKPOINT_NAME, save_checkpoint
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

    def progress(self, session_start: float) -> dict:
        return {
            "episodes": self.episodes,
            "updates": self.updates,
            "wall_s": self.wall_s + (time.perf_counter() - session_start),
            "sim_seconds": self.sim_seconds,
        }


class RunFolder:
    """DIR/config.json, DIR/metrics.jsonl (one line per episode), DIR/checkpoint.pt."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.config_path = self.path / "config.json"
        self.metrics_path = self.path / "metrics.jsonl"
        self.checkpoint_path = self.path / CHECKPOINT_NAME

    def write_config(self, config: TrainConfig, design: CascadeDesign, extra: dict) -> None:
        write_json(
            self.config_path, {"train": config.to_dict(), "static_pid": design.to_dict(), **extra}
        )

    def append_metrics(self, line: dict) -> None:
        with self.metrics_path.open("a") as f:
            f.write(json.dumps(line, allow_nan=False) + "\n")
            f.flush()

    def read_metrics(self) -> list[dict]:
        if not self.metrics_path.exists():
            return []
        out = []
        for line in self.metrics_path.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:  # a line cut short by a crash: skip it
                continue
        return out

    def save(self, state: RunState, session_start: float) -> None:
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

    def __init__(self, total: int, done: int = 0, enabled: bool = True):
        self.total, self.done = total, done
        self.enabled = enabled
        self.start = time.perf_counter()
        self.tty = sys.stderr.isatty()

    def update(self, done: int, metrics: dict) -> None:
        self.done = done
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
