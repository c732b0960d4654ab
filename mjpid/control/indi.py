"""Incremental nonlinear dynamic inversion (Smeur, Chu & de Croon, JGCD 2016; Tal &
Karaman, IEEE T-CST 2021), controller `indi`, on the geometric loops of `se3`.

The outer loop asks for a world acceleration a_c = -Kx e_x - Ki e_i - Kv e_v (the `se3`
position loop; the committed design has no integral, Ki = 0: INDI is what removes a
steady force), the attitude loop for an angular acceleration alpha_d = -KR e_R - KW e_W
(the `se3` attitude loop). INDI then commands increments on what was applied:

    specific thrust:  s_c   = s_f + (a_c - a_f)                          (m/s^2, world)
    torque:           tau_c = tau_f + J (alpha_d - W'_f)                 (N m, body)

with a_f, W'_f the filtered measured linear acceleration and angular acceleration (the
velocity's and the body rates' differences over one control step, `velocity form`
below) and s_f, tau_f the same-filtered applied specific thrust vector (T R e3 / m,
world) and applied torque (B f of the thrusts the mixer delivered, one step late: that
is the step the measured differences respond to) -- the filter synchronisation: both
sides see the same lag, so the increment carries only what the model does not explain.
Written as an estimate, d_hat = a_f - s_f + g e3 (a force per unit mass) and
J^-1 tau_f - W'_f (a torque per unit inertia), INDI is the commanded dynamics minus the
filtered residual: everything the nominal model misses -- wind drag, a payload, a weak
rotor, a torque, the gyroscopic term -- is cancelled without an integrator, within a
few filter time constants. s_c is limited as in `se3` (tilt, vertical acceleration),
b3d = s_c / |s_c| and R_d as in `se3`, T = m s_c . R e3 (floored as in `se3`).

Filter: first-order low-pass of time constant `filter_time_constant` (exact
discretisation, alpha = 1 - exp(-dt / tau)), in velocity form
    y_f <- (1 - alpha) y_f + (alpha / dt) (y_k - y_{k-1}),  u_f <- (1 - alpha) u_f + alpha u_{k-1}
so the measurement enters only through its increment (no raw difference quotient).

`increment=False` flies the same loops with the increment off: s_c = a_c + g e3 and
tau_c = J alpha_d + W x J W (plain nonlinear dynamic inversion, the comparison of
tests/test_baselines.py). The committed parameters are in `mjpid/configs/indi.json`,
found by `train/tune_baselines.py`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from mjpid.control.base import ControlOutput
from mjpid.control.se3 import (
    GeometricDesign,
    SE3Controller,
    control_output,
    limit_acceleration,
    load_config,
)
from mjpid.errors import ConfigError
from mjpid.paths import PACKAGE_DIR
from mjpid.sim.vehicle import QuadrotorParams

INDI_CONFIG = PACKAGE_DIR / "configs" / "indi.json"


class SyncedFilter:
    """The INDI filter pair: a measured signal's filtered derivative and the same-filtered
    applied command (module doc), per component."""

    def __init__(self, size: int, dt: float, time_constant: float):
        if not time_constant > 0:
            raise ConfigError(f"INDI filter time constant must be > 0 s, got {time_constant}")
        self.size, self.dt = size, dt
        self.alpha = 1.0 - math.exp(-dt / time_constant)
        self.reset()

    def reset(self) -> None:
        self.derivative = np.zeros(self.size)
        """Filtered derivative of the measured signal (its unit per s)."""
        self.command = np.zeros(self.size)
        """Filtered applied command (the derivative's unit)."""
        self._last: np.ndarray | None = None
        self.started = False

    def update(self, measured: np.ndarray, applied: np.ndarray | None) -> None:
        """One step: the signal measured now and the command applied over the step that
        led here (None at the first step, which only records the signal)."""
        measured = np.asarray(measured, dtype=float)
        if self._last is not None and applied is not None:
            a = self.alpha
            if not self.started:  # start both at the first values: no start-up transient
                self.derivative = (measured - self._last) / self.dt
                self.command = np.array(applied, dtype=float)
                self.started = True
            else:
                self.derivative = (1.0 - a) * self.derivative + (a / self.dt) * (
                    measured - self._last
                )
                self.command = (1.0 - a) * self.command + a * applied
        self._last = measured.copy()

    @property
    def residual(self) -> np.ndarray:
        """Filtered derivative minus filtered command: what the model did not explain."""
        return self.derivative - self.command


class INDIController:
    """INDI on the `se3` loops (module doc)."""

    name = "indi"

    def __init__(
        self,
        params: QuadrotorParams,
        design: GeometricDesign | None = None,
        dt: float = 0.01,
        *,
        filter_time_constant: float | None = None,
        increment: bool = True,
        label: str = "indi",
        config: str | Path = INDI_CONFIG,
    ):
        """Args:
        params: the vehicle.
        design: the loops' gains and limits; default the committed `indi.json`'s.
        dt: control period, s.
        filter_time_constant: the synchronised low-pass tau, s; default `indi.json`'s.
        increment: False: the increment off (plain dynamic inversion, module doc).
        label: name shown in reports.
        config: the JSON file the defaults come from.
        """
        data = None
        if design is None or filter_time_constant is None:
            data = load_config(config, "indi config")
        if design is None:
            design = GeometricDesign.from_dict(data["design"])
        if filter_time_constant is None:
            filter_time_constant = float(data["filter_time_constant"])
        self.loops = SE3Controller(params, design, dt)
        self.params, self.design, self.dt = params, design, dt
        self.filter_time_constant = filter_time_constant
        self.increment = increment
        self.label = label
        self.linear = SyncedFilter(3, dt, filter_time_constant)
        self.angular = SyncedFilter(3, dt, filter_time_constant)
        self.reset()

    def reset(self) -> None:
        self.loops.reset()
        self.linear.reset()
        self.angular.reset()
        self._applied: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def force_estimate(self) -> np.ndarray:
        """d_hat = a_f - s_f + g e3: the unexplained force per unit mass, m/s^2, world
        (the filtered command holds s - g e3 already)."""
        return self.linear.residual.copy()

    @property
    def torque_estimate(self) -> np.ndarray:
        """W'_f - J^-1 tau_f: the unexplained angular acceleration, rad/s^2, body."""
        return self.angular.residual.copy()

    def act(self, obs: Mapping[str, np.ndarray]) -> ControlOutput:
        p, d, loops = self.params, self.design, self.loops
        rates = np.asarray(obs["body_rates"], dtype=float)
        applied = self._applied
        self.linear.update(obs["velocity"], None if applied is None else applied[0])
        self.angular.update(rates, None if applied is None else applied[1])
        acc, e_x, e_i, e_v = loops.acceleration_command(obs)
        wanted = acc.copy()
        if self.increment and self.linear.started:
            wanted = wanted - self.force_estimate
        s, limited = limit_acceleration(wanted, p.gravity, d.max_tilt, d.max_vertical_accel)
        rotation, desired, e_r, e_w, alpha = loops.attitude(obs, s)
        wrench = np.empty(4)
        wrench[0] = loops.collective(s, rotation)
        if self.increment and self.angular.started:
            # tau_f + J (alpha_d - W'_f), with J^-1 tau_f filtered as an acceleration
            wrench[1:] = loops.inertia @ (alpha - self.torque_estimate)
        else:
            wrench[1:] = loops.inertia @ alpha + np.cross(rates, loops.inertia @ rates)
        thrusts, saturated = loops.mix(wrench)
        loops._limited = limited or saturated
        # What the mixer delivered, for the next step's synchronised filters.
        delivered = loops.mixer.inputs(thrusts)
        specific = rotation[:, 2] * (delivered[0] / p.mass)
        specific[2] -= p.gravity  # compared with the measured acceleration a = s - g e3 + d
        self._applied = (specific, loops.inertia_inv @ delivered[1:])
        commands = np.array([alpha[0], alpha[1], alpha[2], s[2] - p.gravity])
        return control_output(
            thrusts,
            wrench,
            saturated,
            desired,
            obs,
            e_x,
            e_i,
            e_v,
            e_r,
            e_w,
            commands,
            position_gains=loops.position_gains,
            attitude_gains=loops.attitude_gains,
        )
