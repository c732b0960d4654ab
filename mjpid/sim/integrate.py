"""The two integrators of the analytic models (`eq1`, `rigid_body`), mirroring what the
MJCF asks MuJoCo for: classic RK4 and MuJoCo's semi-implicit Euler. One home for both,
so the two models integrate alike. States are laid out (N, k): N vehicles."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

Derivative = Callable[[np.ndarray], np.ndarray]


def rk4(
    derivative: Derivative,
    x: np.ndarray,
    h: float,
    n_steps: int,
    after_step: Callable[[np.ndarray], None] | None = None,
) -> np.ndarray:
    """`n_steps` classic RK4 steps of h s; after_step(x) may fix x in place after each
    (the rigid body renormalises its quaternion, as MuJoCo does)."""
    for _ in range(n_steps):
        k1 = derivative(x)
        k2 = derivative(x + 0.5 * h * k1)
        k3 = derivative(x + 0.5 * h * k2)
        k4 = derivative(x + h * k3)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if after_step is not None:
            after_step(x)
    return x


def semi_implicit_euler(
    derivative: Derivative,
    x: np.ndarray,
    h: float,
    n_steps: int,
    velocities: list[slice],
    advance_positions: Callable[[np.ndarray, np.ndarray, float], None],
) -> np.ndarray:
    """`n_steps` of MuJoCo's Euler: the velocity coordinates (`velocities`) advance with
    their derivative first, then advance_positions(x, new, h) fills the position
    coordinates of `new` from x and the new velocities."""
    for _ in range(n_steps):
        dx = derivative(x)
        new = np.empty_like(x)
        for v in velocities:
            new[:, v] = x[:, v] + h * dx[:, v]
        advance_positions(x, new, h)
        x = new
    return x
