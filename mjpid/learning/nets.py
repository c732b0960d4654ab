"""The paper's three networks, one per SISO axis, all four axes in one batched pass.

Each layer holds a weight per axis, shape (A, in, out), and applies them with one
`baddbmm`: the nets are tiny, so the cost is per call, not per flop. Tensors are laid
out (A, B, features): A = 4 axes (roll, pitch, yaw, z), B = batch (environments or
transitions). float64 throughout, like the rest of mjpid.

- `SelfTuningNet` f_st (Eqs. 6-8): 7 inputs (u(t-1), u(t-2), s(t-1), s(t-2), e_p, e_i,
  e_d at t-1), sigmoid hidden layers, tanh output: three numbers in (-1, 1) that scale
  the gain range into K^d. The output layer starts at zero, so training starts from the
  static PID.
- `SysIdActor` (Eqs. 9-10): (u(t), s(t), s(t-1)) -> two heads for the mean and the
  spread of a Gaussian over s(t+1).
- `Critic` (Eq. 11): the same inputs -> v.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import torch
from torch import nn

DTYPE = torch.float64
N_AXES = 4
TUNER_INPUTS = 7
SYSID_INPUTS = 3


class AxisLinear(nn.Module):
    """A independent affine maps x_a W_a + b_a in one batched matmul."""

    def __init__(self, axes: int, n_in: int, n_out: int, *, zero: bool = False):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(axes, n_in, n_out, dtype=DTYPE))
        self.bias = nn.Parameter(torch.zeros(axes, 1, n_out, dtype=DTYPE))
        if zero:
            nn.init.zeros_(self.weight)
        else:  # nn.Linear's default: U(-1/sqrt(in), 1/sqrt(in)) for weights and bias
            bound = 1.0 / math.sqrt(n_in)
            nn.init.uniform_(self.weight, -bound, bound)
            nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x shape=(A, B, in) -> shape=(A, B, out)."""
        return torch.baddbmm(self.bias, x, self.weight)


class AxisMLP(nn.Module):
    """Sigmoid MLP per axis; the last layer is linear (the caller applies its squashing)."""

    def __init__(self, n_in: int, hidden: tuple[int, ...], n_out: int, *, zero_last: bool = False):
        super().__init__()
        sizes = (n_in, *hidden)
        self.hidden = nn.ModuleList(AxisLinear(N_AXES, a, b) for a, b in itertools.pairwise(sizes))
        self.out = AxisLinear(N_AXES, sizes[-1], n_out, zero=zero_last)

    def layers(self, detach: bool = False) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """(weight, bias) of every layer, in order; detached copies share storage."""
        out = [(m.weight, m.bias) for m in (*self.hidden, self.out)]
        return [(w.detach(), b.detach()) for w, b in out] if detach else out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return mlp_apply(self.layers(), x)


def mlp_apply(layers: list[tuple[torch.Tensor, torch.Tensor]], x: torch.Tensor) -> torch.Tensor:
    """The MLP as a function of its layers: sigmoid hidden layers, linear output.

    Used with the module's own parameters, with detached ones (a frozen copy for the
    tracking objective's tuner loss), and in the no-grad rollout.
    """
    for w, b in layers[:-1]:
        x = torch.sigmoid(torch.baddbmm(b, x, w))
    w, b = layers[-1]
    return torch.baddbmm(b, x, w)


def numpy_layers(
    layers: list[tuple[torch.Tensor, torch.Tensor]],
) -> list[tuple[np.ndarray, np.ndarray]]:
    """numpy views of (weight, bias) that share the parameters' storage: in-place updates
    (optimiser steps, `copy_`, `load_state_dict`) show through. Take them again after
    anything that moves the storage (e.g. `share_memory_()`)."""
    return [(w.detach().numpy(), b.detach().numpy()) for w, b in layers]


def mlp_apply_numpy(layers: list[tuple[np.ndarray, np.ndarray]], x: np.ndarray) -> np.ndarray:
    """`mlp_apply` in numpy, for the no-grad rollout: one call per control step, where
    numpy's per-call overhead is about half of torch's (measured 6 vs 12 us per forward)."""
    for w, b in layers[:-1]:
        x = 0.5 + 0.5 * np.tanh(0.5 * (np.matmul(x, w) + b))  # sigmoid
    w, b = layers[-1]
    return np.matmul(x, w) + b


class SelfTuningNet(nn.Module):
    """f_st: normalised (u(t-1), u(t-2), s(t-1), s(t-2), e(t-1)) -> tanh(.) per gain."""

    def __init__(self, hidden: tuple[int, ...]):
        super().__init__()
        self.mlp = AxisMLP(TUNER_INPUTS, hidden, 3, zero_last=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x shape=(A, B, 7) -> (A, B, 3) in (-1, 1): the (Kp, Ki, Kd) adjustments."""
        return torch.tanh(self.mlp(x))


class SysIdActor(nn.Module):
    """Identification actor: normalised (u(t), s(t), backward rate) -> (mean head, spread head)."""

    def __init__(self, hidden: tuple[int, ...]):
        super().__init__()
        self.mlp = AxisMLP(SYSID_INPUTS, hidden, 2)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.mlp(x)
        return out[..., 0], out[..., 1]


class Critic(nn.Module):
    """Value of the identification actor's inputs: (A, B, 3) -> (A, B)."""

    def __init__(self, hidden: tuple[int, ...]):
        super().__init__()
        self.mlp = AxisMLP(SYSID_INPUTS, hidden, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.mlp(x)[..., 0]


class AgentNets(nn.Module):
    """The four axes' self-tuning, identification and critic nets."""

    def __init__(self, hidden: tuple[int, ...]):
        super().__init__()
        self.tuner = SelfTuningNet(hidden)
        self.actor = SysIdActor(hidden)
        self.critic = Critic(hidden)

    def tuner_parameters(self) -> list[nn.Parameter]:
        return list(self.tuner.parameters())

    def sysid_parameters(self) -> list[nn.Parameter]:
        return list(self.actor.parameters()) + list(self.critic.parameters())
