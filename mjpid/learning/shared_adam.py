"""Adam whose state lives in shared memory, for A3C's global nets.

Every worker process builds its own `SharedAdam` over the (shared) global parameters
and adopts the same state tensors, so moments and the step count are common to all.
Adam keeps `step` as a tensor and increments it in place, so once that tensor is shared
the count is global. The state is created eagerly (Adam would create it lazily, per
process, unshared) and updates run under a lock, so the step count equals the number of
updates exactly.
"""

from __future__ import annotations

import torch


class SharedAdam(torch.optim.Adam):
    """Adam with eagerly created, shareable state."""

    def __init__(self, param_groups, **kwargs):
        super().__init__(param_groups, **kwargs)
        for group in self.param_groups:
            for p in group["params"]:
                state = self.state[p]
                state["step"] = torch.zeros((), dtype=torch.float32)
                state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)

    def params(self) -> list[torch.Tensor]:
        return [p for group in self.param_groups for p in group["params"]]

    def share_memory(self) -> SharedAdam:
        """Move every state tensor into shared memory (in place)."""
        for p in self.params():
            for value in self.state[p].values():
                value.share_memory_()
        return self

    def shared_state(self) -> list[dict[str, torch.Tensor]]:
        """The state tensors in parameter order, to hand to other processes."""
        return [self.state[p] for p in self.params()]

    def adopt(self, shared: list[dict[str, torch.Tensor]]) -> SharedAdam:
        """Use another process's shared state tensors (same parameter order)."""
        params = self.params()
        if len(shared) != len(params):
            raise ValueError(f"shared state has {len(shared)} entries for {len(params)} parameters")
        for p, state in zip(params, shared, strict=True):
            self.state[p] = state
        return self

    def steps(self) -> list[int]:
        """The step count of every parameter."""
        return [int(self.state[p]["step"].item()) for p in self.params()]
