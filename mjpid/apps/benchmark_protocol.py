"""The benchmark protocol, one versioned file (mjpid/configs/protocol.json): the tasks, the
tuning and held-out scenario splits, the seeds, the episode length, the backend, the reference
controller and the crash penalty (`Protocol`), read and checked against the fingerprint its
version recorded (`load_protocol`; docs/benchmark.md)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

from mjpid.errors import ConfigError

PROTOCOL_FILE = Path(__file__).resolve().parents[1] / "configs" / "protocol.json"


#: protocol version -> fingerprint (`fingerprint`) of its protocol.json: a change to the
#: file that does not bump the version (and record the new fingerprint) fails the tests.
FINGERPRINTS = {1: "162cf7a83f806dc11783239758ddb22813a793e3014fa530c542b6da3231b05d"}


@dataclasses.dataclass(frozen=True)
class Protocol:
    """The benchmark protocol (`PROTOCOL_FILE`, docs/benchmark.md)."""

    version: int
    """The protocol's number (`protocol` in the file and in every scorecard)."""
    fingerprint: str
    """sha256 of the file's content, canonical JSON ("about" left out)."""
    reference: str
    """The controller every relative cost is against (a `make_controller` spec)."""
    backend: str
    tasks: tuple[str, ...]
    seconds: float
    """Episode length, s."""
    seeds: int
    """Seeds 0 .. seeds-1 per task and scenario (initial state and scenario draws)."""
    tuning: tuple[str, ...]
    """Scenarios a controller may be tuned on: reported, not scored."""
    held_out: tuple[str, ...]
    """Scenarios the score is over: no tuning on these."""
    crash_penalty: float
    """P: the ratio an episode that ended early counts as (above)."""
    quick: bool = False
    """The --quick subset (tests): not a protocol result."""

    @property
    def scenarios(self) -> tuple[str, ...]:
        return self.tuning + self.held_out

    def split_of(self, scenario: str) -> str:
        return "held_out" if scenario in self.held_out else "tuning"


def fingerprint(data: dict) -> str:
    """sha256 of a protocol's canonical JSON, its prose ("about") left out."""
    body = {k: v for k, v in data.items() if k != "about"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def load_protocol(path: str | Path | None = None, *, quick: bool = False) -> Protocol:
    """The protocol in `path` (default `PROTOCOL_FILE`, which must match its version's
    fingerprint); quick: its `quick` subset."""
    from mjpid.files import read_json_file

    path = PROTOCOL_FILE if path is None else path

    data = read_json_file(path, "benchmark protocol")
    official = Path(path).resolve() == PROTOCOL_FILE
    if (
        official
        and isinstance(data, dict)
        and FINGERPRINTS.get(data.get("protocol")) != fingerprint(data)
    ):
        raise ConfigError(
            f"{PROTOCOL_FILE} was changed without a new protocol number: bump 'protocol' "
            "and record the fingerprint in mjpid.apps.benchmark_protocol.FINGERPRINTS"
        )
    try:
        base = {k: data[k] for k in ("tasks", "seconds", "seeds", "splits")}
        if quick:
            base.update(data["quick"])
        return Protocol(
            version=int(data["protocol"]),
            fingerprint=fingerprint(data),
            reference=str(data["reference"]),
            backend=str(data["backend"]),
            tasks=tuple(base["tasks"]),
            seconds=float(base["seconds"]),
            seeds=int(base["seeds"]),
            tuning=tuple(base["splits"]["tuning"]),
            held_out=tuple(base["splits"]["held_out"]),
            crash_penalty=float(data["crash_penalty"]),
            quick=quick,
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"benchmark protocol {path} is malformed: {exc!r}") from None
