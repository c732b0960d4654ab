"""The one state convention shared by MuJoCo, Eq. 1 and the rigid-body model.

Frames: world (inertial) frame with z up; body frame x forward, y left, z up.
Attitude: unit quaternion q = (w, x, y, z) rotating body vectors into the world frame,
equivalently ZYX Euler angles (phi roll about x, theta pitch about y, psi yaw about z),
R = Rz(psi) Ry(theta) Rx(phi). All functions take a leading batch shape (..., k).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np


def rows_times(x: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """x @ matrix.T row by row: matrix (m, n) times each row of x, shape=(..., n) ->
    (..., m). The same sums in the same order whatever x's leading shape: matmul hands a
    stack of rows to BLAS, whose sums (blocking, fused multiply-adds) depend on how many
    rows there are, so a vehicle's numbers would depend on the batch it flies in; einsum's
    own loop does not (and gives a single 4-vector what matmul gives it)."""
    return np.einsum("...j,ij->...i", x, matrix)


def quat_to_euler(quat: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (phi, theta, psi), rad, shape=(..., 3), from quaternions (..., 4)."""
    q = np.asarray(quat, dtype=float)
    if q.ndim == 1:  # one attitude: scalar math, no per-call numpy overhead
        w, x, y, z = q.tolist()
        return np.array(
            [
                math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)),
                math.asin(min(max(2.0 * (w * y - z * x), -1.0), 1.0)),
                math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)),
            ]
        )
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty((*q.shape[:-1], 3))
    out[..., 0] = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    out[..., 1] = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    out[..., 2] = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return out


