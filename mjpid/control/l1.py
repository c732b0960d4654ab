"""L1 adaptive augmentation of the geometric controller (L1Quad: Wu et al., 2023),
controller `se3_l1`.

State z = (v, W): world velocity, m/s, and body rates, rad/s. The state predictor runs
the nominal model plus the estimate sigma_hat (per unit mass and inertia) and a
Hurwitz error feedback A_s (ztilde = z_hat - z):

    v_hat' = -g e3 + (T / m) R e3 + sigma_v + a_s (v_hat - v)           (m/s^2, world)
    W_hat' = J^-1 (M - W x J W) + sigma_W + a_s (W_hat - W)             (rad/s^2, body)

stepped once per control period T_s with the wrench (T, M) the mixer delivered.
Piecewise-constant adaptation: over each period sigma is held, and the value that
would cancel the prediction error in one period is

    sigma_hat = -Phi^-1 e^{A_s T_s} ztilde,   Phi = A_s^-1 (e^{A_s T_s} - I)

(A_s = a_s I: a scalar gain a_s e^{a_s T_s} / (e^{a_s T_s} - 1) on -ztilde). The matched
part of the estimate -- along the thrust axis, sigma_T = sigma_v . R e3, and the angular
one, sigma_W -- is low-pass filtered (first order, cutoffs `thrust_cutoff` and
`moment_cutoff`, rad/s) and subtracted from the baseline's wrench:

    T = T_se3 - m LP(sigma_T),   M = M_se3 - J LP(sigma_W)

The unmatched part (the body x, y components of sigma_v: a horizontal wind's push, for
instance) stays in the predictor, as in L1Quad, and is left to the baseline's integral.
The committed parameters are in `mjpid/configs/se3_l1.json`, found by
`train/tune_baselines.py`.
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
    load_config,
    rotation_from_euler,
)
from mjpid.errors import ConfigError
from mjpid.paths import PACKAGE_DIR
from mjpid.sim.vehicle import QuadrotorParams

L1_CONFIG = PACKAGE_DIR / "configs" / "se3_l1.json"


class L1Adaptation:
    """The state predictor, piecewise-constant adaptation law and low-pass filters."""

    def __init__(
        self,
        params: QuadrotorParams,
        dt: float,
        *,
        predictor_pole: float,
        thrust_cutoff: float,
        moment_cutoff: float,
    ):
        """Args:
        params: the vehicle (m, J, g of the nominal model).
        dt: the adaptation period T_s, s (one control step).
        predictor_pole: a_s < 0, 1/s (A_s = a_s I).
        thrust_cutoff, moment_cutoff: low-pass cutoffs of the compensation, rad/s (> 0).
        """
        if not predictor_pole < 0:
            raise ConfigError(f"L1 predictor_pole must be < 0 (Hurwitz), got {predictor_pole}")
        if not (thrust_cutoff > 0 and moment_cutoff > 0):
            raise ConfigError("L1 low-pass cutoffs must be > 0 rad/s")
        self.params, self.dt = params, dt
        self.mass, self.gravity = params.mass, params.gravity
        self.inertia = np.array(params.inertia_tensor, dtype=float)
        self.inertia_inv = np.linalg.inv(self.inertia)
        self.pole = predictor_pole
        e = math.exp(predictor_pole * dt)
        self.gain = predictor_pole * e / (e - 1.0)  # sigma_hat = -gain ztilde
        self.alpha_thrust = 1.0 - math.exp(-thrust_cutoff * dt)
        self.alpha_moment = 1.0 - math.exp(-moment_cutoff * dt)
        self.reset()

    def reset(self) -> None:
        self.v_hat: np.ndarray | None = None
        self.w_hat: np.ndarray | None = None
        self.sigma_v = np.zeros(3)
        """Estimated unexplained acceleration of the velocity, m/s^2, world, shape=(3,)."""
        self.sigma_w = np.zeros(3)
        """Estimated unexplained angular acceleration, rad/s^2, body, shape=(3,)."""
        self.thrust_compensation = 0.0
        """LP(sigma_T), m/s^2 along the thrust axis (subtracted times m)."""
        self.moment_compensation = np.zeros(3)
        """LP(sigma_W), rad/s^2 (subtracted times J)."""

    def adapt(self, velocity: np.ndarray, rates: np.ndarray, rotation: np.ndarray) -> None:
        """The adaptation law at a sample: sigma_hat from the prediction error, then the
        filtered matched compensation."""
        if self.v_hat is None:
            self.v_hat, self.w_hat = velocity.copy(), rates.copy()
        self.sigma_v = -self.gain * (self.v_hat - velocity)
        self.sigma_w = -self.gain * (self.w_hat - rates)
        matched = float(self.sigma_v @ rotation[:, 2])
        self.thrust_compensation += self.alpha_thrust * (matched - self.thrust_compensation)
        self.moment_compensation = self.moment_compensation + self.alpha_moment * (
            self.sigma_w - self.moment_compensation
        )

    def predict(
        self, velocity: np.ndarray, rates: np.ndarray, rotation: np.ndarray, wrench: np.ndarray
    ) -> None:
        """Step the predictor over one period with the delivered wrench (T N, M N m)."""
        j = self.inertia
        v_dot = rotation[:, 2] * (wrench[0] / self.mass) + self.sigma_v
        v_dot[2] -= self.gravity
        v_dot += self.pole * (self.v_hat - velocity)
        w_dot = self.inertia_inv @ (wrench[1:] - np.cross(rates, j @ rates)) + self.sigma_w
        w_dot += self.pole * (self.w_hat - rates)
        self.v_hat = self.v_hat + self.dt * v_dot
        self.w_hat = self.w_hat + self.dt * w_dot


class SE3L1Controller:
    """`se3` plus the L1 adaptive augmentation (module doc)."""

    name = "se3_l1"

    def __init__(
        self,
        params: QuadrotorParams,
        dt: float = 0.01,
        *,
        design: GeometricDesign | None = None,
        predictor_pole: float | None = None,
        thrust_cutoff: float | None = None,
        moment_cutoff: float | None = None,
        label: str = "se3_l1",
        config: str | Path = L1_CONFIG,
    ):
        """Args: the vehicle, control period dt (s), and the `L1Adaptation` parameters;
        any left out come from `config` (`mjpid/configs/se3_l1.json`); design: the
        baseline's (default the config's, which names the se3 design it augments)."""
        data = load_config(config, "se3_l1 config")
        if design is None:
            design = GeometricDesign.from_dict(data["design"])
        l1 = data["l1"]
        self.baseline = SE3Controller(params, design, dt)
        self.adaptation = L1Adaptation(
            params,
            dt,
            predictor_pole=float(
                l1["predictor_pole"] if predictor_pole is None else predictor_pole
            ),
            thrust_cutoff=float(l1["thrust_cutoff"] if thrust_cutoff is None else thrust_cutoff),
            moment_cutoff=float(l1["moment_cutoff"] if moment_cutoff is None else moment_cutoff),
        )
        self.params, self.dt, self.label = params, dt, label
        self.reset()

    def reset(self) -> None:
        self.baseline.reset()
        self.adaptation.reset()

    def act(self, obs: Mapping[str, np.ndarray]) -> ControlOutput:
        base, l1, p = self.baseline, self.adaptation, self.params
        velocity = np.array(obs["velocity"], dtype=float)
        rates = np.array(obs["body_rates"], dtype=float)
        wrench, limited, parts = base.baseline(obs)
        rotation = rotation_from_euler(obs["euler"])
        l1.adapt(velocity, rates, rotation)
        compensation = np.empty(4)
        compensation[0] = -p.mass * l1.thrust_compensation
        compensation[1:] = -(base.inertia @ l1.moment_compensation)
        total = wrench + compensation
        thrusts, saturated = base.mix(total)
        base._limited = limited or saturated
        l1.predict(velocity, rates, rotation, base.mixer.inputs(thrusts))
        feedforward = np.empty(4)
        feedforward[:3] = -l1.moment_compensation
        feedforward[3] = -l1.thrust_compensation
        return control_output(
            thrusts,
            total,
            saturated,
            parts[0],
            obs,
            *parts[1:],
            position_gains=base.position_gains,
            attitude_gains=base.attitude_gains,
            feedforward=feedforward,
            e_ir=base.attitude_integral,
        )
