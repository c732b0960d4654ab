"""The cascade PID's loop arithmetic, once, for one vehicle or E: the 2-DOF reference
prefilter and weighted error, the loop output, the bumpless Ki rescale, back-calculation
anti-windup, the yaw-frame rotation, the wrench with its tilt compensation and thrust
cap, and its inverse (what the mixer's thrusts deliver).

The scalar `CascadePID` (`mjpid.control.pid`) and `BatchedCascadePID`
(`mjpid.control.batched`) both call these functions; the equations are in `pid`'s
docstring. Two shapes, one code: the per-axis inner loops are arrays (roll, pitch, yaw,
z), shape=(4,) for one vehicle or (E, 4), indexed along the last axis; the x/y outer
loop's values are floats for one vehicle or arrays (E,), with `ops` the elementwise
operations of either (`mjpid.control.limits.SCALAR` / `ARRAY`): one vehicle stays in
scalar math, which is where its speed is (numpy's per-call cost dominates three
numbers), and `math` and numpy may differ in the last bit, so each form keeps the
numbers it had (the two agree to round-off: `tests/test_batched.py`).

Units: positions m, angles rad, accelerations m/s^2 (rad/s^2 for attitude), time s.
"""

from __future__ import annotations

import math

import numpy as np

from mjpid.control.limits import ARRAY, clip_vertical, tilt_cosine

_TWO_PI = 2.0 * math.pi


def prefilter(lp, gain: float, r, rate, dt: float):
    """One step of the 2-DOF reference low-pass LP(r) (gain = 1 - exp(-dt / T), the exact
    first-order filter for a reference held over the step). The reference's analytic
    rate (None: no rate) passes unfiltered, so only what it does not explain (a waypoint
    jump) is low-passed and a smooth reference is followed without lag. The new LP."""
    if rate is not None:
        lp = lp + rate * dt
    return lp + gain * (r - lp)


def prefilter_start(position, euler, reference_velocity, dt: float) -> list:
    """LP's start (x, y, roll, pitch, z): the measured state, one rate step back (the
    first `prefilter` adds it). position, euler, reference_velocity shape=(3,) or (E, 3)."""
    pos, vel = position.T, reference_velocity.T  # rows x, y, z: scalars or (E,) columns
    return [
        pos[0] - vel[0] * dt,
        pos[1] - vel[1] * dt,
        euler.T[0],
        euler.T[1],
        pos[2] - vel[2] * dt,
    ]


def weighted_error(weight: float, r, lp, y):
    """The 2-DOF loop's error b r + (1 - b) LP(r) - y (b the setpoint weight)."""
    return weight * r + (1.0 - weight) * lp - y


def yaw_error(psi_d, psi):
    """psi_d - psi wrapped to [-pi, pi), rad (floats or arrays: the same floored modulo)."""
    return (psi_d - psi + math.pi) % _TWO_PI - math.pi


def loop_output(kp, ki, kd, e_p, e_i, e_d):
    """u = Kp e_p + Ki e_i + Kd e_d of the x/y loops (floats, or arrays (E,))."""
    return kp * e_p + ki * e_i + kd * e_d


def inner_commands(gains: np.ndarray, errors: np.ndarray) -> np.ndarray:
    """The inner loops' outputs: (Kp, Ki, Kd) . (e_p, e_i, e_d) per axis; gains and
    errors shape=(4, 3) or (E, 4, 3), the result (4,) or (E, 4)."""
    return (gains * errors).sum(axis=-1)


def yaw_frame(acc_x, acc_y, psi, ops):
    """World-frame horizontal accelerations turned into the yaw frame: (cos psi, sin psi,
    a_fwd, a_left)."""
    c, s = ops.cos(psi), ops.sin(psi)
    return c, s, c * acc_x + s * acc_y, -s * acc_x + c * acc_y


def back_calculation(integral, e_p, applied, command, ki, tracking_time, dt: float, limit, ops):
    """The integral's step with back-calculation anti-windup, clamped to +-limit:

        e_i + dt (e_p + (v - u) / (Ki Tt))

    with u the loop's command and v what was applied after every limit; where Ki <= 0
    the correction is 0 (nothing to unwind)."""
    if ops.all_positive(ki):  # the usual case, in fewer operations
        back = (applied - command) / (ki * tracking_time)
    else:
        has_ki = ki > 0
        safe = ops.where(has_ki, ki * tracking_time, 1.0)
        back = ops.where(has_ki, (applied - command) / safe, 0.0)
    return ops.minimum(ops.maximum(integral + dt * (e_p + back), -limit), limit)


