"""The allocation between actuator commands and the body wrench, its inverse, saturation.

The wrench u = (T, tau_x, tau_y, tau_z) -- total thrust along body z, N, and the torques
about the centre of mass in the body frame, N m -- is linear in the actuator commands f
(N, one per actuator): u = B f, with B (4 x N) read from the compiled model
(`QuadrotorParams.allocation`: site frames, gears, gains). The mixer realises a wrench
with f = B^+ u (B^-1 for N = 4; the minimum-norm solution for N > 4) and, when that
leaves a rotor's range, keeps today's priorities: thrust first, then roll and pitch
together, then yaw.

For the reference "+" quadrotor (rotors front, right, back, left at arm length l, yaw
reaction -/+ d/b per newton) B is the paper's Eq. 2 divided through by b, with the roll
and pitch rows times l:

    T     = f1 + f2 + f3 + f4
    tau_x = l (f4 - f2)
    tau_y = l (f3 - f1)
    tau_z = (d / b) (-f1 + f2 - f3 + f4)

with f_i = b Omega_i^2. The paper prints the last row as u4 = d(W4 + W2 - W1 + W3): with
all rotors equal that gives a yaw torque of 2 d W, so a vehicle could never hover without
spinning up; the row above is the corrected one.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mjpid.errors import ModelError
from mjpid.sim.state import rows_times
from mjpid.sim.vehicle import QuadrotorParams, allocation_inverse


@dataclasses.dataclass(frozen=True, eq=False)
class MixResult:
    """Actuator commands for requested wrenches, after saturation."""

    thrusts: np.ndarray
    """Actuator commands (rotor thrusts) within each actuator's range, N, shape=(K, N)."""
    saturated: np.ndarray
    """Whether the request had to be changed to fit the rotor limits, shape=(K,)."""


