"""TensorBoard scalars of a run (`mjpid train --tensorboard`), beside its metrics log.

Every numeric key of every metrics line (`charts/…`, `losses/…`, `diag/…`,
`validation/…`, `gains/…`) becomes a scalar in DIR/tensorboard/, at the run's control
steps so far (`charts/env_steps_total`) as its step, so `tensorboard --logdir DIR` shows
the run while it trains. metrics.jsonl stays the record; these files are a view of it, and
a resumed run appends a new events file. Needs the optional extra `mjpid[tensorboard]`.
"""

from __future__ import annotations

import math
from pathlib import Path

from mjpid.errors import ConfigError

#: The folder, inside the run folder, of the events files.
TENSORBOARD_DIR = "tensorboard"


def scalars(line: dict) -> dict[str, float]:
    """The keys of a metrics line TensorBoard can plot: finite numbers (not booleans),
    with the line's episode and worker left out (they are not quantities)."""
    skip = {"episode", "worker"}
    return {
        k: float(v)
        for k, v in line.items()
        if k not in skip
        and isinstance(v, int | float)
        and not isinstance(v, bool)
        and math.isfinite(v)
    }


class ScalarLog:
    """Writes metrics lines as TensorBoard scalars into RUN/tensorboard/."""

    def __init__(self, run_folder: str | Path):
        self.check()
        from torch.utils.tensorboard import SummaryWriter

        self.path = Path(run_folder) / TENSORBOARD_DIR
        self._writer = SummaryWriter(log_dir=str(self.path))

    @staticmethod
    def check() -> None:
        """`ConfigError` (one line) when the tensorboard package is missing."""
        try:
            import tensorboard  # noqa: F401  (torch's writer needs it)
        except ImportError:
            raise ConfigError(
                "--tensorboard needs the tensorboard package: pip install 'mjpid[tensorboard]'"
            ) from None

    def write(self, line: dict) -> None:
        """One metrics line, at its `charts/env_steps_total` step."""
        step = int(line["charts/env_steps_total"])
        for key, value in scalars(line).items():
            self._writer.add_scalar(key, value, global_step=step)
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()
