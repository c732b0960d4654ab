"""The paper's three networks, one per SISO axis, all four axes in one batched pass.

Each layer holds a weight per axis, shape (A, in, out), and applies them with one
`baddbmm`: the nets are tiny, so the cost is per call, not per flop. Tensors are laid
out (A, B, features): A = 4 axes (roll, pitch, yaw, z), or 6 with the x/y outer-loop
agents (`AgentConfig.outer_agents`: then x, y follow), B = batch (environments or
transitions). float64 throughout, like the rest of mjpid.

- `SelfTuningNet` f_st (Eqs. 6-8): 7 inputs (u(t-1), u(t-2), s(t-1), s(t-2), e_p, e_i,
  e_d at t-1), sigmoid hidden layers, tanh output: three numbers in (-1, 1) that scale
  the gain range into K^d. The output layer starts at zero, so training starts from the
  static PID.
- `SysIdActor` (Eqs. 9-10): (u(t), s(t), s(t-1)) -> two heads for the mean and the
  spread of a Gaussian over s(t+1).
- `Critic` (Eq. 11): the same inputs -> v.
- The `return` objective adds a learned log-std of a Gaussian over the tuner's pre-tanh
  output, per axis and gain (`log_std`, shape (A, 1, 3)), and a value net per axis on
  the tracking state (`value`, 6 inputs, see `VALUE_INPUTS`; 12 with
  value_inputs = "tracking"), optionally with running statistics (`value_norm`).
- With `tuner_inputs = "plant"` the tuner takes 9 inputs (`tuner_input_size`).
- With `feedforward_gain = "learned"` the tuner has a fourth output per axis, the
  feed-forward's gain (`bounds.unit_gain`), and the log-std covers it: (A, 1, 4).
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
#: The return objective's value-net inputs per axis, each normalised by its config scale:
#: e_p(t) and e_i(t), e_d(t) (state, integral, rate scales), the rate of s(t) and the
#: reference's rate (r(t) - r(t-1)) / dt (rate scale), u(t-1) (command scale).
VALUE_INPUTS = 6
#: Extra value-net inputs of value_inputs = "tracking": the vehicle's position error
#: r - p (m) and velocity error r' - v (m/s), world frame, the same for every axis.
TRACKING_VALUE_INPUTS = 6
#: Extra tuner inputs of tuner_inputs = "plant": the low-passed identifier residual and
#: the feed-forward (see `mjpid.learning.agent`).
PLANT_INPUTS = 2


def value_input_size(value_inputs: str) -> int:
    """Inputs of the value net for AgentConfig.value_inputs ("axis" or "tracking")."""
    return VALUE_INPUTS + (TRACKING_VALUE_INPUTS if value_inputs == "tracking" else 0)


def tuner_input_size(tuner_inputs: str) -> int:
    """Inputs of the self-tuning net for AgentConfig.tuner_inputs ("paper" or "plant")."""
    return TUNER_INPUTS + (PLANT_INPUTS if tuner_inputs == "plant" else 0)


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

    def __init__(
        self,
        n_in: int,
        hidden: tuple[int, ...],
        n_out: int,
        *,
        zero_last: bool = False,
        axes: int = N_AXES,
    ):
        super().__init__()
        sizes = (n_in, *hidden)
        self.hidden = nn.ModuleList(AxisLinear(axes, a, b) for a, b in itertools.pairwise(sizes))
        self.out = AxisLinear(axes, sizes[-1], n_out, zero=zero_last)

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


def mlp_apply_numpy(
    layers: list[tuple[np.ndarray, np.ndarray]], x: np.ndarray, *, by_row: bool = False
) -> np.ndarray:
    """`mlp_apply` in numpy, for the no-grad rollout: one call per control step, where
    numpy's per-call overhead is about half of torch's (measured 6 vs 12 us per forward).
    x shape=(A, R, n) -> (A, R, m).

    by_row: each of the R rows through its own one-row product (a stack of R x (1, n)
    matmuls in one call), so that row i gets the numbers it gets alone, bit for bit:
    BLAS sums a block of R rows in another order than one row (an ulp apart), which
    would make a frozen controller's flight depend on the batch it flies in."""
    if by_row:
        rows = [(w[:, None], b[:, None]) for w, b in layers]  # (A, 1, n, h), (A, 1, 1, h)
        return mlp_apply_numpy(rows, x[..., None, :])[..., 0, :]
    for w, b in layers[:-1]:
        x = 0.5 + 0.5 * np.tanh(0.5 * (np.matmul(x, w) + b))  # sigmoid
    w, b = layers[-1]
    return np.matmul(x, w) + b


