"""Full Newton-Euler rigid-body quadrotor in numpy, batched over N vehicles.

    p' = v                                   world frame
    v' = R e3 u1 / m - g e3                  thrust along body z
    q' = q * (0, omega) / 2                  omega in the body frame
    omega' = J^-1 (tau - omega x J omega)    tau = (l u2, l u3, u4)

Integrated with classic RK4 on the 13-vector (quaternion as a plain 4-vector,
q' = q * (0, omega) / 2, renormalised after each step), the form MuJoCo 4's RK4 takes
for a free joint; the same ODE and the same integrator, so the two agree to round-off.
(Lie-group RK4, with stage orientations from the exponential map, differs from it by
about 1e-9 rad per step at 5 rad/s.)

Native state x, shape=(N, 13), MuJoCo's free-joint layout: position (3), quaternion
w, x, y, z (3:7), world linear velocity (7:10), body angular velocity (10:13).
"""

from __future__ import annotations

import numpy as np

from mjpid.sim.mixer import Mixer
from mjpid.sim.state import QuadState
from mjpid.sim.vehicle import QuadrotorParams

POS, QUAT, VEL, OMEGA = slice(0, 3), slice(3, 7), slice(7, 10), slice(10, 13)
STATE_SIZE = 13


class RigidBodyModel:
    """Newton-Euler quadrotor with rotor thrusts as inputs (through the Eq. 2 mixer)."""

    name = "rigid_body"

    def __init__(self, params: QuadrotorParams):
        self.params = params
        self.mixer = Mixer(params)
        self.timestep = params.timestep
        self._inertia = np.asarray(params.inertia, dtype=float)

    def from_state(self, state: QuadState) -> np.ndarray:
        """Native state (N, 13) from a `QuadState`."""
        x = np.empty((state.batch_size, STATE_SIZE))
        x[:, POS] = state.position
        x[:, QUAT] = state.quaternion
        x[:, VEL] = state.velocity
        x[:, OMEGA] = state.body_rates
        return x

    def to_state(self, x: np.ndarray) -> QuadState:
        """`QuadState` from the native state (N, 13)."""
        return QuadState(
            position=x[:, POS].copy(),
            velocity=x[:, VEL].copy(),
            quaternion=x[:, QUAT].copy(),
            body_rates=x[:, OMEGA].copy(),
        )

    def derivative(
        self, x: np.ndarray, wrench: np.ndarray, accel: np.ndarray | None = None
    ) -> np.ndarray:
        """dx/dt, shape=(N, 13), for a body-frame wrench (F_z N, tau_x, tau_y, tau_z N m), (N, 4),
        plus an external world-frame acceleration `accel` (force / m), m/s^2, (N, 3).

        Written out by component: for a handful of vehicles numpy's per-call overhead,
        not arithmetic, is the cost.
        """
        p = self.params
        jx, jy, jz = self._inertia
        w, qx, qy, qz = x[:, 3], x[:, 4], x[:, 5], x[:, 6]
        wx, wy, wz = x[:, 10], x[:, 11], x[:, 12]
        dx = np.empty_like(x)
        dx[:, POS] = x[:, VEL]
        # q' = q * (0, omega) / 2
        dx[:, 3] = -0.5 * (qx * wx + qy * wy + qz * wz)
        dx[:, 4] = 0.5 * (w * wx + qy * wz - qz * wy)
        dx[:, 5] = 0.5 * (w * wy - qx * wz + qz * wx)
        dx[:, 6] = 0.5 * (w * wz + qx * wy - qy * wx)
        # v' = R e3 u1 / m - g e3, R from the normalised quaternion (stage quaternions drift
        # off the unit sphere): the third column of R(q) / |q|^2.
        a = wrench[:, 0] / p.mass
        s = 2.0 * a / (w * w + qx * qx + qy * qy + qz * qz)
        dx[:, 7] = s * (qx * qz + w * qy)
        dx[:, 8] = s * (qy * qz - w * qx)
        dx[:, 9] = a - s * (qx * qx + qy * qy) - p.gravity
        if accel is not None:
            dx[:, VEL] += accel
        # omega' = J^-1 (tau - omega x J omega)
        dx[:, 10] = (wrench[:, 1] - (jz - jy) * wy * wz) / jx
        dx[:, 11] = (wrench[:, 2] - (jx - jz) * wz * wx) / jy
        dx[:, 12] = (wrench[:, 3] - (jy - jx) * wx * wy) / jz
        return dx

    def step(
        self,
        x: np.ndarray,
        thrusts: np.ndarray,
        n_steps: int = 1,
        force: np.ndarray | None = None,
    ) -> np.ndarray:
        """Advance `n_steps` RK4 steps of `timestep` s with rotor thrusts held, N, (N, 4),
        and an external world-frame force at the centre of mass held, N, (N, 3) (as
        MuJoCo's xfrc_applied).

        Thrusts are clamped to the actuator range first, as MuJoCo clamps ctrl.
        """
        f = np.clip(thrusts, self.params.thrust_min, self.params.thrust_max)
        wrench = self.mixer.body_wrench(self.mixer.inputs(f))
        acc = None if force is None else np.asarray(force, float) / self.params.mass
        h = self.timestep
        for _ in range(n_steps):
            k1 = self.derivative(x, wrench, acc)
            k2 = self.derivative(x + 0.5 * h * k1, wrench, acc)
            k3 = self.derivative(x + 0.5 * h * k2, wrench, acc)
            k4 = self.derivative(x + h * k3, wrench, acc)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            x[:, QUAT] /= np.linalg.norm(x[:, QUAT], axis=1, keepdims=True)
        return x
