"""The learning-rate schedule (`AgentConfig.lr_decay_steps`): linear decay with the run's
control steps to a floor, the same for the tuner's and the identification nets' rates."""

from __future__ import annotations

from mjpid.learning.config import AgentConfig


def lr_factor(config: AgentConfig, steps: int) -> float:
    """max(lr_final_fraction, 1 - steps / lr_decay_steps); 1 without a schedule."""
    if not config.lr_decay_steps:
        return 1.0
    return max(config.lr_final_fraction, 1.0 - steps / config.lr_decay_steps)


def set_learning_rates(optimizer, config: AgentConfig, steps: int) -> float:
    """Set the optimiser's groups (tuner, identification and, with lr_value, the value
    net: `agent.make_optimizer`) to their scheduled rates at `steps`; returns the factor."""
    factor = lr_factor(config, steps)
    bases = (config.lr_tuner, config.lr_sysid, config.lr_value)[: len(optimizer.param_groups)]
    for group, base in zip(optimizer.param_groups, bases, strict=True):
        group["lr"] = base * factor
    return factor
