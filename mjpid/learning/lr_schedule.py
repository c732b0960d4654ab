"""The learning rates along a run: the schedule (`AgentConfig.lr_decay_steps`, linear
decay with the run's control steps to a floor) times the validation guard's factor
(`TrainConfig.guard_factor`, `mjpid.learning.validation`), the same for the tuner's,
the identification nets' and the value net's rates."""

from __future__ import annotations

from mjpid.learning.config import AgentConfig


def lr_factor(config: AgentConfig, steps: int) -> float:
    """max(lr_final_fraction, 1 - steps / lr_decay_steps); 1 without a schedule."""
    if not config.lr_decay_steps:
        return 1.0
    return max(config.lr_final_fraction, 1.0 - steps / config.lr_decay_steps)


def apply_factor(optimizer, config: AgentConfig, factor: float) -> None:
    """Set the optimiser's groups (tuner, identification and, with lr_value, the value
    net: `optim.make_optimizer`) to their configured rates times `factor`."""
    bases = (config.lr_tuner, config.lr_sysid, config.lr_value)[: len(optimizer.param_groups)]
    for group, base in zip(optimizer.param_groups, bases, strict=True):
        group["lr"] = base * factor


def set_learning_rates(optimizer, config: AgentConfig, steps: int, scale: float = 1.0) -> float:
    """Set the optimiser's groups to their scheduled rates at `steps`, times `scale` (the
    guard's factor); returns the factor applied."""
    factor = lr_factor(config, steps) * scale
    apply_factor(optimizer, config, factor)
    return factor
