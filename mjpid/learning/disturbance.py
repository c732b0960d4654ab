"""What the identification net's one-step prediction error says about the plant: the
"plant" tuner inputs and the identifier-driven disturbance feed-forward (issue 12).

The identifier predicts mu(t) = 2 s(t) - s(t-1) + D head for s(t+1), D = dt^2 c (c the
command scale), so c head is the acceleration it predicts (c head + u(t) with
identifier_prior "nominal", whose head starts at zero: the untrained identifier is then
the nominal plant, and the residual the classical disturbance observer's). At t+1 the residual
s(t+1) - mu(t), divided by dt^2, is the measured minus the predicted acceleration: an
acceleration deficit per axis (rad/s^2 for roll, pitch, yaw; m/s^2 for z). A payload
the identifier has not seen makes the vehicle climb less than predicted (a negative z
deficit); a weak rotor leaves a torque deficit on roll and pitch.

`ResidualFilter` low-passes it (first order, exact for a residual held over a step):
  residual  = LP_residual_tau(residual / D)            (the tuner input, units of D)
  d_hat     = LP_feedforward_tau(residual / dt^2)       (rad/s^2, m/s^2)
and the feed-forward is -d_hat, clipped to +-feedforward_limit c.

Under online learning the identifier is trained on what the plant did, disturbance
included, so it learns the deficit into its own prediction: the residual, d_hat and the
feed-forward fade (over the identifier's learning time) and the PID's integral takes
the disturbance back. Frozen, the identifier keeps the plant it was trained on as its
reference, and the feed-forward stays.
"""

from __future__ import annotations

import math

import numpy as np

from mjpid.learning.nets import mlp_apply_numpy


def identifier_mean(
    layers, u, s, s_prev, scales: dict[str, np.ndarray], dt: float, nominal: bool = False
):
    """mu(t) of the identification net (numpy, no autograd), shape=(A,).

    layers: `numpy_layers` of the actor; u, s, s_prev: u(t), s(t), s(t-1), raw units,
    shape=(A,); scales: "command", "state", "rate" (A,) arrays of the config. The same
    features as `objectives.sysid_features` and the same mean as `objectives.sysid_gaussian`
    (nominal: identifier_prior "nominal", the mean adds dt^2 u).
    """
    command = scales["command"]
    x = np.stack([u / command, s / scales["state"], (s - s_prev) / (dt * scales["rate"])], -1)
    head = mlp_apply_numpy(layers, x[:, None, :])[:, 0, 0]
    return 2.0 * s - s_prev + dt * dt * (command * head + (u if nominal else 0.0))


class ResidualFilter:
    """One environment's low-passed identifier residual and disturbance estimate."""

    def __init__(
        self,
        command_scale,
        dt: float,
        residual_tau: float,
        feedforward_tau: float,
        limit: float,
        washout_tau: float = 0.0,
        washout_order: int = 1,
    ):
        """command_scale: c per axis (A,: 4, or 6 with the x/y agents, whose deficit is a
        world-frame acceleration, m/s^2); dt: control period, s; residual_tau,
        feedforward_tau: time constants, s; limit: largest feed-forward in units of c;
        washout_tau: time constant of the slow part of d_hat that the feed-forward leaves
        out, s (0: none; `AgentConfig.feedforward_washout_tau`); washout_order: 1 or 2
        high-passes in series (`AgentConfig.feedforward_washout_order`)."""
        self.command = np.asarray(command_scale, dtype=float)
        self.prediction = dt * dt * self.command
        self.dt = dt
        self.alpha_residual = 1.0 - math.exp(-dt / residual_tau)
        self.alpha_feedforward = 1.0 - math.exp(-dt / feedforward_tau)
        self.limit = limit * self.command
        self.mu: np.ndarray | None = None
        self.residual = np.zeros(len(self.command))
        self.d_hat = np.zeros(len(self.command))
        self.alpha_washout = 1.0 - math.exp(-dt / washout_tau) if washout_tau > 0 else None
        self.d_slow = np.zeros(len(self.command))
        self.washout_order = washout_order
        self.h_slow = np.zeros(len(self.command))  # order 2: the slow part of d_hat - d_slow

    def observe(self, s: np.ndarray) -> None:
        """Take the measured s(t): compare it with the prediction made at t-1 (nothing at
        an episode's first step) and step both low-passes."""
        if self.mu is None:
            return
        error = s - self.mu
        error[2] = (error[2] + math.pi) % (2.0 * math.pi) - math.pi  # yaw: wrapped
        self.residual += self.alpha_residual * (error / self.prediction - self.residual)
        self.d_hat += self.alpha_feedforward * (error / (self.dt * self.dt) - self.d_hat)
        if self.alpha_washout is not None:
            self.d_slow += self.alpha_washout * (self.d_hat - self.d_slow)
            if self.washout_order == 2:
                self.h_slow += self.alpha_washout * (self.d_hat - self.d_slow - self.h_slow)

    def predict(self, mu: np.ndarray) -> None:
        """The identifier's prediction of s(t+1), made once u(t) is known."""
        self.mu = np.array(mu, dtype=float)

    def feedforward(self) -> np.ndarray:
        """-d_hat, clipped to +-limit (rad/s^2, m/s^2), shape=(A,). With a washout,
        -(d_hat - d_slow), d_slow = LP_washout_tau(d_hat): a standing bias of the
        identifier (a constant d_hat) is not fed forward, a change is at once and fades
        over washout_tau while the PID's integral takes it over. Order 2: -(h - LP(h)),
        h = d_hat - d_slow, the high-pass twice: its response to a bias that appears
        integrates to zero (the first order's to washout_tau times the bias), so the
        feed-forward's mean over a flight carries no standing bias."""
        if self.alpha_washout is None:
            d = self.d_hat
        elif self.washout_order == 2:
            d = self.d_hat - self.d_slow - self.h_slow
        else:
            d = self.d_hat - self.d_slow
        return np.clip(-d, -self.limit, self.limit)
