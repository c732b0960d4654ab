"""A matrix folder's log of finished episodes (`EPISODES_NAME`, one JSON line each), which
makes a matrix resumable: what identifies an episode (`episode_key`: the job, the scenario's
definition and the bytes of the controller's file), reading the log back, and cutting a line
a crash tore."""

from __future__ import annotations

from pathlib import Path

from mjpid.apps.matrix_plan import parse_controller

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


def cut_torn_line(log: Path) -> None:
    """Drop a last line a crash cut short (atomically), so the next one starts a line."""
    from mjpid.files import atomic_write_bytes, writing

    try:
        raw = log.read_bytes()
    except FileNotFoundError:
        return
    if raw and not raw.endswith(b"\n"):
        with writing(log):
            atomic_write_bytes(log, raw[: raw.rfind(b"\n") + 1])
