"""The step records of E environments an `AdaptivePID` keeps between updates: one array
per field, (A, E, capacity, ...) (axes, environments, steps), and how a batch of L
transitions per environment is cut from them (`mjpid.learning.objectives.Batch`)."""

from __future__ import annotations

import numpy as np

from mjpid.learning.nets import VALUE_INPUTS


def record_fields(
    tuner_inputs: int, policy: bool, value_inputs: int = VALUE_INPUTS, tuner_outputs: int = 3
) -> dict[str, tuple[int, ...]]:
    """Per-step record fields and their shapes per axis (policy: the return objective's;
    its action is the tuner's tuner_outputs pre-squash outputs)."""
    fields = {
        "tuner_input": (tuner_inputs,),
        "errors": (3,),
        "u": (),
        "s": (),
        "s_prev": (),
        "rate": (),
        "reference": (),
    }
    if policy:
        fields.update({"u_prev": (), "action": (tuner_outputs,), "value_input": (value_inputs,)})
    return fields


class StepRecords:
    """The E environments' pending step records: one array per field, shape=(A, E,
    capacity, ...) (axes first, then environment, then step: a batch is a slice of it),
    and each environment's count. Grown if a trainer lags."""

    def __init__(self, capacity: int, fields: dict[str, tuple[int, ...]], envs: int, axes: int):
        self.buf = {k: np.empty((axes, envs, capacity, *shape)) for k, shape in fields.items()}
        self.n = np.zeros(envs, dtype=int)
        self.terminal = np.zeros(envs, dtype=bool)
        self.envs = envs
        self.uniform = True  # every environment holds `count` records
        self.count = 0
        self.most = 0  # the largest count

    @property
    def largest(self) -> int:
        """The most records an environment holds."""
        return self.count if self.uniform else self.most

    def append(self, rows, values: dict[str, np.ndarray]) -> None:
        """One step of environments `rows` (None: all); values (A, R, ...)."""
        if rows is None and self.uniform:  # lockstep: one slice per field
            top = self.count
            if top == self.buf["u"].shape[2]:
                self._grow()
            for k, v in values.items():
                self.buf[k][:, :, top] = v
            self.n += 1
            self.count += 1
            return
        cols = np.arange(self.envs) if rows is None else rows
        n = self.n[cols]
        if n.max() == self.buf["u"].shape[2]:
            self._grow()
        for k, v in values.items():
            self.buf[k][:, cols, n] = v
        self.n[cols] += 1
        self._counted()

    def _grow(self) -> None:
        self.buf = {k: np.concatenate([v, np.empty_like(v)], axis=2) for k, v in self.buf.items()}

    def _counted(self) -> None:
        """After the counts changed other than all at once."""
        self.uniform = bool(self.n.min() == self.n.max())
        self.count = int(self.n[0])
        self.most = int(self.n.max())

    def take(self, length: int, flush: bool):
        """Pop complete transitions: `length` of each environment holding that many (all
        of each if flush). Returns (now, next, taken per environment) or None: now/next
        map a field to its (A, B, ...) array (environment after environment, each in time
        order) of steps t and t+1."""
        available = self.n - 1
        take = available if flush else np.where(available >= length, length, 0)
        envs = np.nonzero(take > 0)[0]
        if len(envs) == 0:
            if flush:
                self.n[:] = 0
                self._counted()
            return None
        counts = take[envs]
        now, nxt = {}, {}
        if counts.min() == counts.max():  # the usual case: one slice per field
            t = int(counts[0])
            sel = slice(None) if len(envs) == self.envs else envs
            for k, v in self.buf.items():
                part = v[:, sel, : t + 1]
                a, e = part.shape[:2]
                now[k] = part[:, :, :t].reshape(a, e * t, *part.shape[3:])
                nxt[k] = part[:, :, 1:].reshape(a, e * t, *part.shape[3:])
        else:
            for k, v in self.buf.items():
                now[k] = np.concatenate([v[:, i, :c] for i, c in zip(envs, counts, strict=True)], 1)
                nxt[k] = np.concatenate(
                    [v[:, i, 1 : c + 1] for i, c in zip(envs, counts, strict=True)], 1
                )
        # Copies: the buffer is reused (the front dropped) before the batch is used.
        now = {k: np.array(v) for k, v in now.items()}
        nxt = {k: np.array(v) for k, v in nxt.items()}
        boot = []
        for i, c in zip(envs, counts, strict=True):
            b = np.ones(int(c))
            # The window ends at the terminal observation: no bootstrap from it.
            if self.terminal[i] and c + 1 == self.n[i]:
                b[-1] = 0.0
            boot.append(b)
        if flush:
            self.n[:] = 0
            self._counted()
            return now, nxt, boot
        keep = self.n[envs] - counts  # keep the rest at the front
        if keep.min() == keep.max() and counts.min() == counts.max():
            k0, t = int(keep[0]), int(counts[0])
            sel = slice(None) if len(envs) == self.envs else envs
            for v in self.buf.values():
                v[:, sel, :k0] = v[:, sel, t : t + k0]
        else:
            for i, c, k0 in zip(envs, counts, keep, strict=True):
                for v in self.buf.values():
                    v[:, i, :k0] = v[:, i, c : c + k0]
        self.n[envs] = keep
        self._counted()
        return now, nxt, boot
