"""E controllers of one batch as one batched controller, frozen learned ones included.

The matrix's batches and training's validation fly E episodes on one
`mjpid.tasks.batched.BatchedTrackingEnv` (`mjpid.eval.rollout.run_batch`), with the E
controllers the single path builds, one per environment. `batch_of` turns them into one
controller acting on (E, k) observations:

- E frozen learned controllers of one checkpoint (`AdaptivePID`, record=False, no
  optimizer, the same weights, config and design: a checkpoint, `pid_dob4`) ->
  `FrozenAgents`, one `AdaptivePID` over E environments: one tuner forward (and one
  identifier forward, with the feed-forward or the plant inputs) for all E per step,
  the cascade over E, the policy's mean;
- E plain static PIDs of the 2-DOF design -> `BatchedCascadePID`;
- anything else -> `ControllerRows` (each scalar controller on its row).

Each environment flies what it flies alone, bit for bit (the frozen agent's forwards
are row by row, `mlp_apply_numpy(by_row=True)`; tests/test_frozen_batch.py,
tests/test_matrix_batched.py, tests/test_validation_batched.py).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from mjpid.control import CascadePID
from mjpid.control.batched import BatchControlOutput, BatchedCascadePID, ControllerRows
from mjpid.errors import TrainingError

if TYPE_CHECKING:
    from mjpid.learning.agent import AdaptivePID


class FrozenAgents:
    """One frozen `AdaptivePID` over E environments behind the batched-controller
    interface (`reset()`, `act(observation (E, k), active (E,)) -> BatchControlOutput`)."""

    def __init__(self, agent: AdaptivePID):
        if agent.record or agent.optimizer is not None:
            raise TrainingError("FrozenAgents flies a frozen agent (record=False, no optimizer)")
        self.agent = agent
        self.num_envs = agent.n_envs
        self.name = agent.name
        self.label = agent.label

    @classmethod
    def of(cls, ctrls: list, params, dt: float) -> FrozenAgents | None:
        """The frozen agents `ctrls` (E `AdaptivePID`s, one per environment) as one, or
        None when they are not all frozen copies of one controller (same weights,
        config, design, label)."""
        first = ctrls[0]
        if getattr(first, "nets", None) is None:
            return None  # not a learned controller (and torch stays unimported: pid batches)
        import torch

        from mjpid.learning.agent import AdaptivePID

        if not all(type(c) is AdaptivePID and c.n_envs == 1 for c in ctrls):
            return None
        if any(c.record or c.optimizer is not None for c in ctrls):
            return None  # online learning keeps each environment's own nets
        weights = first.nets.state_dict()
        for c in ctrls[1:]:
            if (c.config, c.design.to_dict(), c.label) != (
                first.config,
                first.design.to_dict(),
                first.label,
            ):
                return None
            other = c.nets.state_dict()
            if other.keys() != weights.keys() or not all(
                torch.equal(other[k], weights[k]) for k in weights
            ):
                return None
        agent = AdaptivePID(
            params,
            first.nets,
            first.config,
            dt,
            n_envs=len(ctrls),
            design=first.design,
            record=False,
            label=first.label,
        )
        return cls(agent)

    def reset(self, indices=None) -> None:
        """Every environment before its episode (the batch starts its episodes together)."""
        if indices is not None and len(indices) != self.num_envs:
            raise TrainingError("FrozenAgents resets all its environments together")
        self.agent.reset()

    def act(self, observation: Mapping[str, np.ndarray], active=None) -> BatchControlOutput:
        """One control step of the active environments (ended ones: zeros, state kept)."""
        return self.agent.act_batch(observation, None if active is None else np.asarray(active))


def batch_of(ctrls: list, params, dt: float):
    """The E controllers of a batch (one per environment, as the single path builds
    them) as one batched controller (module docstring)."""
    if len(ctrls) > 1:
        frozen = FrozenAgents.of(ctrls, params, dt)
        if frozen is not None:
            return frozen
        first = ctrls[0]
        design = getattr(first, "design", None)
        if (
            all(type(c) is CascadePID for c in ctrls)
            and design.integral_mode == "back_calculation"
            and np.array_equal(first.static_gains, design.axis_gains())
            and all(c.design == design for c in ctrls)
        ):
            return BatchedCascadePID(params, len(ctrls), design, dt)
    return ControllerRows(ctrls)