class Mixer:
    """Allocation u = B f between actuator commands and body wrenches, batched over K."""

    def __init__(self, params: QuadrotorParams):
        self.params = params
        #: B: u = B @ f, shape=(4, N).
        self.allocation = np.array(params.allocation, dtype=float)
        #: B^+ (B^-1 for four actuators): f = B^+ @ u, shape=(N, 4).
        self.allocation_inv = allocation_inverse(self.allocation)
        self.thrust_min = np.array(params.thrust_min, dtype=float)
        self.thrust_max = np.array(params.thrust_max, dtype=float)
        # The thrust-only command per newton of total thrust, and the total thrust range
        # it allows (every actuator within its range).
        self._thrust_column = self.allocation_inv[:, 0]
        self.total_thrust_min, self.total_thrust_max = _span(
            self._thrust_column, self.thrust_min, self.thrust_max
        )
        # Python floats: the one-vehicle saturation path in scalar math.
        self._inv_rows = [tuple(float(v) for v in row) for row in self.allocation_inv]
        self._lo = [float(v) for v in self.thrust_min]
        self._hi = [float(v) for v in self.thrust_max]

    @property
    def eq2(self) -> np.ndarray:
        """The map from squared rotor speeds to the wrench, b B, shape=(4, N) (needs b)."""
        b = self.params.thrust_coefficient
        if b is None:
            raise ModelError("rotor speeds are unknown: the model gives no thrust_coefficient")
        return b * self.allocation

    # The allocation and its inverse ---------------------------------------------------
    def inputs_from_omega(self, omega: np.ndarray) -> np.ndarray:
        """(T N, tau_x, tau_y, tau_z N m) from rotor speeds Omega, rad/s, shape=(..., N)."""
        return rows_times(np.asarray(omega, dtype=float) ** 2, self.eq2)

    def inputs(self, thrusts: np.ndarray) -> np.ndarray:
        """Body wrench (T N, tau_x, tau_y, tau_z N m), shape=(..., 4), from commands f, N."""
        return rows_times(np.asarray(thrusts, dtype=float), self.allocation)

    def thrusts(self, inputs: np.ndarray) -> np.ndarray:
        """Actuator commands f, N, shape=(..., N), that realise a wrench (no limits)."""
        return rows_times(np.asarray(inputs, dtype=float), self.allocation_inv)

    def max_total_thrust(self, roll_pitch: tuple[float, float]) -> float:
        """The largest total thrust, N, that leaves every actuator room for the roll and
        pitch torques (tau_x, tau_y), N m, on top (the attitude-first thrust cap)."""
        tx, ty = roll_pitch
        cap = math.inf
        for row, hi in zip(self._inv_rows, self._hi, strict=True):
            if row[0] > 0.0:
                cap = min(cap, (hi - abs(row[1] * tx + row[2] * ty)) / row[0])
        return cap

    # Saturation -----------------------------------------------------------------------
    def mix(self, inputs: np.ndarray) -> MixResult:
        """Actuator commands for wrenches (T, tau_x, tau_y, tau_z), shape=(K, 4), fitted to
        the actuator ranges.

        Priority: total thrust first (clipped only to what the actuators can give without
        torque), then roll and pitch (scaled down together so the tilt torque keeps its
        direction), then yaw, which gets whatever room is left.
        """
        u = np.atleast_2d(np.asarray(inputs, dtype=float))
        lo, hi = self.thrust_min, self.thrust_max
        exact = rows_times(u, self.allocation_inv)
        if np.all(exact >= lo) and np.all(exact <= hi):  # the common case: nothing to fit
            return MixResult(thrusts=exact, saturated=np.zeros(len(u), dtype=bool))
        if len(u) == 1:  # one vehicle (the control loop): the same fit in scalar math
            return self._mix_one(u[0])
        u1 = np.clip(u[:, 0], self.total_thrust_min, self.total_thrust_max)
        inv = self.allocation_inv
        base = u1[:, None] * self._thrust_column[None, :]
        roll_pitch = u[:, 1:3] @ inv[:, 1:3].T  # (K, N) command change from tau_x, tau_y
        yaw = u[:, 3:4] * inv[:, 3][None, :]  # (K, N) command change from tau_z

        # Largest scale s in [0, 1] with lo <= base + s * delta <= hi, rotor by rotor.
        def fit(offset: np.ndarray, delta: np.ndarray) -> np.ndarray:
            with np.errstate(divide="ignore", invalid="ignore"):
                room = np.where(delta > 0, (hi - offset) / delta, (lo - offset) / delta)
            room = np.where(np.abs(delta) > 1e-15, room, np.inf)
            return np.clip(room.min(axis=1), 0.0, 1.0)[:, None]

        s_rp = fit(base, roll_pitch)
        s_yaw = fit(base + s_rp * roll_pitch, yaw)
        thrusts = np.clip(base + s_rp * roll_pitch + s_yaw * yaw, lo, hi)
        saturated = (u1 != u[:, 0]) | (s_rp[:, 0] < 1.0) | (s_yaw[:, 0] < 1.0)
        # A request that fits as it is keeps its exact commands, whatever the others in the
        # batch need (the fit above could scale its roll/pitch part alone back in vain).
        fits = ((exact >= lo) & (exact <= hi)).all(axis=1)
        thrusts[fits], saturated[fits] = exact[fits], False
        return MixResult(thrusts=thrusts, saturated=saturated)

    def _mix_one(self, u: np.ndarray) -> MixResult:
        """`mix` for one request, shape=(4,), in Python floats: the same priorities and the
        same arithmetic, without numpy's per-call overhead on a few numbers."""
        lo, hi = self._lo, self._hi
        u0, u2, u3, u4 = (float(v) for v in u)
        u1 = min(max(u0, self.total_thrust_min), self.total_thrust_max)
        base = [u1 * r[0] for r in self._inv_rows]
        roll_pitch = [r[1] * u2 + r[2] * u3 for r in self._inv_rows]
        yaw = [r[3] * u4 for r in self._inv_rows]

        def fit(offsets: list[float], delta: list[float]) -> float:
            room = math.inf
            for offset, d, low, high in zip(offsets, delta, lo, hi, strict=True):
                if abs(d) > 1e-15:
                    room = min(room, ((high if d > 0 else low) - offset) / d)
            return min(max(room, 0.0), 1.0)

        s_rp = fit(base, roll_pitch)
        offsets = [o + s_rp * d for o, d in zip(base, roll_pitch, strict=True)]
        s_yaw = fit(offsets, yaw)
        thrusts = [
            min(max(o + s_yaw * d, low), high)
            for o, d, low, high in zip(offsets, yaw, lo, hi, strict=True)
        ]
        saturated = u1 != u0 or s_rp < 1.0 or s_yaw < 1.0
        return MixResult(thrusts=np.array([thrusts]), saturated=np.array([saturated]))


def _span(column: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[float, float]:
    """[T_min, T_max]: the totals T with lo <= column T <= hi for every actuator."""
    t_lo, t_hi = -math.inf, math.inf
    for c, low, high in zip(column.tolist(), lo.tolist(), hi.tolist(), strict=True):
        if c > 0.0:
            t_lo, t_hi = max(t_lo, low / c), min(t_hi, high / c)
        elif c < 0.0:
            t_lo, t_hi = max(t_lo, high / c), min(t_hi, low / c)
    return t_lo, t_hi
