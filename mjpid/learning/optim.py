"""The optimiser of an agent's nets and one update step: Adam over the tuner's, the
identification nets' (and optionally the value net's) parameter groups, and backward,
gradient-norm clip, step."""

from __future__ import annotations

import torch

from mjpid.learning.config import AgentConfig
from mjpid.learning.nets import AgentNets


def apply_update(nets: AgentNets, optimizer, loss: torch.Tensor, grad_clip: float) -> None:
    """backward, clip the global gradient norm, step."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(nets.parameters(), grad_clip)
    optimizer.step()


def make_optimizer(nets: AgentNets, config: AgentConfig, optimizer_cls=torch.optim.Adam, **kwargs):
    """Adam with the tuner's and the identification nets' learning rates (and, with
    lr_value, the value net's in a third group).

    The fused implementation: one kernel for all parameters instead of one per tensor
    (measured 150 vs 380 us per step for these nets).
    """
    kwargs.setdefault("fused", True)
    own_value = config.lr_value > 0 and nets.value is not None  # a third group
    groups = [
        {"params": nets.tuner_parameters(with_value=not own_value), "lr": config.lr_tuner},
        {"params": nets.sysid_parameters(), "lr": config.lr_sysid},
    ]
    if own_value:
        groups.append({"params": list(nets.value.parameters()), "lr": config.lr_value})
    return optimizer_cls(groups, **kwargs)
