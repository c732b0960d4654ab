"""The paper's Eq. 1, as printed, in wrench form, in numpy, batched over N vehicles.

    phi''   = theta' psi' (Jy - Jz) / Jx + tau_x / Jx
    theta'' = phi' psi' (Jz - Jx) / Jy + tau_y / Jy
    psi''   = phi' theta' (Jx - Jy) / Jz + tau_z / Jz
    z''     = (T / m) cos(phi) cos(theta) - g
    x''     = (T / m) (cos(phi) sin(theta) cos(psi) + sin(phi) sin(psi))
    y''     = (T / m) (cos(phi) sin(theta) sin(psi) - sin(phi) cos(psi))

with (T, tau) = B f from the model's allocation (the paper's u1 and l u2, l u3, u4 on
the reference "+" vehicle) and Jx, Jy, Jz the diagonal of the inertia tensor (the paper's
principal moments). Eq. 1 describes the centre of mass; for a vehicle whose centre of
mass is off the body origin the conversion to and from `QuadState` (the body origin's
position and velocity) adds the offset exactly. Integrated with RK4, or with
semi-implicit Euler (velocities first) when the MJCF asks for MuJoCo's Euler.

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

from mjpid.sim.integrate import AnalyticModel
from mjpid.sim.state import QuadState, euler_rates_from_body_rates, quat_to_matrix
from mjpid.sim.vehicle import QuadrotorParams

POS, VEL, EULER, EULER_RATE = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)
STATE_SIZE = 12


class Eq1Model(AnalyticModel):
    """Eq. 1 of the paper with actuator thrusts as inputs (through the allocation B)."""

    name = "eq1"
    VELOCITIES = (VEL, EULER_RATE)

    def from_state(self, state: QuadState) -> np.ndarray:
        """Native state (N, 12) from a `QuadState`."""
        euler = state.euler
        x = np.empty((state.batch_size, STATE_SIZE))
        x[:, POS] = state.position
        x[:, VEL] = state.velocity
        x[:, EULER] = euler
        x[:, EULER_RATE] = euler_rates_from_body_rates(euler, state.body_rates)
        if self._offset:  # body origin -> centre of mass: p_c = p + R c, v_c = v + R (w x c)
            rot = quat_to_matrix(state.quaternion)
            x[:, POS] += rot @ self._com
            x[:, VEL] += np.einsum("nij,nj->ni", rot, np.cross(state.body_rates, self._com))
        return x

    def to_state(self, x: np.ndarray) -> QuadState:
        """`QuadState` from the native state (N, 12)."""
        state = QuadState.from_euler(x[:, POS], x[:, VEL], x[:, EULER], x[:, EULER_RATE])
        if not self._offset:
            return state
        rot = quat_to_matrix(state.quaternion)
        return QuadState(
            position=state.position - rot @ self._com,
            velocity=state.velocity
            - np.einsum("nij,nj->ni", rot, np.cross(state.body_rates, self._com)),
            quaternion=state.quaternion,
            body_rates=state.body_rates,
        )

    def __init__(self, params: QuadrotorParams):
        super().__init__(params)
        jx, jy, jz = (float(j) for j in params.inertia)
        # Eq. 1's coefficients, once: the parameters are frozen, and a single vehicle's
        # step is numpy per-call overhead, not arithmetic.
        self._gyro = ((jy - jz) / jx, (jz - jx) / jy, (jx - jy) / jz)
        self._inv_inertia = (1.0 / jx, 1.0 / jy, 1.0 / jz)

    def derivative(
        self, x: np.ndarray, inputs: np.ndarray, accel: np.ndarray | None = None
    ) -> np.ndarray:
        """dx/dt, shape=(N, 12), for the wrench (T, tau_x, tau_y, tau_z), shape=(N, 4), plus an external
        world-frame acceleration `accel` (force / m), m/s^2, shape=(N, 3)."""
        p = self.params
        gx, gy, gz = self._gyro
        ix, iy, iz = self._inv_inertia
        angles = x[:, EULER]
        cos, sin = np.cos(angles), np.sin(angles)
        cphi, ctheta, cpsi = cos[:, 0], cos[:, 1], cos[:, 2]
        sphi, stheta, spsi = sin[:, 0], sin[:, 1], sin[:, 2]
        dphi, dtheta, dpsi = x[:, 9], x[:, 10], x[:, 11]
        a = inputs[:, 0] / p.mass
        a_cphi = a * cphi
        dx = np.empty_like(x)
        dx[:, POS] = x[:, VEL]
        dx[:, 3] = a_cphi * stheta * cpsi + a * sphi * spsi
        dx[:, 4] = a_cphi * stheta * spsi - a * sphi * cpsi
        dx[:, 5] = a_cphi * ctheta - p.gravity
        if accel is not None:
            dx[:, VEL] += accel
        dx[:, EULER] = x[:, EULER_RATE]
        dx[:, 9] = gx * dtheta * dpsi + ix * inputs[:, 1]
        dx[:, 10] = gy * dphi * dpsi + iy * inputs[:, 2]
        dx[:, 11] = gz * dphi * dtheta + iz * inputs[:, 3]
        return dx

    def advance_positions(self, old: np.ndarray, new: np.ndarray, h: float) -> None:
        """Euler: positions and angles from the new velocities and angle rates."""
        new[:, POS] = old[:, POS] + h * new[:, VEL]
        new[:, EULER] = old[:, EULER] + h * new[:, EULER_RATE]
