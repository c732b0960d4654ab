"""A classical disturbance observer on the cascade's four inner axes (controller `pid_dob`).

Every inner loop of `CascadePID` commands an acceleration, and once m, J and l are
divided out the plant it sees is a unit double integrator per axis:

    roll'' = a_roll + d_roll,  pitch'' = a_pitch + d_pitch,  yaw'' = a_yaw + d_yaw   (rad/s^2)
    z''    = a_z + d_z                                                              (m/s^2, world)

with a the acceleration the mixer actually delivered on the nominal model
(`CascadePID.applied_accelerations`: after the vertical clamp, the thrust cap and rotor
saturation) and d everything the nominal model does not explain: a payload
(d_z = (a_z + g)(m_nom / m_true - 1) = g (1 - m_true / m_nom) once it hovers: -0.6 g
with 60 % extra mass), a weak
rotor, a shifted inertia, wind. The observer estimates

    d_hat = LP_tau(rate' - a_prev)

per axis, rate the measured Euler rates (roll, pitch, yaw) and vertical velocity, a_prev
the previous step's delivered acceleration, LP_tau a first-order low-pass of time
constant tau (exact discretisation, gain alpha = 1 - exp(-dt / tau) per step; tau per axis possible). It is
written in velocity form,

    d_hat <- (1 - alpha) d_hat + (alpha / dt) (rate_k - rate_{k-1}) - alpha a_{k-1},

so the measured rate enters only through its increment over one step scaled by
alpha / dt ~ 1 / tau, never as a raw difference quotient divided by dt. The feed-forward
is -d_hat, added to the PID outputs (`ControlOutput.feedforward`): the PID then sees the
nominal plant, and its integral no longer has to carry the load. d_hat is clamped to
`FEEDFORWARD_LIMITS` so a fault the vehicle cannot fly through (or a sensor glitch)
cannot command more than a bounded share of the rotors' authority.

`TIME_CONSTANT` = 0.1 s and the axes fed forward were chosen by measurement (one 50 s
lap of the square, seed 0, peak 3-D deviation after the event; docs/control.md, "Disturbance
observer"). On all four axes at 0.1 s, payload_60_step and rotor_loss_60 fall from
0.148 / 0.086 m (pid) to 0.038 / 0.023 m (0.05 s: 0.023 / 0.014 m, but motor_lag's cost
+15 %; 0.2 / 0.4 s: 0.059 / 0.083 m on the payload), yet with a 50 ms motor lag and one
step of sensor latency together (motor_lag+sensor_noise) the roll and pitch observers
take the attitude loops' thin phase margin and the vehicle hits the attitude limit in
seconds, at every attitude tau from 0.1 to 0.5 s, with a second-order Q filter, and with
a lag or a delay in the observer's nominal model (which then broke inertia_200);
at 1 s they fly it but make inertia_200 1.9x worse. So `pid_dob` feeds forward yaw and
z only (`FEEDFORWARD_AXES`; the roll and pitch estimates are kept, not applied):
payload_60_step 0.038 m, rotor_loss_60 0.080 m; no preset scenario worse, and of 8
randomized laps it ends early in the same two as pid.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from mjpid.control.base import ControlOutput
from mjpid.control.gains import CascadeDesign
from mjpid.control.pid import CascadePID
from mjpid.errors import ConfigError
from mjpid.sim.vehicle import QuadrotorParams

#: Observer low-pass time constant tau, s (one for every axis).
TIME_CONSTANT = 0.1
#: The axes whose estimate `DOBPID` feeds forward (roll, pitch, yaw, z); see the module doc.
FEEDFORWARD_AXES = (False, False, True, True)
#: Clamp on |d_hat| (so on the feed-forward) per axis: roll, pitch 40 rad/s^2 (about a
#: third of the roll authority l T_max / J of the reference vehicle), yaw 10 rad/s^2,
#: z 8 m/s^2 (0.8 g: an unknown payload of up to 80 % of the mass, at hover).
FEEDFORWARD_LIMITS = (40.0, 40.0, 10.0, 8.0)


class DisturbanceObserver:
    """Per-axis disturbance estimate of a unit double integrator (see the module doc)."""

    def __init__(
        self,
        dt: float,
        time_constant: float | tuple[float, ...] = TIME_CONSTANT,
        limits: tuple[float, ...] = FEEDFORWARD_LIMITS,
    ):
        """Args:
        dt: control period, s.
        time_constant: low-pass tau, s (> 0): one for every axis, or 4 (roll, pitch, yaw, z).
        limits: clamp on |d_hat| per axis (roll, pitch, yaw rad/s^2, z m/s^2), shape=(4,).
        """
        tc = np.broadcast_to(np.asarray(time_constant, dtype=float), (4,))
        if not np.all(tc > 0):
            raise ConfigError(f"observer time constant must be > 0 s, got {time_constant}")
        self.limits = np.array(limits, dtype=float)
        if self.limits.shape != (4,) or np.any(self.limits < 0):
            raise ConfigError("observer limits must be 4 numbers >= 0 (roll, pitch, yaw, z)")
        self.dt = dt
        self.time_constant = time_constant
        self.alpha = 1.0 - np.exp(-dt / tc)
        self.reset()

    def reset(self) -> None:
        self.estimate = np.zeros(4)
        """d_hat: roll, pitch, yaw rad/s^2, z m/s^2, shape=(4,)."""
        self._last_rates: np.ndarray | None = None

    def update(self, rates: np.ndarray, applied: np.ndarray | None) -> np.ndarray:
        """One step: rates (roll, pitch, yaw rate rad/s, vertical velocity m/s) measured
        now, applied the accelerations delivered over the step that led here (None at
        the first step). Returns d_hat, shape=(4,)."""
        rates = np.asarray(rates, dtype=float)
        if self._last_rates is not None and applied is not None:
            a = self.alpha
            d = (1.0 - a) * self.estimate + (a / self.dt) * (rates - self._last_rates) - a * applied
            self.estimate = np.clip(d, -self.limits, self.limits)
        self._last_rates = rates.copy()
        return self.estimate


class DOBPID:
    """The static cascade PID plus a disturbance observer on roll, pitch, yaw and z:
    feed-forward = -d_hat on the `axes` fed forward, 0 on the others
    (`ControlOutput.feedforward`)."""

    name = "pid_dob"

    def __init__(
        self,
        params: QuadrotorParams,
        design: CascadeDesign | None = None,
        dt: float = 0.01,
        *,
        time_constant: float | tuple[float, ...] = TIME_CONSTANT,
        limits: tuple[float, ...] = FEEDFORWARD_LIMITS,
        axes: tuple[bool, ...] = FEEDFORWARD_AXES,
        axis_gains: np.ndarray | None = None,
        label: str = "pid_dob",
    ):
        """Args as `CascadePID`, plus the observer's time_constant (s) and limits (see
        `DisturbanceObserver`), and axes: which of (roll, pitch, yaw, z) get the feed-forward."""
        self._sign = -np.array(axes, dtype=float)
        if self._sign.shape != (4,):
            raise ConfigError("axes must be 4 flags (roll, pitch, yaw, z)")
        self.cascade = CascadePID(params, design, dt, axis_gains=axis_gains, label=label)
        self.observer = DisturbanceObserver(dt, time_constant, limits)
        self.label = label
        self.dt = dt
        self.reset()

    @property
    def static_gains(self) -> np.ndarray:
        return self.cascade.static_gains

    def reset(self) -> None:
        self.cascade.reset()
        self.observer.reset()
        self._applied: np.ndarray | None = None

    def act(
        self, observation: Mapping[str, np.ndarray], gains: np.ndarray | None = None
    ) -> ControlOutput:
        """One control step. gains: per-axis (Kp, Ki, Kd), shape=(4, 3); default static."""
        cascade = self.cascade
        references, measurements, errors = cascade.axis_errors(observation)
        rates = np.empty(4)
        rates[:3] = observation["euler_rates"]
        rates[3] = observation["velocity"][2]
        feedforward = self._sign * self.observer.update(rates, self._applied)
        k = cascade.static_gains if gains is None else gains
        out = cascade.apply_gains(
            observation, k, references, measurements, errors, feedforward=feedforward
        )
        applied = cascade.last_applied if cascade.two_dof else None
        if applied is None:
            applied = cascade.applied_accelerations(out.thrusts, observation)
        self._applied = applied
        return out
