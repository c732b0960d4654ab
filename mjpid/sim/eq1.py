"""The paper's Eq. 1, exactly as printed, in numpy, batched over N vehicles, RK4.

    phi''   = theta' psi' (Jy - Jz) / Jx + (l / Jx) u2
    theta'' = phi' psi' (Jz - Jx) / Jy + (l / Jy) u3
    psi''   = phi' theta' (Jx - Jy) / Jz + (1 / Jz) u4
    z''     = (u1 / m) cos(phi) cos(theta) - g
    x''     = (u1 / m) (cos(phi) sin(theta) cos(psi) + sin(phi) sin(psi))
    y''     = (u1 / m) (cos(phi) sin(theta) sin(psi) - sin(phi) cos(psi))

It treats the Euler-angle rates as body rates: exact at level attitude, an
approximation that grows with tilt (`mjpid validate` measures how fast). The z'' line
uses cos(phi) of the state; a public implementation of this model used
``np.cos([0])`` there, silently dropping the tilt from the altitude dynamics.

Native state x, shape=(N, 12): position (3) and velocity (3) in the world frame,
ZYX Euler angles (3) and their rates (3). Converting to `QuadState` uses the exact
kinematic relation between Euler rates and body rates.
"""

from __future__ import annotations

import numpy as np

from mjpid.sim.mixer import Mixer
from mjpid.sim.state import QuadState, euler_rates_from_body_rates
from mjpid.sim.vehicle import QuadrotorParams

POS, VEL, EULER, EULER_RATE = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)
STATE_SIZE = 12


class Eq1Model:
    """Eq. 1 of the paper with rotor thrusts as inputs (through the Eq. 2 mixer)."""

    name = "eq1"

    def __init__(self, params: QuadrotorParams):
        self.params = params
        self.mixer = Mixer(params)
        self.timestep = params.timestep

    def from_state(self, state: QuadState) -> np.ndarray:
        """Native state (N, 12) from a `QuadState`."""
        euler = state.euler
        x = np.empty((state.batch_size, STATE_SIZE))
        x[:, POS] = state.position
        x[:, VEL] = state.velocity
        x[:, EULER] = euler
        x[:, EULER_RATE] = euler_rates_from_body_rates(euler, state.body_rates)
        return x

    def to_state(self, x: np.ndarray) -> QuadState:
        """`QuadState` from the native state (N, 12)."""
        return QuadState.from_euler(x[:, POS], x[:, VEL], x[:, EULER], x[:, EULER_RATE])

    def derivative(
        self, x: np.ndarray, inputs: np.ndarray, accel: np.ndarray | None = None
    ) -> np.ndarray:
        """dx/dt, shape=(N, 12), for inputs (u1, u2, u3, u4), shape=(N, 4), plus an external
        world-frame acceleration `accel` (force / m), m/s^2, shape=(N, 3)."""
        p = self.params
        jx, jy, jz = p.inertia
        m, g, l = p.mass, p.gravity, p.arm_length
        phi, theta, psi = x[:, 6], x[:, 7], x[:, 8]
        dphi, dtheta, dpsi = x[:, 9], x[:, 10], x[:, 11]
        u1, u2, u3, u4 = inputs[:, 0], inputs[:, 1], inputs[:, 2], inputs[:, 3]
        cphi, sphi = np.cos(phi), np.sin(phi)
        ctheta, stheta = np.cos(theta), np.sin(theta)
        cpsi, spsi = np.cos(psi), np.sin(psi)
        a = u1 / m
        dx = np.empty_like(x)
        dx[:, POS] = x[:, VEL]
        dx[:, 3] = a * (cphi * stheta * cpsi + sphi * spsi)
        dx[:, 4] = a * (cphi * stheta * spsi - sphi * cpsi)
        dx[:, 5] = a * cphi * ctheta - g
        if accel is not None:
            dx[:, VEL] += accel
        dx[:, EULER] = x[:, EULER_RATE]
        dx[:, 9] = dtheta * dpsi * (jy - jz) / jx + l / jx * u2
        dx[:, 10] = dphi * dpsi * (jz - jx) / jy + l / jy * u3
        dx[:, 11] = dphi * dtheta * (jx - jy) / jz + u4 / jz
        return dx

    def step(
        self,
        x: np.ndarray,
        thrusts: np.ndarray,
        n_steps: int = 1,
        force: np.ndarray | None = None,
    ) -> np.ndarray:
        """Advance `n_steps` RK4 steps of `timestep` s with rotor thrusts held, N, (N, 4),
        and an external world-frame force at the centre of mass held, N, (N, 3).

        Thrusts are clamped to the actuator range first, as MuJoCo clamps ctrl.
        """
        f = np.clip(thrusts, self.params.thrust_min, self.params.thrust_max)
        u = self.mixer.inputs(f)
        acc = None if force is None else np.asarray(force, float) / self.params.mass
        h = self.timestep
        for _ in range(n_steps):
            k1 = self.derivative(x, u, acc)
            k2 = self.derivative(x + 0.5 * h * k1, u, acc)
            k3 = self.derivative(x + 0.5 * h * k2, u, acc)
            k4 = self.derivative(x + h * k3, u, acc)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return x