class SelfTuningNet(nn.Module):
    """f_st: normalised (u(t-1), u(t-2), s(t-1), s(t-2), e(t-1)[, plant inputs]) -> tanh(.)
    per gain; `mlp` gives the pre-squash outputs f, the gains' three first (then, with
    n_out = 4, the feed-forward gain's, squashed by `bounds.unit_gain`)."""

    def __init__(
        self,
        hidden: tuple[int, ...],
        n_in: int = TUNER_INPUTS,
        axes: int = N_AXES,
        n_out: int = 3,
    ):
        super().__init__()
        self.mlp = AxisMLP(n_in, hidden, n_out, zero_last=True, axes=axes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x shape=(A, B, n_in) -> (A, B, 3) in (-1, 1): the (Kp, Ki, Kd) adjustments."""
        return torch.tanh(self.mlp(x)[..., :3])


class SysIdActor(nn.Module):
    """Identification actor: normalised (u(t), s(t), backward rate) -> (mean head, spread head)."""

    def __init__(self, hidden: tuple[int, ...], axes: int = N_AXES):
        super().__init__()
        self.mlp = AxisMLP(SYSID_INPUTS, hidden, 2, axes=axes)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.mlp(x)
        return out[..., 0], out[..., 1]


class Critic(nn.Module):
    """Value of the identification actor's inputs: (A, B, 3) -> (A, B)."""

    def __init__(self, hidden: tuple[int, ...], axes: int = N_AXES):
        super().__init__()
        self.mlp = AxisMLP(SYSID_INPUTS, hidden, 1, axes=axes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.mlp(x)[..., 0]


def merge_moments(mean, var, count, batch: torch.Tensor, dim: int):
    """Running (mean, var, count) merged with `batch`'s moments along `dim` (Chan et al.'s
    parallel update, what SB3's RunningMeanStd does); returns the new triple."""
    b_mean = batch.mean(dim=dim, keepdim=True)
    b_var = batch.var(dim=dim, unbiased=False, keepdim=True)
    b_count = batch.shape[dim]
    total = count + b_count
    delta = b_mean - mean
    new_mean = mean + delta * (b_count / total)
    m2 = var * count + b_var * b_count + delta**2 * (count * b_count / total)
    return new_mean, m2 / total, total


class ValueNormalizer(nn.Module):
    """Running statistics of the return objective's value net (AgentConfig.value_normalization).

    Inputs: x_n = clip((x - mean) / sqrt(var + 1e-8), +-10) per axis and input, the
    moments merged from every update's batch (SB3's VecNormalize of observations).
    Returns: the net learns G in units of a running return standard deviation sigma
    about a running mean mu per axis, V = mu + sigma * net(x_n); when (mu, sigma) change
    the output layer is rescaled so V is unchanged (PopArt, van Hasselt et al. 2016,
    "preserving outputs precisely"). Buffers, so checkpoints carry them; statistics
    start at mean 0, variance 1 with the weight of `EPS_COUNT` samples.
    """

    EPS_COUNT = 1e-4
    CLIP = 10.0

    def __init__(self, axes: int, n_in: int):
        super().__init__()
        self.register_buffer("input_mean", torch.zeros(axes, 1, n_in, dtype=DTYPE))
        self.register_buffer("input_var", torch.ones(axes, 1, n_in, dtype=DTYPE))
        self.register_buffer("input_count", torch.tensor(self.EPS_COUNT, dtype=DTYPE))
        self.register_buffer("return_mean", torch.zeros(axes, 1, dtype=DTYPE))
        self.register_buffer("return_var", torch.ones(axes, 1, dtype=DTYPE))
        self.register_buffer("return_count", torch.tensor(self.EPS_COUNT, dtype=DTYPE))

    def inputs(self, x: torch.Tensor) -> torch.Tensor:
        """Standardised inputs, shape=(A, B, n) -> (A, B, n)."""
        z = (x - self.input_mean) / torch.sqrt(self.input_var + 1e-8)
        return z.clamp(-self.CLIP, self.CLIP)

    @property
    def return_std(self) -> torch.Tensor:
        """sigma per axis, shape=(A, 1) (floored at 1e-6)."""
        return torch.sqrt(self.return_var).clamp_min(1e-6)

    @torch.no_grad()
    def update_inputs(self, x: torch.Tensor) -> None:
        """Merge a batch of inputs, shape=(A, B, n)."""
        self.input_mean, self.input_var, self.input_count = merge_moments(
            self.input_mean, self.input_var, self.input_count, x, 1
        )

    @torch.no_grad()
    def update_returns(self, returns: torch.Tensor, out: AxisLinear) -> None:
        """Merge a batch of return targets, shape=(A, B), and rescale the value net's
        output layer `out` so V = mu + sigma * out(h) is preserved."""
        mu0, sigma0 = self.return_mean.clone(), self.return_std.clone()
        self.return_mean, self.return_var, self.return_count = merge_moments(
            self.return_mean, self.return_var, self.return_count, returns, 1
        )
        mu1, sigma1 = self.return_mean, self.return_std
        out.weight.mul_((sigma0 / sigma1)[:, :, None])
        out.bias.copy_(
            (sigma0[:, :, None] * out.bias + (mu0 - mu1)[:, :, None]) / sigma1[:, :, None]
        )


class AgentNets(nn.Module):
    """The four axes' self-tuning, identification and critic nets (and, for the return
    objective, the policy's log-std and the value net)."""

    def __init__(
        self,
        hidden: tuple[int, ...],
        *,
        tuner_inputs: int = TUNER_INPUTS,
        policy_log_std: float | None = None,
        axes: int = N_AXES,
        value_inputs: int = VALUE_INPUTS,
        value_normalization: bool = False,
        tuner_outputs: int = 3,
    ):
        """hidden: hidden-layer sizes; tuner_inputs: the tuner's input count;
        policy_log_std: if given, add the return objective's log-std (this initial value
        for every axis and gain) and value net; axes: SISO agents (4, or 6 with the x/y
        outer loop); value_inputs: the value net's input count; value_normalization:
        add its running statistics (`ValueNormalizer`, `value_norm`); tuner_outputs: 3
        gains, or 4 with the feed-forward's gain (`AgentConfig.tuner_outputs`)."""
        super().__init__()
        self.axes = axes
        self.tuner = SelfTuningNet(hidden, tuner_inputs, axes, tuner_outputs)
        self.actor = SysIdActor(hidden, axes)
        self.critic = Critic(hidden, axes)
        # Registered after the paper's nets, so their parameter order (and an older
        # checkpoint's optimiser state) is unchanged.
        self.log_std: nn.Parameter | None = None
        self.value: AxisMLP | None = None
        self.value_norm: ValueNormalizer | None = None
        if policy_log_std is not None:
            self.log_std = nn.Parameter(
                torch.full((axes, 1, tuner_outputs), policy_log_std, dtype=DTYPE)
            )
            self.value = AxisMLP(value_inputs, hidden, 1, axes=axes)
            if value_normalization:
                self.value_norm = ValueNormalizer(axes, value_inputs)

    @classmethod
    def for_config(cls, config) -> AgentNets:
        """The nets an `AgentConfig` asks for (sizes, objective, tuner inputs)."""
        nets = cls(
            config.hidden,
            tuner_inputs=tuner_input_size(config.tuner_inputs),
            policy_log_std=config.init_log_std if config.objective == "return" else None,
            axes=config.n_axes,
            value_inputs=value_input_size(config.value_inputs),
            value_normalization=config.value_normalization,
            tuner_outputs=config.tuner_outputs,
        )
        if config.identifier_prior == "nominal":  # start as the nominal plant: head_mu = 0
            with torch.no_grad():
                nets.actor.mlp.out.weight[..., 0] = 0.0
                nets.actor.mlp.out.bias[..., 0] = 0.0
        return nets

    def value_of(self, value_input: torch.Tensor) -> torch.Tensor:
        """The return objective's value V, shape=(A, B), of value-net inputs (A, B, n):
        the net's output, or with `value_norm` mu + sigma * net(standardised inputs)."""
        if self.value_norm is None:
            return self.value(value_input)[..., 0]
        norm = self.value_norm
        return norm.return_mean + norm.return_std * self.value(norm.inputs(value_input))[..., 0]

    def tuner_parameters(self, with_value: bool = True) -> list[nn.Parameter]:
        """The tuner's, and the return objective's log-std and (with_value) value net
        (lr_tuner)."""
        out = list(self.tuner.parameters())
        if self.log_std is not None:
            out += [self.log_std, *(self.value.parameters() if with_value else ())]
        return out

    def sysid_parameters(self) -> list[nn.Parameter]:
        return list(self.actor.parameters()) + list(self.critic.parameters())