def rescaled_xy_integral(integral, last_ki, ki, limit, ops):
    """Bumpless Ki change of an x/y loop: e_i Ki_old / Ki_new where Ki changed to a
    positive value, clamped to +-limit (the product first: the x/y loops' rounding)."""
    changed = (ki != last_ki) & (ki > 0)
    scaled = ops.clip(integral * last_ki / ops.where(changed, ki, 1.0), -limit, limit)
    return ops.where(changed, scaled, integral)


def rescaled_inner_integral(
    integral: np.ndarray, last_ki: np.ndarray, ki: np.ndarray, limits: np.ndarray
) -> np.ndarray:
    """Bumpless Ki change of the inner loops, shape=(4,) or (E, 4): e_i (Ki_old / Ki_new)
    where Ki changed to a positive value, clamped to the loops' limits (the factor
    first: the inner loops' rounding). Unchanged loops keep e_i (clamped already)."""
    changed = (ki != last_ki) & (ki > 0)
    factor = np.where(changed, last_ki / np.where(changed, ki, 1.0), 1.0)
    return np.clip(integral * factor, -limits, limits)


class Allocation:
    """The wrench a vehicle's inner-loop commands ask for, and the per-axis accelerations
    a wrench delivers, on the nominal model (mass m kg, inertia tensor J kg m^2)."""

    def __init__(self, params, design, thrust_cap=None, ops=ARRAY):
        """params: `QuadrotorParams`; design: `CascadeDesign` (max_vertical_accel,
        min_tilt_cos); thrust_cap: (T, tau_x, tau_y) -> T capped (the attitude-first cap),
        or None; ops: the elementwise operations on one vehicle's scalars (`SCALAR`) or
        on arrays (`ARRAY`)."""
        self.params, self.design, self.thrust_cap, self.ops = params, design, thrust_cap, ops
        tensor = np.asarray(params.inertia_tensor, dtype=float)
        # tau = J a; on a diagonal J elementwise (the same numbers, fewer operations).
        self.diagonal = bool(np.all(tensor == np.diag(np.diag(tensor))))
        self.inertia = np.diag(tensor).copy() if self.diagonal else tensor
        self.inertia_inv = None if self.diagonal else np.linalg.inv(tensor)

    def wrench(self, commands: np.ndarray, euler: np.ndarray) -> np.ndarray:
        """Per-axis accelerations (roll, pitch, yaw rad/s^2, z m/s^2), shape=(4,) or
        (E, 4) -> the wrench (T N, tau_x, tau_y, tau_z N m) with gravity and tilt
        compensation: T = m (g + a_z) / cos(phi) cos(theta) (a_z clamped), tau = J a, then
        the thrust cap. euler: measured ZYX angles, rad, shape=(3,) or (E, 3)."""
        p, d, ops = self.params, self.design, self.ops
        # .T[i]: component i, a scalar of one vehicle's (4,) or a column of (E, 4)
        a_z = clip_vertical(commands.T[3], d.max_vertical_accel, ops=ops)
        tilt_cos = tilt_cosine(euler.T[0], euler.T[1], d.min_tilt_cos, ops=ops)
        u = np.empty(commands.shape)
        u[..., 0] = p.mass * (p.gravity + a_z) / tilt_cos
        if self.diagonal:
            u[..., 1:] = self.inertia * commands[..., :3]
        else:
            u[..., 1:] = (self.inertia @ commands[..., :3].T).T
        if self.thrust_cap is not None:
            u[..., 0] = self.thrust_cap(u.T[0], u.T[1], u.T[2])
        return u

    def applied(self, achieved: np.ndarray, euler: np.ndarray) -> np.ndarray:
        """A delivered wrench (shape=(4,) or (E, 4)) -> the per-axis accelerations it
        gives on the nominal model (roll, pitch, yaw rad/s^2 in the Euler-rate
        approximation, J^-1 tau; vertical m/s^2 in the world frame): `wrench`'s inverse
        after the limits."""
        p = self.params
        tilt_cos = tilt_cosine(euler.T[0], euler.T[1], self.design.min_tilt_cos, ops=self.ops)
        applied = np.empty(achieved.shape)
        if self.diagonal:
            applied[..., :3] = achieved[..., 1:] / self.inertia
        else:
            applied[..., :3] = (self.inertia_inv @ achieved[..., 1:].T).T
        applied[..., 3] = achieved[..., 0] * tilt_cos / p.mass - p.gravity
        return applied
