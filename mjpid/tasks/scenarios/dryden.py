"""Dryden turbulence (MIL-F-8785C) as a discrete linear filter: the shaping filters' state
space, their exact discretisation (Van Loan) and the stationary state covariance a gust
starts from."""

from __future__ import annotations

import math

import numpy as np


class DrydenGust:
    """Dryden turbulence (u, v, w), exact discretisation at step h (Van Loan).

    Continuous filters (MIL-F-8785C), T = L / V, driven by white noise of two-sided
    intensity pi (the spec's unit one-sided spectrum), so that each output has variance
    sigma^2:
        H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + T_u s)
        H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) T_v s) / (1 + T_v s)^2
        H_w(s) likewise with L_w, sigma_w.
    """

    def __init__(self, sigma: np.ndarray, length: np.ndarray, airspeed: float, h: float, rng):
        self.rng = rng
        self.sigma = np.asarray(sigma, float)
        self.filters = []  # (Phi, chol(Qd), C) per component
        for i in range(3):
            a, b, c = dryden_state_space(
                self.sigma[i], float(length[i]), airspeed, first_order=i == 0
            )
            phi, qd = van_loan(a, b, math.pi, h)
            self.filters.append((phi, _safe_cholesky(qd), c))
        self.reset()

    def reset(self) -> None:
        """Start from the filters' stationary distribution."""
        self.states = []
        for phi, chol, _ in self.filters:
            n = phi.shape[0]
            p = stationary_covariance(phi, chol @ chol.T)
            self.states.append(_safe_cholesky(p) @ self.rng.standard_normal(n))

    def step(self) -> np.ndarray:
        """Advance one step; the gust (u, v, w), m/s."""
        out = np.empty(3)
        for i, (phi, chol, c) in enumerate(self.filters):
            x = phi @ self.states[i] + chol @ self.rng.standard_normal(phi.shape[0])
            self.states[i] = x
            out[i] = c @ x
        return out


def dryden_state_space(sigma: float, length: float, airspeed: float, *, first_order: bool):
    """(A, B, C) of the Dryden filter for one component (B for unit-intensity input)."""
    t = length / airspeed
    if first_order:
        k = sigma * math.sqrt(2.0 * length / (math.pi * airspeed))
        return np.array([[-1.0 / t]]), np.array([[1.0]]), np.array([k / t])
    k = sigma * math.sqrt(length / (math.pi * airspeed))
    # K (1 + sqrt3 T s) / (T s + 1)^2 in controllable canonical form.
    a = np.array([[0.0, 1.0], [-1.0 / t**2, -2.0 / t]])
    b = np.array([[0.0], [1.0]])
    c = np.array([k / t**2, k * math.sqrt(3.0) / t])
    return a, b, c


def van_loan(a: np.ndarray, b: np.ndarray, intensity: float, h: float):
    """Exact discretisation of x' = A x + B w, E[w(t) w(s)] = intensity delta(t - s):
    (Phi = e^{Ah}, Qd = int_0^h e^{At} B q B^T e^{A^T t} dt)."""
    from scipy.linalg import expm

    n = a.shape[0]
    m = np.zeros((2 * n, 2 * n))
    m[:n, :n] = -a
    m[:n, n:] = intensity * b @ b.T
    m[n:, n:] = a.T
    e = expm(m * h)
    phi = e[n:, n:].T
    return phi, phi @ e[:n, n:]


def stationary_covariance(phi: np.ndarray, qd: np.ndarray) -> np.ndarray:
    from scipy.linalg import solve_discrete_lyapunov

    return solve_discrete_lyapunov(phi, qd)


def _safe_cholesky(m: np.ndarray) -> np.ndarray:
    m = 0.5 * (m + m.T)
    w, v = np.linalg.eigh(m)
    return v @ np.diag(np.sqrt(np.clip(w, 0.0, None)))
