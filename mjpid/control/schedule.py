"""Fixed and scheduled gains from a JSON file (controller spec "gains:FILE.json").

Format (`FORMAT` = "mjpid-gains"):

    {"format": "mjpid-gains", "label": "best_fixed_pm50",
     "multipliers": [[kp, ki, kd], [...], [...], [...]],      # roll, pitch, yaw, z
     "schedule": [{"at": 30.0, "multipliers": [[...] x 4]}, ...],   # optional
     "dob": false,                                           # optional: pid_dob's observer
     "source": "how it was found"}

The gains of the four inner loops are K^s * multipliers (K^s the committed static
design's, element-wise, dimensionless multipliers); two more rows (x, y) set the outer
loop's position gains too (every entry then has six rows; not with "dob"); from `at` seconds on (the schedule's
entries in increasing order) the entry's multipliers apply. Observations carry no time,
so the controller counts its own control steps since reset: entry "at" t takes over at
step ceil(t / dt - 1e-9), the first step whose time k dt is >= t. Changes are bumpless
(`CascadePID.apply_gains`).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from mjpid.control.base import ControlOutput
from mjpid.control.dob import DOBPID
from mjpid.control.pid import CascadePID
from mjpid.errors import ConfigError
from mjpid.files import read_json_file
from mjpid.sim.vehicle import QuadrotorParams

FORMAT = "mjpid-gains"


def _multipliers(value, where: str) -> np.ndarray:
    try:
        m = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: multipliers must be numbers") from None
    if m.shape not in ((4, 3), (6, 3)):
        raise ConfigError(
            f"{where}: multipliers must be 4 rows (roll, pitch, yaw, z), or 6 (then x, y), "
            f"of 3 (kp, ki, kd), got shape {m.shape}"
        )
    if not np.all(np.isfinite(m)) or np.any(m < 0):
        raise ConfigError(f"{where}: multipliers must be finite and >= 0")
    return m


@dataclasses.dataclass(frozen=True, eq=False)
class GainsFile:
    """A fixed or scheduled set of gain multipliers (see the module doc)."""

    multipliers: np.ndarray
    """K / K^s per axis (roll, pitch, yaw, z[, x, y]) and gain (Kp, Ki, Kd), shape=(4, 3)
    or (6, 3)."""
    schedule: tuple[tuple[float, np.ndarray], ...] = ()
    """(at s, multipliers (4, 3)) in increasing time."""
    dob: bool = False
    """Fly with pid_dob's disturbance observer."""
    label: str = "gains"
    source: str = ""

    @classmethod
    def from_dict(cls, data, where: str = "gains file") -> GainsFile:
        if not isinstance(data, dict):
            raise ConfigError(f"{where}: must be a JSON object")
        if data.get("format") != FORMAT:
            raise ConfigError(f"{where}: 'format' must be {FORMAT!r}, got {data.get('format')!r}")
        unknown = set(data) - {"format", "label", "multipliers", "schedule", "dob", "source"}
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
        if "multipliers" not in data:
            raise ConfigError(f"{where}: 'multipliers' is missing")
        schedule = []
        entries = data.get("schedule", [])
        if not isinstance(entries, list):
            raise ConfigError(f"{where}: 'schedule' must be a list")
        for i, e in enumerate(entries):
            if not isinstance(e, dict) or set(e) != {"at", "multipliers"}:
                raise ConfigError(f"{where}: schedule[{i}] needs exactly 'at' and 'multipliers'")
            at = e["at"]
            if isinstance(at, bool) or not isinstance(at, (int, float)) or not math.isfinite(at):
                raise ConfigError(f"{where}: schedule[{i}].at must be a number of seconds")
            if at <= 0 or (schedule and at <= schedule[-1][0]):
                raise ConfigError(f"{where}: schedule times must be > 0 and increasing")
            schedule.append((float(at), _multipliers(e["multipliers"], f"{where}: schedule[{i}]")))
        dob = data.get("dob", False)
        if not isinstance(dob, bool):
            raise ConfigError(f"{where}: 'dob' must be true or false")
        initial = _multipliers(data["multipliers"], where)
        rows = len(initial)
        if any(len(m) != rows for _, m in schedule):
            raise ConfigError(f"{where}: every schedule entry needs as many rows as 'multipliers'")
        if dob and rows == 6:
            raise ConfigError(f"{where}: x/y rows fly with the plain cascade only, not with 'dob'")
        label, source = data.get("label", "gains"), data.get("source", "")
        if not isinstance(label, str) or not isinstance(source, str):
            raise ConfigError(f"{where}: 'label' and 'source' must be strings")
        return cls(initial, tuple(schedule), dob, label, source)

    @classmethod
    def load(cls, path: str | Path) -> GainsFile:
        return cls.from_dict(read_json_file(path, "gains file"), f"gains file {path}")

    def to_dict(self) -> dict:
        return {
            "format": FORMAT,
            "label": self.label,
            "multipliers": self.multipliers.tolist(),
            "schedule": [{"at": at, "multipliers": m.tolist()} for at, m in self.schedule],
            "dob": self.dob,
            "source": self.source,
        }

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n")


class ScheduledPID:
    """The static cascade (or pid_dob) flying K^s * multipliers, switched on schedule."""

    def __init__(self, params: QuadrotorParams, gains: GainsFile, dt: float = 0.01):
        self.inner = DOBPID(params, dt=dt) if gains.dob else CascadePID(params, dt=dt)
        self.gains_file = gains
        self.name = self.label = gains.label
        self.dt = dt
        k_s = self.inner.static_gains
        if len(gains.multipliers) == 6:  # the x/y loops' K^s after the inner four
            k_s = np.concatenate([k_s, self.inner.static_xy_gains])
        self._initial = k_s * gains.multipliers
        # Step index from which each entry applies: the first k with k dt >= at.
        self._switches = [(math.ceil(at / dt - 1e-9), k_s * m) for at, m in gains.schedule]
        self.reset()

    @property
    def static_gains(self) -> np.ndarray:
        return self.inner.static_gains

    def reset(self) -> None:
        self.inner.reset()
        self._step = 0
        self._gains = self._initial
        self._next = 0

    def act(self, observation: Mapping[str, np.ndarray]) -> ControlOutput:
        while self._next < len(self._switches) and self._step >= self._switches[self._next][0]:
            self._gains = self._switches[self._next][1]
            self._next += 1
        self._step += 1
        return self.inner.act(observation, self._gains)
