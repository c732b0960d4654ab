"""Full Newton-Euler rigid-body multirotor in numpy, batched over N vehicles.

    tau, T = B f                                 the model's allocation (about the COM)
    omega' = J^-1 (tau - omega x J omega)        full inertia tensor J, body frame
    a_c = R e3 T / m - g e3                      the centre of mass, world frame
    v'  = a_c - R (omega' x c + omega x (omega x c))
    p'  = v,   q' = q * (0, omega) / 2

with p, v the body origin's position and velocity (the free joint's, as MuJoCo's qpos
and qvel hold them) and c the centre of mass in the body frame: p = p_c - R c.

Integrated as the MJCF asks (`QuadrotorParams.integrator`), so the two agree to
round-off: classic RK4 on the 13-vector (quaternion as a plain 4-vector, renormalised
after each step), the form MuJoCo's RK4 takes for a free joint (Lie-group RK4, with
stage orientations from the exponential map, differs from it by about 1e-9 rad per step
at 5 rad/s); or MuJoCo's semi-implicit Euler: velocities first, then the position with
the new velocity and the quaternion rotated by the new angular velocity over the step
(MuJoCo's mju_quatIntegrate).

Native state x, shape=(N, 13), MuJoCo's free-joint layout: position (3), quaternion
w, x, y, z (3:7), world linear velocity (7:10), body angular velocity (10:13).
"""

from __future__ import annotations

import numpy as np

from mjpid.sim.integrate import AnalyticModel
from mjpid.sim.state import QuadState, rows_times
from mjpid.sim.vehicle import QuadrotorParams

POS, QUAT, VEL, OMEGA = slice(0, 3), slice(3, 7), slice(7, 10), slice(10, 13)
STATE_SIZE = 13


class RigidBodyModel(AnalyticModel):
    """Newton-Euler multirotor with actuator thrusts as inputs (through the allocation B)."""

    name = "rigid_body"
    VELOCITIES = (VEL, OMEGA)

    def __init__(self, params: QuadrotorParams):
        super().__init__(params)
        tensor = np.asarray(params.inertia_tensor, dtype=float)
        self._diagonal = bool(np.all(tensor == np.diag(np.diag(tensor))))
        self._inertia = np.diag(tensor).copy()
        self._tensor = tensor
        self._tensor_inv = np.linalg.inv(tensor)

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
        """dx/dt, shape=(N, 13), for a body-frame wrench (T N, tau_x, tau_y, tau_z N m about
        the centre of mass), (N, 4), plus an external world-frame acceleration of the centre
        of mass `accel` (force / m), m/s^2, (N, 3).

        Written out by component: for a handful of vehicles numpy's per-call overhead,
        not arithmetic, is the cost.
        """
        p = self.params
        w, qx, qy, qz = x[:, 3], x[:, 4], x[:, 5], x[:, 6]
        wx, wy, wz = x[:, 10], x[:, 11], x[:, 12]
        dx = np.empty_like(x)
        dx[:, POS] = x[:, VEL]
        # q' = q * (0, omega) / 2
        dx[:, 3] = -0.5 * (qx * wx + qy * wy + qz * wz)
        dx[:, 4] = 0.5 * (w * wx + qy * wz - qz * wy)
        dx[:, 5] = 0.5 * (w * wy - qx * wz + qz * wx)
        dx[:, 6] = 0.5 * (w * wz + qx * wy - qy * wx)
        # v' = R e3 T / m - g e3, R from the normalised quaternion (stage quaternions drift
        # off the unit sphere): the third column of R(q) / |q|^2.
        a = wrench[:, 0] / p.mass
        norm2 = w * w + qx * qx + qy * qy + qz * qz
        s = 2.0 * a / norm2
        dx[:, 7] = s * (qx * qz + w * qy)
        dx[:, 8] = s * (qy * qz - w * qx)
        dx[:, 9] = a - s * (qx * qx + qy * qy) - p.gravity
        if accel is not None:
            dx[:, VEL] += accel
        # omega' = J^-1 (tau - omega x J omega)
        if self._diagonal:
            jx, jy, jz = self._inertia
            dx[:, 10] = (wrench[:, 1] - (jz - jy) * wy * wz) / jx
            dx[:, 11] = (wrench[:, 2] - (jx - jz) * wz * wx) / jy
            dx[:, 12] = (wrench[:, 3] - (jy - jx) * wx * wy) / jz
        else:
            omega = x[:, OMEGA]
            gyro = np.cross(omega, rows_times(omega, self._tensor))
            dx[:, OMEGA] = rows_times(wrench[:, 1:] - gyro, self._tensor_inv)
        if self._offset:
            # The origin's acceleration: a_c - R (omega' x c + omega x (omega x c)).
            omega = x[:, OMEGA]
            c = self._com
            rel = np.cross(dx[:, OMEGA], c) + np.cross(omega, np.cross(omega, c))
            rot = _rotation(x[:, QUAT], norm2)
            dx[:, VEL] -= np.einsum("nij,nj->ni", rot, rel)
        return dx

    def advance_positions(self, old: np.ndarray, new: np.ndarray, h: float) -> None:
        """Euler: position from the new velocity, attitude from the new body rates."""
        new[:, POS] = old[:, POS] + h * new[:, VEL]
        new[:, QUAT] = quat_integrate(old[:, QUAT], new[:, OMEGA], h)

    def after_rk4_step(self, x: np.ndarray) -> None:
        """Renormalise the quaternion, as MuJoCo does."""
        x[:, QUAT] /= np.linalg.norm(x[:, QUAT], axis=1, keepdims=True)


