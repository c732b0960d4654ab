"""Checkpoints: the nets, the optimiser, the run's config and progress, written atomically.

A checkpoint file holds plain tensors, numbers and strings only (it loads with
`torch.load(weights_only=True)`). A run folder's checkpoint is `DIR/checkpoint.pt`.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path
from typing import Any

import torch

from mjpid.control import CascadeDesign
from mjpid.errors import CheckpointError, ConfigError
from mjpid.io import atomic_write_bytes
from mjpid.learning.config import TrainConfig
from mjpid.learning.nets import AgentNets

FORMAT = "mjpid-adaptive-pid"
VERSION = 1
CHECKPOINT_NAME = "checkpoint.pt"


def checkpoint_path(path: str | Path) -> Path:
    """A checkpoint file, or a run folder's checkpoint."""
    path = Path(path)
    return path / CHECKPOINT_NAME if path.is_dir() else path


def save_checkpoint(
    path: str | Path,
    *,
    config: TrainConfig,
    design: CascadeDesign,
    nets: AgentNets,
    optimizer_state: dict | None,
    progress: dict[str, Any],
) -> None:
    """Write a checkpoint atomically (temporary file in the same folder, then rename)."""
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "config": config.to_dict(),
        "design": design.to_dict(),
        "nets": {k: v.detach().clone() for k, v in nets.state_dict().items()},
        "optimizer": optimizer_state,
        "progress": dict(progress),
    }
    buf = io.BytesIO()
    torch.save(payload, buf)
    atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read and check a checkpoint; a corrupt or foreign file raises `CheckpointError`."""
    path = checkpoint_path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, OSError, ValueError, pickle.UnpicklingError) as exc:
        raise CheckpointError(
            f"corrupt or unreadable checkpoint {path} ({type(exc).__name__}: not a complete torch file of plain tensors)"
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not an mjpid checkpoint")
    if payload.get("version") != VERSION:
        raise CheckpointError(
            f"{path}: checkpoint version {payload.get('version')}, this mjpid reads {VERSION}"
        )
    try:
        payload["config"] = TrainConfig.from_dict(payload["config"])
        payload["design"] = CascadeDesign.from_dict(payload["design"])
    except (KeyError, ConfigError) as exc:
        raise CheckpointError(f"{path}: bad checkpoint config: {exc}") from None
    return payload


def nets_from_checkpoint(payload: dict[str, Any], path: str | Path = "checkpoint") -> AgentNets:
    """Rebuild the nets of a loaded checkpoint; shapes that do not match are refused."""
    config: TrainConfig = payload["config"]
    nets = AgentNets(config.agent.hidden)
    try:
        nets.load_state_dict(payload["nets"])
    except (RuntimeError, KeyError, TypeError) as exc:
        first = str(exc).strip().splitlines()[0][:160]
        raise CheckpointError(f"{path}: network weights do not match its config: {first}") from None
    for name, value in nets.state_dict().items():
        if not torch.isfinite(value).all():
            raise CheckpointError(f"{path}: non-finite values in '{name}'")
    return nets


def load_controller(
    path: str | Path, params, dt: float, *, online: bool = False, seed: int | None = None
):
    """An `AdaptivePID` from a checkpoint: frozen, or learning online if asked."""
    from mjpid.learning.agent import AdaptivePID, make_optimizer

    payload = load_checkpoint(path)
    nets = nets_from_checkpoint(payload, checkpoint_path(path))
    config: TrainConfig = payload["config"]
    progress = payload["progress"]
    optimizer = make_optimizer(nets, config.agent) if online else None
    label = f"{config.algo}-pid ({config.agent.objective}, {progress.get('episodes', 0)} ep)"
    return AdaptivePID(
        params,
        nets,
        config.agent,
        dt,
        design=payload["design"],
        record=online,
        optimizer=optimizer,
        seed=seed,
        label=label,
    )