def euler_to_quat(euler: np.ndarray) -> np.ndarray:
    """Quaternions (w, x, y, z), shape=(..., 4), from ZYX Euler angles (..., 3), rad."""
    half = 0.5 * np.asarray(euler, dtype=float)
    cr, cp, cy = np.cos(half[..., 0]), np.cos(half[..., 1]), np.cos(half[..., 2])
    sr, sp, sy = np.sin(half[..., 0]), np.sin(half[..., 1]), np.sin(half[..., 2])
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices body -> world, shape=(..., 3, 3), from unit quaternions (..., 4)."""
    w, x, y, z = np.moveaxis(np.asarray(quat, dtype=float), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of quaternions (..., 4)."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def euler_rate_matrix(euler: np.ndarray) -> np.ndarray:
    """W(phi, theta), shape=(..., 3, 3), with euler_rates = W @ body_rates (ZYX angles)."""
    phi, theta = euler[..., 0], euler[..., 1]
    sp, cp = np.sin(phi), np.cos(phi)
    ct, tt = np.cos(theta), np.tan(theta)
    one, zero = np.ones_like(phi), np.zeros_like(phi)
    return np.stack(
        [
            np.stack([one, sp * tt, cp * tt], -1),
            np.stack([zero, cp, -sp], -1),
            np.stack([zero, sp / ct, cp / ct], -1),
        ],
        axis=-2,
    )


def euler_rates_from_body_rates(euler: np.ndarray, body_rates: np.ndarray) -> np.ndarray:
    """(phi_dot, theta_dot, psi_dot), rad/s, shape=(..., 3), from body rates (p, q, r).

    W(phi, theta) @ (p, q, r) (see `euler_rate_matrix`), written out.
    """
    if np.ndim(euler) == 1 and np.ndim(body_rates) == 1:  # one vehicle: scalar math
        phi, theta = float(euler[0]), float(euler[1])
        p, q, r = (float(v) for v in body_rates)
        sp, cp = math.sin(phi), math.cos(phi)
        qr = q * sp + r * cp
        return np.array([p + qr * math.tan(theta), q * cp - r * sp, qr / math.cos(theta)])
    phi, theta = euler[..., 0], euler[..., 1]
    p, q, r = body_rates[..., 0], body_rates[..., 1], body_rates[..., 2]
    sp, cp = np.sin(phi), np.cos(phi)
    qr = q * sp + r * cp
    out = np.empty(np.broadcast_shapes(np.shape(euler), np.shape(body_rates)))
    out[..., 0] = p + qr * np.tan(theta)
    out[..., 1] = q * cp - r * sp
    out[..., 2] = qr / np.cos(theta)
    return out


def body_rates_from_euler_rates(euler: np.ndarray, euler_rates: np.ndarray) -> np.ndarray:
    """Body rates (p, q, r), rad/s, shape=(..., 3), from ZYX Euler rates."""
    phi, theta = euler[..., 0], euler[..., 1]
    dphi, dtheta, dpsi = np.moveaxis(euler_rates, -1, 0)
    sp, cp, st, ct = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
    return np.stack(
        [dphi - st * dpsi, cp * dtheta + sp * ct * dpsi, -sp * dtheta + cp * ct * dpsi], axis=-1
    )


def attitude_error(quat_a: np.ndarray, quat_b: np.ndarray) -> np.ndarray:
    """Geodesic angle between two attitudes, rad, in [0, pi], shape=(...).

    Computed as 2 atan2(|v|, |w|) of the relative quaternion conj(a) * b, which keeps
    full precision near zero (2 arccos(a . b) loses it below about 1e-8 rad).
    """
    a = np.asarray(quat_a, dtype=float)
    conj = a * np.array([1.0, -1.0, -1.0, -1.0])
    rel = quat_multiply(conj, np.asarray(quat_b, dtype=float))
    return 2.0 * np.arctan2(np.linalg.norm(rel[..., 1:], axis=-1), np.abs(rel[..., 0]))


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to [-pi, pi), rad."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


@dataclasses.dataclass(frozen=True, eq=False)
class QuadState:
    """Kinematic state of N quadrotors.

    Every dynamics model converts its native state to and from this one.
    """

    position: np.ndarray
    """Body-origin position (the free joint's; the centre of mass when the model puts it
    there) in the world frame, m, shape=(N, 3)."""
    velocity: np.ndarray
    """Body-origin velocity in the world frame, m/s, shape=(N, 3)."""
    quaternion: np.ndarray
    """Attitude body -> world, unit quaternion (w, x, y, z), shape=(N, 4)."""
    body_rates: np.ndarray
    """Angular velocity in the body frame (p, q, r), rad/s, shape=(N, 3)."""

    @property
    def euler(self) -> np.ndarray:
        """ZYX Euler angles (phi, theta, psi), rad, shape=(N, 3); psi in [-pi, pi]."""
        return quat_to_euler(self.quaternion)

    @property
    def euler_rates(self) -> np.ndarray:
        """ZYX Euler angle rates, rad/s, shape=(N, 3)."""
        return euler_rates_from_body_rates(self.euler, self.body_rates)

    @property
    def batch_size(self) -> int:
        return self.position.shape[0]

    @classmethod
    def from_euler(
        cls,
        position: np.ndarray,
        velocity: np.ndarray,
        euler: np.ndarray,
        euler_rates: np.ndarray,
    ) -> QuadState:
        """Build from Euler angles and Euler rates (each (N, 3) or (3,))."""
        position, velocity, euler, euler_rates = (
            np.atleast_2d(np.asarray(a, dtype=float))
            for a in (position, velocity, euler, euler_rates)
        )
        return cls(
            position=position,
            velocity=velocity,
            quaternion=euler_to_quat(euler),
            body_rates=body_rates_from_euler_rates(euler, euler_rates),
        )

    @classmethod
    def hover(cls, n: int = 1, height: float = 1.0) -> QuadState:
        """N vehicles at rest, level, at (0, 0, height)."""
        position = np.zeros((n, 3))
        position[:, 2] = height
        quaternion = np.zeros((n, 4))
        quaternion[:, 0] = 1.0
        return cls(position, np.zeros((n, 3)), quaternion, np.zeros((n, 3)))
