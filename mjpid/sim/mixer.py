"""The paper's Eq. 2 mixer (with the yaw row corrected), its inverse, and saturation.

Eq. 2 maps squared rotor speeds to the four control inputs:

    u1 = b (W1 + W2 + W3 + W4)        total thrust, N
    u2 = b (W4 - W2)                  roll input, N   (roll torque  tau_x = l u2)
    u3 = b (W3 - W1)                  pitch input, N  (pitch torque tau_y = l u3)
    u4 = d (-W1 + W2 - W3 + W4)       yaw torque tau_z, N m

with W_i = Omega_i^2. The paper (and its predecessor) prints the last row as
u4 = d(W4 + W2 - W1 + W3): with all rotors equal that gives a yaw torque of 2 d W,
so a vehicle could never hover without spinning up. The reaction torques of the two
rotor pairs must cancel at equal speeds; the row above is the corrected one.

mjpid commands rotors by thrust f_i = b W_i (N), the MuJoCo actuator control, so the
mixer works in thrusts: u = A f with A = E2 / b.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mjpid.sim.vehicle import YAW_SIGNS, QuadrotorParams


@dataclasses.dataclass(frozen=True, eq=False)
class MixResult:
    """Rotor thrusts for requested control inputs, after saturation."""

    thrusts: np.ndarray
    """Rotor thrusts f = b Omega^2 within the actuator range, N, shape=(N, 4)."""
    saturated: np.ndarray
    """Whether the request had to be changed to fit the rotor limits, shape=(N,)."""


class Mixer:
    """Eq. 2 (corrected) between rotor thrusts and (u1, u2, u3, u4), batched over N vehicles."""

    def __init__(self, params: QuadrotorParams):
        self.params = params
        b, d = params.thrust_coefficient, params.torque_coefficient
        #: Eq. 2 on squared rotor speeds: u = E2 @ Omega^2.
        self.eq2 = np.array(
            [
                [b, b, b, b],
                [0.0, -b, 0.0, b],
                [-b, 0.0, b, 0.0],
                d * YAW_SIGNS,
            ]
        )
        #: u = A @ f for rotor thrusts f (N): Eq. 2 divided through by b.
        self.allocation = self.eq2 / b
        self.allocation_inv = np.linalg.inv(self.allocation)
        self.thrust_min = params.thrust_min
        self.thrust_max = params.thrust_max
        # Rows of A^-1 as Python floats: the one-vehicle saturation path in scalar math.
        self._inv_rows = [tuple(float(v) for v in row) for row in self.allocation_inv]

    # Eq. 2 and its inverse ------------------------------------------------------------
    def inputs_from_omega(self, omega: np.ndarray) -> np.ndarray:
        """(u1, u2, u3, u4) from rotor speeds Omega, rad/s, shape=(..., 4): Eq. 2 literally."""
        return np.asarray(omega, dtype=float) ** 2 @ self.eq2.T

    def inputs(self, thrusts: np.ndarray) -> np.ndarray:
        """(u1 N, u2 N, u3 N, u4 N m) from rotor thrusts f, N, shape=(..., 4)."""
        return np.asarray(thrusts, dtype=float) @ self.allocation.T

    def thrusts(self, inputs: np.ndarray) -> np.ndarray:
        """Rotor thrusts f, N, shape=(..., 4), that realise (u1..u4) exactly (no limits)."""
        return np.asarray(inputs, dtype=float) @ self.allocation_inv.T

    def body_wrench(self, inputs: np.ndarray) -> np.ndarray:
        """Body-frame (F_z N, tau_x, tau_y, tau_z N m), shape=(..., 4), from (u1..u4)."""
        inputs = np.asarray(inputs, dtype=float)
        l = self.params.arm_length
        return inputs * np.array([1.0, l, l, 1.0])

    # Saturation -----------------------------------------------------------------------
    def mix(self, inputs: np.ndarray) -> MixResult:
        """Rotor thrusts for (u1..u4), shape=(N, 4), fitted to the rotor limits.

        Priority: total thrust u1 first (clipped only to what four rotors can give),
        then roll and pitch (u2, u3, scaled down together so the tilt torque keeps its
        direction), then yaw u4, which gets whatever room is left.
        """
        u = np.atleast_2d(np.asarray(inputs, dtype=float))
        lo, hi = self.thrust_min, self.thrust_max
        exact = u @ self.allocation_inv.T
        if exact.min() >= lo and exact.max() <= hi:  # the common case: nothing to fit
            return MixResult(thrusts=exact, saturated=np.zeros(len(u), dtype=bool))
        if len(u) == 1:  # one vehicle (the control loop): the same fit in scalar math
            return self._mix_one(u[0])
        u1 = np.clip(u[:, 0], 4.0 * lo, 4.0 * hi)
        base = (u1 / 4.0)[:, None]  # the thrust-only part of f (first column of A^-1 = 1/4)
        inv = self.allocation_inv
        roll_pitch = u[:, 1:3] @ inv[:, 1:3].T  # (N, 4) thrust change from u2, u3
        yaw = u[:, 3:4] * inv[:, 3][None, :]  # (N, 4) thrust change from u4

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
        # A request that fits as it is keeps its exact thrusts, whatever the others in the
        # batch need (the fit above could scale its roll/pitch part alone back in vain).
        fits = ((exact >= lo) & (exact <= hi)).all(axis=1)
        thrusts[fits], saturated[fits] = exact[fits], False
        return MixResult(thrusts=thrusts, saturated=saturated)

    def _mix_one(self, u: np.ndarray) -> MixResult:
        """`mix` for one request (u1..u4), shape=(4,), in Python floats: the same priorities
        and the same arithmetic, without numpy's per-call overhead on 4 numbers."""
        lo, hi = self.thrust_min, self.thrust_max
        u0, u2, u3, u4 = (float(v) for v in u)
        u1 = min(max(u0, 4.0 * lo), 4.0 * hi)
        base = u1 / 4.0
        roll_pitch = [r[1] * u2 + r[2] * u3 for r in self._inv_rows]
        yaw = [r[3] * u4 for r in self._inv_rows]

        def fit(offsets: list[float], delta: list[float]) -> float:
            room = math.inf
            for offset, d in zip(offsets, delta, strict=True):
                if abs(d) > 1e-15:
                    room = min(room, ((hi if d > 0 else lo) - offset) / d)
            return min(max(room, 0.0), 1.0)

        s_rp = fit([base] * 4, roll_pitch)
        offsets = [base + s_rp * d for d in roll_pitch]
        s_yaw = fit(offsets, yaw)
        thrusts = [min(max(o + s_yaw * d, lo), hi) for o, d in zip(offsets, yaw, strict=True)]
        saturated = u1 != u0 or s_rp < 1.0 or s_yaw < 1.0
        return MixResult(thrusts=np.array([thrusts]), saturated=np.array([saturated]))
