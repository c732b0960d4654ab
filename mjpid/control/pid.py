"""The paper's cascaded PID (Section II), with static gains.

    x/y position PID  -> desired horizontal acceleration -> desired roll, pitch
                         (rotated by the measured yaw, tilt-limited)
    altitude PID      -> vertical acceleration -> total thrust T = m (g + a_z) / (cos phi cos theta)
    attitude PIDs     -> angular accelerations -> body torques tau = J (a_phi, a_theta, a_psi)
    mixer (B from the model) -> actuator thrusts, saturated (total thrust first)

The loop arithmetic is `mjpid.control.cascade`'s (the batched PID calls the same
functions over E); the limits are `mjpid.control.limits`' (shared with `se3` too): the tilt
limit applies the design's max_tilt to roll and pitch each (`tilt_limit` "per_axis", the
paper's cascade) or to the thrust vector's total tilt ("total", the controller
`pid_tilt`), then the vertical clamp, the tilt compensation and the attitude-first cap.

The controller speaks the wrench (T N, tau_x, tau_y, tau_z N m): it needs only the
vehicle's mass m and inertia tensor J (no arm length, no rotor layout; the mixer's B
carries those), so the same loop design flies any accepted multirotor.

Each loop: u = Kp e_p + Ki e_i + Kd e_d with e_p = r - s, e_i the clamped integral of
e_p (anti-windup: frozen while the mixer saturates, and accumulated only while |e_p| is
inside the loop's integral band), and e_d = r' - s' with s' the
measured rate and r' the reference's analytic rate (zero for a waypoint step and for
the attitude setpoints): derivative on measurement, so a setpoint jump never kicks.

With the design's integral_mode "back_calculation" (the committed static PID; "band"
is the original, `pid_band`) the loops are 2-DOF PIDs: on the x/y, z, roll and pitch
loops e_p is the weighted error b r + (1 - b) LP(r) - y (setpoint weight b and reference
low-pass LP of `LoopDesign`, fed the reference's analytic rate so that only jumps are
filtered and smooth references are followed without lag; LP starts at the first
measured value, so the start is a
step too; the roll and pitch setpoints jump with the waypoints, unless the design's
attitude_weighting is off; yaw keeps b = 1), e_i
integrates e_p always, and back-calculation keeps it from winding up:

    e_i <- e_i + dt (e_p + (v - u) / (Ki Tt))

with u the loop's command and v what was applied after every limit: the tilt limit
(x/y), the vertical-acceleration clamp, the attitude-first thrust cap (u1 lowered near
full thrust so the roll and pitch torques fit the rotors) and the mixer (z), the mixer
(attitude).

The four inner SISO loops (roll, pitch, yaw, z) are the ones the adaptive controller
re-tunes; `act(observation, gains)` takes their gains per step. Gain changes are
bumpless: when a loop's Ki changes, its integral is rescaled so that Ki e_i (the
integral's share of the command) is continuous (a no-op while the gains are constant).
`apply_gains(..., feedforward=f)` adds a per-axis feed-forward acceleration to the PID
outputs (the disturbance observer's, `mjpid.control.dob`); anti-windup sees the total.

The x/y outer loop's gains are static unless `axis_errors(obs, xy_gains=...)` is given
per-axis (Kp, Ki, Kd) of x and y (the six-agent adaptive PID, issue 12), with the same
bumpless Ki rule and an optional world-frame feed-forward acceleration
(`xy_feedforward`, m/s^2); what the outer loop did is kept in `last_outer`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from mjpid.control import cascade
from mjpid.control.base import ControlOutput
from mjpid.control.gains import CascadeDesign
from mjpid.control.limits import ARRAY, SCALAR, attitude_first, band_tilt_setpoints, tilt_setpoints
from mjpid.errors import ConfigError
from mjpid.sim.mixer import Mixer
from mjpid.sim.state import wrap_angle
from mjpid.sim.vehicle import QuadrotorParams


class CascadePID:
    """Static cascaded PID: the baseline and the skeleton of the adaptive controller."""

    name = "pid"

    def __init__(
        self,
        params: QuadrotorParams,
        design: CascadeDesign | None = None,
        dt: float = 0.01,
        *,
        axis_gains: np.ndarray | None = None,
        label: str = "pid",
    ):
        """Args:
        params: the vehicle (mass, inertia tensor; its mixer: allocation B, rotor limits).
        design: loop designs and limits; default the committed static design.
        dt: control period, s.
        axis_gains: (Kp, Ki, Kd) of the roll, pitch, yaw and z loops, shape=(4, 3), in
          place of the design's (e.g. a learned controller's mean gains, held fixed).
        label: name shown in reports.
        """
        self.params = params
        self.design = design or CascadeDesign.load()
        self.dt = dt
        self.label = label
        self.mixer = Mixer(params)
        self.static_gains = (
            self.design.axis_gains() if axis_gains is None else np.array(axis_gains, dtype=float)
        )
        if self.static_gains.shape != (4, 3):
            raise ConfigError(f"axis_gains must have shape (4, 3), got {self.static_gains.shape}")
        self._xy_gains = self.design.xy.gains()
        self.static_xy_gains = np.tile(self._xy_gains, (2, 1))
        """(Kp, Ki, Kd) of the x and y loops, shape=(2, 3) (both K^s_xy)."""
        row = tuple(float(v) for v in self._xy_gains)
        self._static_xy_rows = [row, row]
        self._xy_limit = self.design.xy.integral_limit
        self._xy_band = self.design.xy.integral_band
        loops = self.design.axis_loops()
        self._axis_limits = np.array([d.integral_limit for d in loops])
        self._axis_bands = np.array([d.integral_band for d in loops])
        self.two_dof = self.design.integral_mode == "back_calculation"
        xy, rp = self.design.xy, self.design.roll_pitch
        weighted = (xy, xy, rp, rp, self.design.z)  # x, y, roll, pitch, z
        self._weights = tuple(d.setpoint_weight() for d in weighted)
        if not self.design.attitude_weighting:
            self._weights = (self._weights[0], self._weights[1], 1.0, 1.0, self._weights[4])
        # exact first-order low-pass for a reference held over the step
        self._lp_gains = tuple(1.0 - math.exp(-dt / d.prefilter_time()) for d in weighted)
        self._xy_tt = xy.tracking_time()
        self._axis_tt = np.array([d.tracking_time() for d in loops])
        mixer = self.mixer
        # Attitude first (2-DOF form): leave the rotors the headroom the roll and pitch
        # torques need (near full thrust, the mixer would otherwise squeeze them out and
        # the tilt run away); back-calculation sees the lower thrust as the command.
        cap = (lambda t, tx, ty: attitude_first(t, tx, ty, mixer)) if self.two_dof else None
        self._allocation = cascade.Allocation(params, self.design, cap, ops=SCALAR)
        self.reset()

    def reset(self) -> None:
        self._xy_integral = [0.0, 0.0]
        self._axis_integral = np.zeros(4)
        self._saturated = False
        self._ref_lp: list[float] | None = None  # LP(r) of x, y, roll, pitch, z (2-DOF form)
        self._last_ki: np.ndarray | None = None  # Ki of the previous step (bumpless changes)
        self._last_xy_ki: tuple[float, float] | None = None  # ... of the x and y loops
        self.last_outer: tuple[np.ndarray, np.ndarray] | None = None
        """The x/y loops' last step: (errors (2, 3): e_p, e_i, e_d of x and y, m, m s,
        m/s; commands (2,): the world-frame accelerations asked for, m/s^2, feed-forward
        included, before the tilt limit)."""
        self.last_applied: np.ndarray | None = None
        """What the mixer delivered in the last step as per-axis accelerations (roll,
        pitch, yaw rad/s^2, z m/s^2; nominal model), shape=(4,); set in the 2-DOF form."""

    # --------------------------------------------------------------------------------
    def axis_errors(
        self,
        obs: Mapping[str, np.ndarray],
        xy_gains: np.ndarray | None = None,
        xy_feedforward: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Run the outer loop; return per-axis (references (4,), measurements (4,), errors (4, 3)).

        Updates the integrators (unless the previous step saturated). The outer loop is
        scalar Python: at one vehicle, numpy's per-call cost would dominate.
        xy_gains: (Kp, Ki, Kd) of the x and y loops this step, shape=(2, 3); default the
        static ones. A change of a loop's Ki rescales its integral (bumpless, as in
        `apply_gains`). xy_feedforward: world-frame accelerations (x, y), m/s^2, added to
        the x/y loops' outputs, shape=(2,).
        """
        gains = self._outer_gains(xy_gains)
        ff = (
            (0.0, 0.0)
            if xy_feedforward is None
            else (float(xy_feedforward[0]), float(xy_feedforward[1]))
        )
        if self.two_dof:
            return self._axis_errors_2dof(obs, gains, ff)
        g, dt = self.params.gravity, self.dt
        pos, vel = obs["position"], obs["velocity"]
        euler, rates = obs["euler"], obs["euler_rates"]
        ref_pos, ref_vel = obs["reference_position"], obs["reference_velocity"]
        integrate = not self._saturated

        # Outer loop: horizontal position -> desired world acceleration.
        acc = [0.0, 0.0]
        outer = np.empty((2, 3))
        for i in (0, 1):
            kp, ki, kd = gains[i]
            e = float(ref_pos[i] - pos[i])
            if integrate and abs(e) < self._xy_band:
                self._xy_integral[i] = min(
                    max(self._xy_integral[i] + e * dt, -self._xy_limit), self._xy_limit
                )
            e_d = float(ref_vel[i] - vel[i])
            acc[i] = kp * e + ki * self._xy_integral[i] + kd * e_d + ff[i]
            outer[i] = (e, self._xy_integral[i], e_d)
        self.last_outer = (outer, np.array(acc))
        # Desired tilt: thrust direction along (a_x, a_y, g), expressed in the yaw frame.
        psi = float(euler[2])
        _, _, a_fwd, a_left = cascade.yaw_frame(acc[0], acc[1], psi, SCALAR)
        theta_d, phi_d = band_tilt_setpoints(
            a_fwd, a_left, g, self.design.max_tilt, self.design.tilt_limit
        )
        psi_d = float(obs["reference_yaw"][0])

        references = np.array([phi_d, theta_d, psi_d, ref_pos[2]])
        measurements = np.array([euler[0], euler[1], psi, pos[2]])
        errors = np.empty((4, 3))
        e_p = errors[:, 0]
        np.subtract(references, measurements, out=e_p)
        e_p[2] = wrap_angle(e_p[2])
        if integrate:
            inside = np.abs(e_p) < self._axis_bands
            stepped = self._axis_integral + inside * e_p * dt
            self._axis_integral = np.minimum(
                np.maximum(stepped, -self._axis_limits), self._axis_limits
            )
        errors[:, 1] = self._axis_integral
        errors[:3, 2] = -rates
        errors[3, 2] = ref_vel[2] - vel[2]
        return references, measurements, errors

    def _outer_gains(self, xy_gains: np.ndarray | None) -> list[tuple[float, float, float]]:
        """(Kp, Ki, Kd) of x and y for this step as floats; a Ki change rescales that
        loop's integral so that Ki e_i is continuous (clamped to its limit, as inside)."""
        if xy_gains is None:
            gains = self._static_xy_rows
        else:
            gains = [tuple(float(v) for v in row) for row in xy_gains]
            if len(gains) != 2 or any(len(row) != 3 for row in gains):
                raise ConfigError(f"xy_gains must have shape (2, 3), got {np.shape(xy_gains)}")
        last = self._last_xy_ki
        if last is not None:
            for i in (0, 1):
                if gains[i][1] != last[i]:
                    self._xy_integral[i] = cascade.rescaled_xy_integral(
                        self._xy_integral[i], last[i], gains[i][1], self._xy_limit, SCALAR
                    )
        self._last_xy_ki = (gains[0][1], gains[1][1])
        return gains

    def _axis_errors_2dof(
        self, obs: Mapping[str, np.ndarray], gains, ff: tuple[float, float]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`axis_errors` of the 2-DOF form: weighted errors; the x/y integrators are
        updated here (their limit, the tilt, is known here), the inner ones in
        `apply_gains` once the mixer has spoken."""
        g, dt = self.params.gravity, self.dt
        pos, vel = obs["position"], obs["velocity"]
        euler, rates = obs["euler"], obs["euler_rates"]
        ref_pos, ref_vel = obs["reference_position"], obs["reference_velocity"]
        if self._ref_lp is None:
            start = cascade.prefilter_start(pos, euler, ref_vel, dt)
            self._ref_lp = [float(v) for v in start]
        lp, weights, lp_gains = self._ref_lp, self._weights, self._lp_gains

        def weighted(i: int, r: float, y: float, rate: float | None = None) -> float:
            lp[i] = cascade.prefilter(lp[i], lp_gains[i], r, rate, dt)
            return cascade.weighted_error(weights[i], r, lp[i], y)

        e_w = [
            weighted(0, float(ref_pos[0]), float(pos[0]), float(ref_vel[0])),
            weighted(1, float(ref_pos[1]), float(pos[1]), float(ref_vel[1])),
        ]

        acc = [0.0, 0.0]
        outer = np.empty((2, 3))
        for i in (0, 1):
            kp, ki, kd = gains[i]
            e_d = float(ref_vel[i] - vel[i])
            acc[i] = cascade.loop_output(kp, ki, kd, e_w[i], self._xy_integral[i], e_d) + ff[i]
            outer[i] = (e_w[i], self._xy_integral[i], e_d)
        self.last_outer = (outer, np.array(acc))
        psi = float(euler[2])
        c, s, a_fwd, a_left = cascade.yaw_frame(acc[0], acc[1], psi, SCALAR)
        theta_d, phi_d, fwd, left = tilt_setpoints(
            a_fwd, a_left, g, self.design.max_tilt, self.design.tilt_limit
        )
        # What the tilt limit lets through, back in the world frame (back-calculation).
        applied = (c * fwd - s * left, s * fwd + c * left)
        for i in (0, 1):
            ki = gains[i][1]
            if ki > 0:  # Ki = 0: the integral is frozen
                self._xy_integral[i] = cascade.back_calculation(
                    self._xy_integral[i],
                    e_w[i],
                    applied[i],
                    acc[i],
                    ki,
                    self._xy_tt,
                    dt,
                    self._xy_limit,
                    SCALAR,
                )
        psi_d = float(obs["reference_yaw"][0])

        references = np.array([phi_d, theta_d, psi_d, ref_pos[2]])
        measurements = np.array([euler[0], euler[1], psi, pos[2]])
        errors = np.empty((4, 3))
        errors[0, 0] = weighted(2, phi_d, float(euler[0]))
        errors[1, 0] = weighted(3, theta_d, float(euler[1]))
        errors[2, 0] = cascade.yaw_error(psi_d, psi)
        errors[3, 0] = weighted(4, float(ref_pos[2]), float(pos[2]), float(ref_vel[2]))
        errors[:, 1] = self._axis_integral
        errors[:3, 2] = -rates
        errors[3, 2] = ref_vel[2] - vel[2]
        return references, measurements, errors

    def _back_calculate(
        self,
        gains: np.ndarray,
        errors: np.ndarray,
        commands: np.ndarray,
        thrusts: np.ndarray,
        obs: Mapping[str, np.ndarray],
    ) -> None:
        """Step the inner integrators with back-calculation on what the mixer applied
        (commands: the total, PID plus feed-forward)."""
        applied = self.applied_accelerations(thrusts, obs)
        self.last_applied = applied
        self._axis_integral = cascade.back_calculation(
            self._axis_integral,
            errors[:, 0],
            applied,
            commands,
            gains[:, 1],
            self._axis_tt,
            self.dt,
            self._axis_limits,
            ARRAY,
        )

    def applied_accelerations(
        self, thrusts: np.ndarray, obs: Mapping[str, np.ndarray]
    ) -> np.ndarray:
        """Actuator thrusts (N,) N -> the per-axis accelerations they deliver on the nominal
        model (roll, pitch, yaw rad/s^2 in the Euler-rate approximation, J^-1 tau; vertical
        m/s^2 in the world frame), shape=(4,): the inverse of `commands_to_inputs` after
        the mixer (`cascade.Allocation.applied`)."""
        return self._allocation.applied(self.mixer.inputs(thrusts), obs["euler"])

    def commands_to_inputs(self, commands: np.ndarray, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """Per-axis accelerations (4,) -> the wrench (T N, tau_x, tau_y, tau_z N m) with
        gravity and tilt compensation: T = m (g + a_z) / cos(phi) cos(theta), tau = J a;
        the 2-DOF form caps T attitude first (`cascade.Allocation.wrench`)."""
        return self._allocation.wrench(commands, obs["euler"])

    def act(
        self, observation: Mapping[str, np.ndarray], gains: np.ndarray | None = None
    ) -> ControlOutput:
        """One control step. gains: per-axis (Kp, Ki, Kd), shape=(4, 3), or (6, 3) with the
        x and y loops' after the inner four; default static."""
        k = self.static_gains if gains is None else gains
        xy = None
        if len(k) == 6:
            k, xy = k[:4], k[4:]
        references, measurements, errors = self.axis_errors(observation, xy)
        return self.apply_gains(observation, k, references, measurements, errors)

    def apply_gains(
        self,
        observation: Mapping[str, np.ndarray],
        gains: np.ndarray,
        references: np.ndarray,
        measurements: np.ndarray,
        errors: np.ndarray,
        feedforward: np.ndarray | None = None,
    ) -> ControlOutput:
        """The inner loops' outputs for these gains, through the mixer (second half of `act`).

        gains: per-axis (Kp, Ki, Kd), shape=(4, 3). A change of a loop's Ki from the
        previous step rescales its integral so that Ki e_i is continuous (bumpless);
        errors[:, 1] is updated in place to the rescaled integral. The rescaled integral
        is still clamped to the loop's integral limit, so continuity holds unless that
        limit binds; a loop whose Ki becomes 0 keeps its integral (nothing to preserve).
        feedforward: per-axis accelerations (roll, pitch, yaw rad/s^2, z m/s^2),
        shape=(4,), added to the PID outputs; back-calculation sees the total.
        """
        ki = gains[:, 1]
        last = self._last_ki
        if last is not None and (ki != last).any():
            self._rescale_integral(last, ki, errors)
        self._last_ki = ki.copy()
        commands = cascade.inner_commands(gains, errors)
        if feedforward is not None:
            commands = commands + feedforward
        inputs = self.commands_to_inputs(commands, observation)
        mixed = self.mixer.mix(inputs[None])
        self._saturated = bool(mixed.saturated[0])
        if self.two_dof:
            self._back_calculate(gains, errors, commands, mixed.thrusts[0], observation)
        return ControlOutput(
            thrusts=mixed.thrusts[0],
            inputs=inputs,
            saturated=self._saturated,
            references=references,
            measurements=measurements,
            errors=errors,
            commands=commands,
            gains=gains,
            feedforward=feedforward,
        )

    def _rescale_integral(self, last: np.ndarray, ki: np.ndarray, errors: np.ndarray) -> None:
        """Bumpless Ki change: e_i <- e_i Ki_old / Ki_new on the loops whose Ki changed."""
        rescaled = cascade.rescaled_inner_integral(errors[:, 1], last, ki, self._axis_limits)
        errors[:, 1] = rescaled
        self._axis_integral = rescaled.copy()
