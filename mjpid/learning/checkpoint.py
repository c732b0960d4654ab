"""Checkpoints: the nets, the optimiser, the run's config and progress, written atomically.

A checkpoint file (version 2) is one header line, `mjpid-adaptive-pid checkpoint 2 sha256
<hex digest>`, followed by a torch file of plain tensors, numbers and strings (it loads
with `torch.load(weights_only=True)`); the digest covers every byte after the header, so
a changed or cut-short file is refused before it is unpickled. Version-1 files (a bare
torch file, before checksums) are still read, unverified. A run folder's checkpoint is
`DIR/checkpoint.pt`.
"""

from __future__ import annotations

import hashlib
import io
import math
import pickle
from pathlib import Path
from typing import Any

import torch

from mjpid.control import CascadeDesign
from mjpid.errors import CheckpointError, ConfigError
from mjpid.files import atomic_write_bytes, writing
from mjpid.learning.config import TrainConfig
from mjpid.learning.nets import AgentNets

FORMAT = "mjpid-adaptive-pid"
VERSION = 2
CHECKPOINT_NAME = "checkpoint.pt"
#: Start of a version >= 2 file's header line (then the version, "sha256" and the digest).
MAGIC = f"{FORMAT} checkpoint ".encode()
#: Entries of a checkpoint's payload.
PAYLOAD_KEYS = ("format", "version", "config", "design", "nets", "optimizer", "progress")
#: Entries of its progress record (sim_seconds is optional: older files lack it).
PROGRESS_KEYS = ("episodes", "updates", "wall_s")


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
    write_payload(path, payload)


def write_payload(path: str | Path, payload: dict[str, Any]) -> None:
    """Write a payload as a version-2 file: the checksummed header, then the torch bytes."""
    buf = io.BytesIO()
    torch.save(payload, buf)
    body = buf.getvalue()
    header = MAGIC + f"{VERSION} sha256 {hashlib.sha256(body).hexdigest()}\n".encode()
    with writing(path):
        atomic_write_bytes(path, header + body)


def read_payload(path: Path) -> tuple[Any, int]:
    """The unpickled contents of a checkpoint file and its file version (1: no header;
    2: the checksum was verified)."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"cannot read checkpoint {path}: {exc.strerror}") from None
    if data.startswith(MAGIC):
        header, _, body = data.partition(b"\n")
        fields = header[len(MAGIC) :].split(b" ")
        if len(fields) != 3 or fields[1] != b"sha256":
            raise CheckpointError(f"corrupt or unreadable checkpoint {path} (bad header line)")
        if fields[0] != str(VERSION).encode():
            version = fields[0].decode(errors="replace")
            raise CheckpointError(
                f"{path}: checkpoint version {version}, this mjpid reads {VERSION}"
            )
        if hashlib.sha256(body).hexdigest().encode() != fields[2]:
            raise CheckpointError(
                f"corrupt or unreadable checkpoint {path} (checksum mismatch: the file was changed or cut short)"
            )
        version = VERSION
    else:  # version 1 (or a foreign torch file): no checksum to verify
        body, version = data, 1
    try:
        return torch.load(io.BytesIO(body), map_location="cpu", weights_only=True), version
    except (RuntimeError, EOFError, OSError, ValueError, pickle.UnpicklingError) as exc:
        raise CheckpointError(
            f"corrupt or unreadable checkpoint {path} ({type(exc).__name__}: not a complete torch file of plain tensors)"
        ) from None


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read and check a checkpoint; a corrupt or foreign file raises `CheckpointError`."""
    path = checkpoint_path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    payload, version = read_payload(path)
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not an mjpid checkpoint")
    if payload.get("version") != version:
        raise CheckpointError(
            f"{path}: checkpoint version {payload.get('version')!r} in a version-{version} file "
            f"(this mjpid reads 1 and {VERSION})"
        )
    missing = [k for k in PAYLOAD_KEYS if k not in payload]
    if missing:
        raise CheckpointError(f"{path}: incomplete checkpoint (no {', '.join(missing)})")
    progress = payload["progress"]
    if not isinstance(progress, dict) or any(k not in progress for k in PROGRESS_KEYS):
        raise CheckpointError(f"{path}: bad checkpoint progress (needs {', '.join(PROGRESS_KEYS)})")
    for key in (*PROGRESS_KEYS, "sim_seconds"):
        value = progress.get(key, 0.0)
        kinds = int if key in ("episodes", "updates") else int | float
        if isinstance(value, bool) or not isinstance(value, kinds) or not 0 <= value < math.inf:
            raise CheckpointError(f"{path}: bad checkpoint progress: {key} = {value!r}")
    if not isinstance(payload["nets"], dict):
        raise CheckpointError(f"{path}: bad checkpoint nets (not a state dict)")
    try:
        payload["config"] = TrainConfig.from_dict(payload["config"])
        payload["design"] = CascadeDesign.from_dict(payload["design"])
    except (KeyError, TypeError, AttributeError, ConfigError) as exc:
        raise CheckpointError(f"{path}: bad checkpoint config: {exc}") from None
    return payload


def nets_from_checkpoint(payload: dict[str, Any], path: str | Path = "checkpoint") -> AgentNets:
    """Rebuild the nets of a loaded checkpoint; shapes that do not match are refused."""
    config: TrainConfig = payload["config"]
    nets = AgentNets.for_config(config.agent)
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
    from mjpid.learning.agent import AdaptivePID
    from mjpid.learning.optim import make_optimizer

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
