"""What the analytic models (`eq1`, `rigid_body`) share: the two integrators, mirroring
what the MJCF asks MuJoCo for (classic RK4 and MuJoCo's semi-implicit Euler), and
`AnalyticModel.step`, which holds the actuators' wrench and an external force over the
steps. One home for both, so the two models integrate alike. States are laid out
(N, k): N vehicles."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mjpid.sim.mixer import Mixer
from mjpid.sim.vehicle import QuadrotorParams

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


class AnalyticModel:
    """Base of the analytic models: the vehicle, its mixer and physics step, and `step`.

    A model gives `derivative(x, wrench, accel)` (dx/dt, (N, k)), `VELOCITIES` (the
    velocity coordinates, which Euler advances first) and `advance_positions(old, new, h)`
    (Euler's position update from the new velocities), and may fix a state in place
    after each RK4 step (`after_rk4_step`).
    """

    VELOCITIES: tuple[slice, ...] = ()

    def __init__(self, params: QuadrotorParams):
        self.params = params
        self.mixer = Mixer(params)
        self.timestep = params.timestep
        self._com = np.asarray(params.com, dtype=float)
        self._offset = bool(np.any(self._com != 0.0))

    def derivative(
        self, x: np.ndarray, wrench: np.ndarray, accel: np.ndarray | None = None
    ) -> np.ndarray:
        raise NotImplementedError

    def advance_positions(self, old: np.ndarray, new: np.ndarray, h: float) -> None:
        raise NotImplementedError

    def after_rk4_step(self, x: np.ndarray) -> None:
        """Nothing by default."""

    def step(
        self,
        x: np.ndarray,
        thrusts: np.ndarray,
        n_steps: int = 1,
        force: np.ndarray | None = None,
    ) -> np.ndarray:
        """Advance `n_steps` steps of `timestep` s (the model's integrator) with actuator
        thrusts held, N, (N, n_rotors), and an external world-frame force at the centre
        of mass held, N, (N, 3) (as MuJoCo's xfrc_applied).

        Thrusts are clamped to the actuator range first, as MuJoCo clamps ctrl.
        """
        f = np.clip(thrusts, self.params.thrust_min, self.params.thrust_max)
        wrench = self.mixer.inputs(f)
        accel = None if force is None else np.asarray(force, float) / self.params.mass

        def derivative(state):
            return self.derivative(state, wrench, accel)

        h = self.timestep
        if self.params.integrator == "EULER":
            return semi_implicit_euler(
                derivative, x, h, n_steps, list(self.VELOCITIES), self.advance_positions
            )
        return rk4(derivative, x, h, n_steps, after_step=self.after_rk4_step)
