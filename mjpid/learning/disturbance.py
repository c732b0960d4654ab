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
    layers,
    u,
    s,
    s_prev,
    scales: dict[str, np.ndarray],
    dt: float,
    nominal: bool = False,
    *,
    by_row: bool = False,
):
    """mu(t) of the identification net (numpy, no autograd), shape=(A,) or (A, E).

    layers: `numpy_layers` of the actor; u, s, s_prev: u(t), s(t), s(t-1), raw units,
    shape=(A,), or (A, E) for E environments in one forward; scales: "command", "state",
    "rate" arrays of the config, (A,), or (A, 1) for E environments. The same
    features as `objectives.sysid_features` and the same mean as `objectives.sysid_gaussian`
    (nominal: identifier_prior "nominal", the mean adds dt^2 u; by_row: the forward of
    each environment alone, `mlp_apply_numpy`'s).
    """
    command = scales["command"]
    x = np.stack([u / command, s / scales["state"], (s - s_prev) / (dt * scales["rate"])], -1)
    head = mlp_apply_numpy(layers, x if x.ndim == 3 else x[:, None, :], by_row=by_row)[..., 0]
    if x.ndim == 2:
        head = head[:, 0]
    return 2.0 * s - s_prev + dt * dt * (command * head + (u if nominal else 0.0))


class ResidualFilter:
    """The low-passed identifier residual and disturbance estimate of one environment
    (arrays (A,)), or of E at once (num_envs: arrays (A, E), axes first like the agent's)."""

    def __init__(
        self,
        command_scale,
        dt: float,
        residual_tau: float,
        feedforward_tau: float,
        limit: float,
        washout_tau: float = 0.0,
        washout_order: int = 1,
        num_envs: int | None = None,
    ):
        """command_scale: c per axis (A,: 4, or 6 with the x/y agents, whose deficit is a
        world-frame acceleration, m/s^2); dt: control period, s; residual_tau,
        feedforward_tau: time constants, s; limit: largest feed-forward in units of c;
        washout_tau: time constant of the slow part of d_hat that the feed-forward leaves
        out, s (0: none; `AgentConfig.feedforward_washout_tau`); washout_order: 1 or 2
        high-passes in series (`AgentConfig.feedforward_washout_order`); num_envs: E, or
        None for one environment."""
        command = np.asarray(command_scale, dtype=float)
        shape = command.shape if num_envs is None else (len(command), num_envs)
        self.command = command if num_envs is None else command[:, None]
        self.batched = num_envs is not None
        self.prediction = dt * dt * self.command
        self.dt = dt
        self.alpha_residual = 1.0 - math.exp(-dt / residual_tau)
        self.alpha_feedforward = 1.0 - math.exp(-dt / feedforward_tau)
        self.limit = limit * self.command
        self.mu = np.zeros(shape)
        """The prediction of s(t+1) made at t, per axis (and environment)."""
        self.has_mu = np.zeros(() if num_envs is None else num_envs, dtype=bool)
        """Whether a prediction was made (not at an episode's first step)."""
        self.residual = np.zeros(shape)
        self.d_hat = np.zeros(shape)
        self.alpha_washout = 1.0 - math.exp(-dt / washout_tau) if washout_tau > 0 else None
        self.d_slow = np.zeros(shape)
        self.washout_order = washout_order
        self.h_slow = np.zeros(shape)  # order 2: the slow part of d_hat - d_slow

    def _ix(self, rows):
        """Index of these environments' columns (all when None; one environment: all)."""
        if not self.batched:
            return (...,)
        return (slice(None), slice(None) if rows is None else rows)

    def observe(self, s: np.ndarray, rows=None) -> None:
        """Take the measured s(t) (A,), or (A, R) of environments `rows`: compare it with
        the prediction made at t-1 (nothing at an episode's first step) and step both
        low-passes."""
        ix = self._ix(rows)
        have = self.has_mu[ix[1:]]
        if not have.any():
            return
        error = s - self.mu[ix]
        error[2] = (error[2] + math.pi) % (2.0 * math.pi) - math.pi  # yaw: wrapped
        residual, d_hat = self.residual[ix], self.d_hat[ix]
        new_residual = residual + self.alpha_residual * (error / self.prediction - residual)
        new_d_hat = d_hat + self.alpha_feedforward * (error / (self.dt * self.dt) - d_hat)
        new_slow = None
        if self.alpha_washout is not None:
            slow = self.d_slow[ix]
            new_slow = slow + self.alpha_washout * (new_d_hat - slow)
            if self.washout_order == 2:
                h_slow = self.h_slow[ix]
                new_h = h_slow + self.alpha_washout * (new_d_hat - new_slow - h_slow)
        if not have.all():  # environments without a prediction keep theirs
            new_residual = np.where(have, new_residual, residual)
            new_d_hat = np.where(have, new_d_hat, d_hat)
            if new_slow is not None:
                new_slow = np.where(have, new_slow, slow)
                if self.washout_order == 2:
                    new_h = np.where(have, new_h, h_slow)
        self.residual[ix] = new_residual
        self.d_hat[ix] = new_d_hat
        if new_slow is not None:
            self.d_slow[ix] = new_slow
            if self.washout_order == 2:
                self.h_slow[ix] = new_h

    def predict(self, mu: np.ndarray, rows=None) -> None:
        """The identifier's prediction of s(t+1) (A,) or (A, R), made once u(t) is known."""
        ix = self._ix(rows)
        self.mu[ix] = mu
        self.has_mu[ix[1:]] = True

    def feedforward(self, rows=None) -> np.ndarray:
        """-d_hat, clipped to +-limit (rad/s^2, m/s^2), shape=(A,) or (A, R). With a
        washout, -(d_hat - d_slow), d_slow = LP_washout_tau(d_hat): a standing bias of the
        identifier (a constant d_hat) is not fed forward, a change is at once and fades
        over washout_tau while the PID's integral takes it over. Order 2: -(h - LP(h)),
        h = d_hat - d_slow, the high-pass twice: its response to a bias that appears
        integrates to zero (the first order's to washout_tau times the bias), so the
        feed-forward's mean over a flight carries no standing bias."""
        ix = self._ix(rows)
        if self.alpha_washout is None:
            d = self.d_hat[ix]
        elif self.washout_order == 2:
            d = self.d_hat[ix] - self.d_slow[ix] - self.h_slow[ix]
        else:
            d = self.d_hat[ix] - self.d_slow[ix]
        return np.clip(-d, -self.limit, self.limit)
