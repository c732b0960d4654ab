"""Gain bounds: how a tuner's output becomes a multiplier of the static gains K^s (and,
with `AgentConfig.feedforward_gain = "learned"`, the feed-forward's gain, `unit_gain`).

One home for the mapping used by the adaptive PID's rollout (numpy), its objectives
(torch) and the Gymnasium gain-tuning env. With bounds (lo, hi), lo < 1 < hi, and f the
tuner's pre-tanh output,

    m(f) = lo + (hi - lo) sigmoid(2 f + b),   sigmoid(b) = (1 - lo) / (hi - lo),

so m runs smoothly from lo to hi and m(0) = 1 (an untrained tuner is the static PID).
Written on a = tanh(f) in (-1, 1) (what the tuner net and the gym action give):

    m(a) = 1 + h (1 - t0^2) a / (1 + t0 a),   h = (hi - lo) / 2,  t0 = tanh(b / 2)
                                                = (2 - lo - hi) / (hi - lo),

which is exactly 1 at a = 0, lo at a = -1 and hi at a = +1; for symmetric bounds
(1 - r, 1 + r) it is today's 1 + r a = 1 + r tanh(f), to the last bit (t0 = 0).
`lo == hi == 1` (no adaptation) is allowed: m = 1.
"""

from __future__ import annotations

import math

import numpy as np

from mjpid.errors import ConfigError

#: The paper's reading (K^s (1 +- 0.5 tanh)) and the wide variant of issue 12.
DEFAULT_BOUNDS = (0.5, 1.5)
WIDE_BOUNDS = (0.25, 3.0)


def check_bounds(bounds: tuple[float, float], name: str = "gain_bounds") -> None:
    """ConfigError (one line) unless 0 < lo < 1 < hi, or lo == hi == 1."""
    lo, hi = bounds
    if lo == hi == 1.0:
        return
    if not 0.0 < lo < 1.0 < hi:
        raise ConfigError(
            f"{name} must satisfy 0 < low < 1 < high (multipliers of the static gains; "
            f"1 is the static PID), got [{lo}, {hi}]"
        )


def _coefficients(bounds: tuple[float, float]) -> tuple[float, float]:
    """(k, t0) of m(a) = 1 + k a / (1 + t0 a)."""
    lo, hi = bounds
    if hi == lo:
        return 0.0, 0.0
    t0 = (2.0 - lo - hi) / (hi - lo)
    return 0.5 * (hi - lo) * (1.0 - t0 * t0), t0


def gain_multiplier(a, bounds: tuple[float, float]):
    """m(a) for a = tanh(f), elementwise; a numpy array or a torch tensor (autograd
    passes through). The result has a's type and shape."""
    k, t0 = _coefficients(bounds)
    if t0 == 0.0:  # symmetric bounds: exactly 1 + r a
        return 1.0 + k * a
    return 1.0 + k * a / (1.0 + t0 * a)


def legacy_gain_range(r: float) -> tuple[float, float]:
    """Bounds of a config written before gain_bounds: gain_range r meant K^s (1 + r tanh)."""
    if isinstance(r, bool) or not isinstance(r, int | float) or not 0.0 <= r < 1.0:
        raise ConfigError(f"gain_range must be a number in [0, 1) (gains stay positive), got {r!r}")
    return (1.0 - r, 1.0 + r)


def unit_gain(f, init: float):
    """The feed-forward gain g in (0, 1) of a tuner output f (pre-squash), elementwise:
    g = sigmoid(2 f + b), sigmoid(b) = init, so a zero output (an untrained tuner) gives
    `init`; the same slope in f as `gain_multiplier`'s sigmoid(2 f + b). A numpy array
    or a torch tensor (autograd passes through); numpy saturates to exactly 0 or 1 for
    |2 f + b| > ~37."""
    z = 2.0 * f + math.log(init / (1.0 - init))
    if isinstance(z, np.ndarray | float):
        return 0.5 + 0.5 * np.tanh(0.5 * z)  # sigmoid without overflow
    return z.sigmoid()  # a torch tensor (not imported here: the gym envs need no torch)