def _rotation(quat: np.ndarray, norm2: np.ndarray) -> np.ndarray:
    """R(q / |q|), shape=(N, 3, 3), for quaternions (N, 4) with squared norms norm2 (N,)."""
    w, x, y, z = quat[:, 0], quat[:, 1], quat[:, 2], quat[:, 3]
    s = 2.0 / norm2
    rot = np.empty((len(quat), 3, 3))
    rot[:, 0, 0] = 1.0 - s * (y * y + z * z)
    rot[:, 0, 1] = s * (x * y - w * z)
    rot[:, 0, 2] = s * (x * z + w * y)
    rot[:, 1, 0] = s * (x * y + w * z)
    rot[:, 1, 1] = 1.0 - s * (x * x + z * z)
    rot[:, 1, 2] = s * (y * z - w * x)
    rot[:, 2, 0] = s * (x * z - w * y)
    rot[:, 2, 1] = s * (y * z + w * x)
    rot[:, 2, 2] = 1.0 - s * (x * x + y * y)
    return rot


def quat_integrate(quat: np.ndarray, omega: np.ndarray, h: float) -> np.ndarray:
    """MuJoCo's mju_quatIntegrate, batched: normalise q, then q * (cos(a/2), n sin(a/2))
    with a = h |omega| and n = omega / |omega| (body-frame rates), shape=(N, 4)."""
    q = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    speed = np.linalg.norm(omega, axis=1)
    angle = h * speed
    with np.errstate(divide="ignore", invalid="ignore"):
        axis = np.where(speed[:, None] > 0.0, omega / speed[:, None], 0.0)
    half = 0.5 * angle
    r = np.empty_like(q)
    r[:, 0] = np.cos(half)
    r[:, 1:] = axis * np.sin(half)[:, None]
    aw, ax, ay, az = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    bw, bx, by, bz = r[:, 0], r[:, 1], r[:, 2], r[:, 3]
    out = np.empty_like(q)
    out[:, 0] = aw * bw - ax * bx - ay * by - az * bz
    out[:, 1] = aw * bx + ax * bw + ay * bz - az * by
    out[:, 2] = aw * by - ax * bz + ay * bw + az * bx
    out[:, 3] = aw * bz + ax * by - ay * bx + az * bw
    return out
