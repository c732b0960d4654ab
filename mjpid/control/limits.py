"""The limits every cascade flies with, in one place: the tilt limit, the vertical
clamp, the tilt-compensated thrust and the attitude-first thrust cap.

Used by the cascade PID's loop arithmetic (`mjpid.control.cascade`, which the scalar
`mjpid.control.pid` and the batched `mjpid.control.batched` both call) and the geometric controllers
(`mjpid.control.se3`, and through it `indi` and `se3_l1`). The functions that both
PID forms call take `ops`: `SCALAR` (Python floats, `math`) or `ARRAY` (numpy arrays,
elementwise), so each form computes exactly what it computed before the limits had a
home of their own (the scalar form stays in scalar math, which is faster at one vehicle;
`math` and numpy's vectorised functions may differ in the last bit, which is why the
two forms agree to round-off, not bit for bit: `tests/test_batched.py`).

Frames and units: accelerations in m/s^2; a_fwd, a_left in the yaw frame (the world
frame turned by the measured yaw: x forward, y left, z up); angles in rad.

Tilt limits (`TILT_LIMITS`):

- "per_axis" (the paper's cascade, `pid`): the desired pitch and roll are each limited
  to max_tilt, theta_d = clip(atan2(a_fwd, g)), phi_d = clip(atan2(-a_left, g / cos
  theta_d)); on a diagonal command the thrust vector tilts up to
  acos(cos^2 max_tilt) (34.8 deg at 25 deg).
- "total" (`pid_tilt`, and what `se3` does to its thrust vector): the horizontal
  command is first scaled down, its direction kept, to |a_h| <= g tan max_tilt, so the
  thrust vector (a_fwd, a_left, g) tilts at most max_tilt whatever its direction; then
  the same two angles (neither clip binds any more).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

#: Ways of applying the cascade's max_tilt (module doc).
TILT_LIMITS = ("per_axis", "total")
#: Least vertical specific thrust g + a_z a geometric controller asks for, as a fraction
#: of g (keeps the desired thrust direction b3d pointing up).
MIN_LIFT = 0.1


def _shrink_scalar(h: float, room: float) -> float:
    return room / h if h > room else 1.0


def _shrink_array(h: np.ndarray, room: float) -> np.ndarray:
    over = h > room
    return np.where(over, room / np.where(over, h, 1.0), 1.0)


#: Elementwise operations on Python floats (the scalar cascade).
SCALAR = SimpleNamespace(
    atan2=math.atan2,
    cos=math.cos,
    sin=math.sin,
    tan=math.tan,
    hypot=math.hypot,
    clip=lambda x, lo, hi: min(max(x, lo), hi),
    maximum=max,
    minimum=min,
    shrink=_shrink_scalar,
    where=lambda condition, a, b: a if condition else b,
    all_positive=lambda x: x > 0,
)
#: The same on numpy arrays of shape (E,) (the batched cascade).
ARRAY = SimpleNamespace(
    atan2=np.arctan2,
    cos=np.cos,
    sin=np.sin,
    tan=np.tan,
    hypot=np.hypot,
    clip=np.clip,
    maximum=np.maximum,
    minimum=np.minimum,
    shrink=_shrink_array,
    where=np.where,
    all_positive=lambda x: x.min() > 0,  # cheaper than np.all on a few numbers
)


def tilt_setpoints(
    a_fwd, a_left, gravity: float, max_tilt: float, mode: str = "per_axis", ops=SCALAR
):
    """The 2-DOF cascade's attitude setpoints for a horizontal acceleration command.

    a_fwd, a_left: the command in the yaw frame, m/s^2 (floats, or arrays with
    ops=ARRAY); gravity, m/s^2; max_tilt, rad; mode: one of `TILT_LIMITS`.
    Returns (theta_d, phi_d, fwd, left): desired pitch and roll, rad, and the
    acceleration they deliver at hover thrust, m/s^2 in the yaw frame (what the limit
    let through: fwd = g tan theta_d, left = -g tan phi_d / cos theta_d), for
    back-calculation.
    """
    if mode == "total":
        scale = ops.shrink(ops.hypot(a_fwd, a_left), gravity * math.tan(max_tilt))
        a_fwd, a_left = a_fwd * scale, a_left * scale
    theta_d = ops.clip(ops.atan2(a_fwd, gravity), -max_tilt, max_tilt)
    cos_theta = ops.cos(theta_d)
    # Roll for the lateral acceleration given the pitch actually commanded.
    phi_d = ops.clip(ops.atan2(-a_left, gravity / cos_theta), -max_tilt, max_tilt)
    fwd = gravity * ops.tan(theta_d)
    left = -gravity / cos_theta * ops.tan(phi_d)
    return theta_d, phi_d, fwd, left


def band_tilt_setpoints(
    a_fwd: float, a_left: float, gravity: float, max_tilt: float, mode: str = "per_axis"
):
    """(theta_d, phi_d), rad, of the original band cascade (`pid_band`): the roll from the
    unlimited forward command, phi_d = clip(atan2(-a_left, hypot(a_fwd, g))); "total"
    scales the command first as in `tilt_setpoints`. Scalar only."""
    if mode == "total":
        scale = _shrink_scalar(math.hypot(a_fwd, a_left), gravity * math.tan(max_tilt))
        a_fwd, a_left = a_fwd * scale, a_left * scale
    theta_d = min(max(math.atan2(a_fwd, gravity), -max_tilt), max_tilt)
    phi_d = min(max(math.atan2(-a_left, math.hypot(a_fwd, gravity)), -max_tilt), max_tilt)
    return theta_d, phi_d


def clip_vertical(a_z, max_vertical: float, ops=SCALAR):
    """The vertical acceleration command limited to +-max_vertical, m/s^2."""
    return ops.clip(a_z, -max_vertical, max_vertical)


def tilt_cosine(phi, theta, min_cos: float, ops=SCALAR):
    """cos(phi) cos(theta), at least min_cos: the tilt compensation of the collective,
    T = m (g + a_z) / tilt_cos, and of its inverse (what a thrust delivers vertically)."""
    return ops.maximum(ops.cos(phi) * ops.cos(theta), min_cos)


def limit_acceleration(
    acc: np.ndarray, gravity: float, max_tilt: float, max_vertical: float
) -> tuple[np.ndarray, bool]:
    """The geometric controllers' specific thrust vector a + g e3 (world, m/s^2) for a
    commanded acceleration `acc`, shape=(3,), limited: the vertical part of acc to
    +-max_vertical (and g + a_z >= MIN_LIFT g), the angle from the vertical to max_tilt
    (horizontal part scaled, direction kept: the "total" tilt limit about g + a_z).
    Returns (limited vector, whether a limit bound)."""
    a_z = clip_vertical(float(acc[2]), max_vertical)
    lift = max(gravity + a_z, MIN_LIFT * gravity)
    limited = lift != gravity + float(acc[2])
    h = math.hypot(float(acc[0]), float(acc[1]))
    room = lift * math.tan(max_tilt)
    scale = 1.0
    if h > room:
        scale, limited = room / h, True
    return np.array([acc[0] * scale, acc[1] * scale, lift]), limited


def attitude_first(thrust: float, tau_x: float, tau_y: float, mixer) -> float:
    """The collective thrust, N, lowered where needed so that every rotor keeps room for
    the roll and pitch torques (tau_x, tau_y N m) on top: the attitude-first cap (near
    full thrust the mixer would otherwise squeeze the torques out and the tilt run away).
    mixer: the vehicle's `mjpid.sim.mixer.Mixer`."""
    return min(thrust, mixer.max_total_thrust((tau_x, tau_y)))


class BatchedThrustCap:
    """`attitude_first` over E vehicles of one model: `Mixer.max_total_thrust` on arrays."""

    def __init__(self, mixer):
        self._rows = [
            (float(r[0]), float(r[1]), float(r[2]), float(h))
            for r, h in zip(mixer.allocation_inv, mixer.thrust_max, strict=True)
            if r[0] > 0.0
        ]

    def max_total_thrust(self, tau_x: np.ndarray, tau_y: np.ndarray) -> np.ndarray:
        """The largest collective, N, shape=(E,), leaving room for (tau_x, tau_y) N m."""
        cap = np.full(len(tau_x), math.inf)
        for r0, r1, r2, hi in self._rows:
            cap = np.minimum(cap, (hi - np.abs(r1 * tau_x + r2 * tau_y)) / r0)
        return cap

    def __call__(self, thrust: np.ndarray, tau_x: np.ndarray, tau_y: np.ndarray) -> np.ndarray:
        """The collectives (E,) N, capped."""
        return np.minimum(thrust, self.max_total_thrust(tau_x, tau_y))
