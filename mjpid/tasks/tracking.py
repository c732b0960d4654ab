"""The tracking task's logic, once, over E environments: reference, observation, reward,
termination.

The dm_control `TrackingTask` (`mjpid.tasks.quadrotor`) calls these functions with E = 1,
`BatchedTrackingEnv` (`mjpid.tasks.batched`) with its E: one implementation, so the two
cannot drift. Arrays carry a leading batch axis (position, m, shape=(E, 3)); world frame,
ZYX Euler angles, SI units. Every operation is elementwise along the batch, so vehicle i
of a batch gets the numbers it gets alone.

E = 1 is the batch shape (E,) = (1,) or, for the single task, no batch axis at all
(position shape=(3,), yaw and tilt scalars): the same operations on the same numbers,
without the 20-odd reshapes a (1, k) call would cost the single environment every
step (numpy's per-call overhead, not the arithmetic, is what a step of one pays for).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from mjpid.sim.state import wrap_angle
from mjpid.tasks.references import Reference

#: Distance from the reference inside which the tracking reward is 1, m.
REWARD_BOUND = 0.05
_GAUSSIAN_SCALE = math.sqrt(-2.0 * math.log(0.1))

#: Why an episode ends, in precedence order (`termination_reasons`).
TERMINATIONS = ("non_finite", "crash", "attitude_limit")

#: The measured entries of the observation, in `observation`'s order.
MEASURED = ("position", "velocity", "euler", "euler_rates", "body_rates")


def reference_at(reference: Reference, times: np.ndarray | float) -> tuple[np.ndarray, ...]:
    """The reference at each environment's time (s, shape=(E,)): position (m, shape=(E, 3)),
    velocity (m/s, shape=(E, 3)) and yaw (rad, shape=(E,)); at one time (a float), its
    position (3,), velocity (3,) and yaw (a 0-d array). Environments at one time (the
    usual lockstep) share one evaluation."""
    if np.ndim(times) == 0:
        t = float(times)
        return reference.position(t), reference.velocity(t), np.array(reference.yaw(t))
    e = len(times)
    first = float(times[0])
    if (times == first).all():
        pos, vel = reference.position(first), reference.velocity(first)
        return (
            np.repeat(pos[None], e, axis=0),
            np.repeat(vel[None], e, axis=0),
            np.full(e, reference.yaw(first)),
        )
    pos, vel, yaw = np.empty((e, 3)), np.empty((e, 3)), np.empty(e)
    for time in np.unique(times):
        rows = times == time
        pos[rows] = reference.position(float(time))
        vel[rows] = reference.velocity(float(time))
        yaw[rows] = reference.yaw(float(time))
    return pos, vel, yaw


def observation(
    measured: Sequence[np.ndarray],
    reference: Sequence[np.ndarray],
    truth: Sequence[np.ndarray],
) -> dict[str, np.ndarray]:
    """The task's observation: named arrays, shape=(E, k).

    measured: what the controller sees (the scenario's sensors applied): position (m),
      velocity (m/s), Euler angles (rad), Euler-angle rates and body rates (rad/s), each
      shape=(E, 3), in `MEASURED`'s order.
    reference: `reference_at`'s position, velocity (E, 3) and yaw (E,).
    truth: the true position, velocity and Euler angles (E, 3) (`true_*`, for metrics).

    Keys: the measured five; reference_position, reference_velocity, reference_yaw
    (E, 1); position_error = reference - measured position; yaw_error (E, 1), wrapped to
    [-pi, pi); true_position, true_velocity, true_euler.
    """
    pos, vel, euler, euler_rates, body_rates = measured
    ref_pos, ref_vel, ref_yaw = reference
    return {
        "position": pos,
        "velocity": vel,
        "euler": euler,
        "euler_rates": euler_rates,
        "body_rates": body_rates,
        "reference_position": ref_pos,
        "reference_velocity": ref_vel,
        "reference_yaw": ref_yaw[..., None],
        "position_error": ref_pos - pos,
        "yaw_error": wrap_angle(ref_yaw - euler[..., 2])[..., None],
        "true_position": truth[0],
        "true_velocity": truth[1],
        "true_euler": truth[2],
    }


def tracking_tolerance(distance: np.ndarray, margin: float) -> np.ndarray:
    """dm_control's `rewards.tolerance(distance, bounds=(0, REWARD_BOUND), margin,
    sigmoid="gaussian")`, shape=(E,): 1 inside the bound, 0.1 at `margin` m beyond it.

    Written out because it runs every control step (the library call costs 6 us).
    """
    # Inside the bound x = 0 and exp(-0) = 1 exactly: no second branch to evaluate.
    x = np.maximum(distance - REWARD_BOUND, 0.0) / margin * _GAUSSIAN_SCALE
    return np.exp(-0.5 * x * x)


def tracking_reward(
    reference_position: np.ndarray, position: np.ndarray, tilt: np.ndarray, margin: float
) -> np.ndarray:
    """Reward in [0, 1], shape=(E,): close to the reference (`tracking_tolerance` of the
    true position's distance, m) times upright ((1 + cos tilt) / 2, tilt rad, shape=(E,))."""
    dx, dy, dz = (reference_position - position).T  # (E, 3) or (3,): rows x, y, z
    distance = np.sqrt(dx * dx + dy * dy + dz * dz)
    return tracking_tolerance(distance, margin) * ((1.0 + np.cos(tilt)) / 2.0)


def termination_reasons(
    finite: Sequence[bool], contact: Sequence[bool], tilt: np.ndarray, max_tilt: float
) -> list[str | None]:
    """Why each episode ends now (len E), in `TERMINATIONS`' precedence: "non_finite"
    (the state is not finite or the backend diverged), "crash" (ground contact),
    "attitude_limit" (tilt, rad, shape=(E,), beyond max_tilt, rad); None: it goes on."""
    return [
        "non_finite" if not f else "crash" if c else "attitude_limit" if t > max_tilt else None
        for f, c, t in zip(finite, contact, tilt, strict=True)
    ]


def finite_actions(action: np.ndarray) -> np.ndarray:
    """Whether each environment's action (rotor thrusts, N, shape=(E, n_rotors)) is
    finite, shape=(E,) (or a bool for one action, shape=(n_rotors,)): a controller that emits NaN ends its episode ("non_finite") and
    its rotors get nothing."""
    return np.isfinite(action).all(axis=-1)


__all__ = [
    "MEASURED",
    "REWARD_BOUND",
    "TERMINATIONS",
    "finite_actions",
    "observation",
    "reference_at",
    "termination_reasons",
    "tracking_reward",
    "tracking_tolerance",
]
