"""The one controller interface: reset, then observation in, rotor thrusts out."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Protocol

import numpy as np

#: The paper's four SISO subsystems, in this order everywhere: phi, theta, psi, z.
AXES = ("roll", "pitch", "yaw", "z")


@dataclasses.dataclass(frozen=True, eq=False)
class ControlOutput:
    """One control step's result. Axis arrays follow `AXES` (roll, pitch, yaw, z)."""

    thrusts: np.ndarray
    """Rotor thrust commands after saturation, N, shape=(N,) (one per actuator): the action."""
    inputs: np.ndarray
    """Requested body wrench (T N, tau_x, tau_y, tau_z N m) before saturation, shape=(4,)."""
    saturated: bool
    """Whether the mixer had to change the request to fit the rotor limits."""
    references: np.ndarray
    """Per-axis setpoints (phi_d, theta_d, psi_d rad, z_d m), shape=(4,)."""
    measurements: np.ndarray
    """Per-axis measured states (phi, theta, psi rad, z m), shape=(4,)."""
    errors: np.ndarray
    """Per-axis PID errors (e_p, e_i, e_d), shape=(4, 3)."""
    commands: np.ndarray
    """Per-axis accelerations sent to `commands_to_inputs`: angular accelerations rad/s^2
    (roll, pitch, yaw) and vertical acceleration m/s^2 (z), shape=(4,). The PID outputs
    plus `feedforward`; the PID part alone is `commands - feedforward`."""
    gains: np.ndarray
    """Per-axis gains (Kp, Ki, Kd) used this step, shape=(4, 3)."""
    feedforward: np.ndarray | None = None
    """Per-axis feed-forward accelerations added to the PID outputs (roll, pitch, yaw
    rad/s^2, z m/s^2), shape=(4,); None when the controller has none."""


class Controller(Protocol):
    """What every controller provides (static PID, adaptive PID, learned checkpoints)."""

    name: str

    def reset(self) -> None:
        """Forget all internal state (integrators, histories) before an episode."""

    def act(self, observation: Mapping[str, np.ndarray]) -> ControlOutput:
        """Rotor thrusts for one control step from a task observation."""
