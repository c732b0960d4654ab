"""Geometric tracking control on SE(3) (Lee, Leok & McClamroch, CDC 2010), controller `se3`.

With e_x = x - x_d, e_v = v - v_d (world frame, z up) and e_i the integral of e_x, the
desired force is

    F_d = m (-Kx e_x - Ki e_i - Kv e_v + a_d + g e3)                     (N, world)

(gains per unit mass, so every vehicle gets the same poles from its own m), limited as
the PID cascade limits its outer loop: the vertical part of the acceleration to
+-max_vertical_accel (and g + a_z to at least `limits.MIN_LIFT` g, so b3d never points down),
the angle of F_d from the vertical to max_tilt_deg (the horizontal part scaled down,
its direction kept). Then

    b3d = F_d / |F_d|,  b1c = (cos psi_d, sin psi_d, 0),
    b2d = b3d x b1c / |b3d x b1c|,  R_d = [b2d x b3d, b2d, b3d]
    f   = max(F_d . R e3, MIN_COLLECTIVE m g)                            (N)
    e_R = vee(R_d^T R - R^T R_d) / 2,   e_W = W - R^T R_d W_d
    M   = J (-KR e_R - KI e_IR - KW e_W) + W x J W                       (N m, body)

with W the measured body rates. W_d = 0 and its derivative 0 (the desired attitude's
rate is not fed forward: the references are slow next to the attitude loop, and the
W_d term needs the reference's jerk). The attitude gains are per unit inertia (rad/s^2
per rad), so (KR, KW) = (w^2, 2 zeta w) places the attitude poles where the roll/pitch
design says on any J. The wrench goes through the vehicle's mixer (B from the model,
`mjpid.sim.mixer`), with the cascade's attitude-first thrust cap, so it flies any accepted
multirotor.

e_IR, the integral of e_R, is the attitude integral of Lee's later geometric PID
(Goodarzi, Lee & Lee 2013): without it a constant torque (a weak rotor, an offset
centre of mass) leaves a standing attitude error KR^-1 J^-1 tau and so a drift the
position loop has to chase. It accumulates under the same conditional rule as the
position integral below, inside the attitude loops' `integral_band` (a tilt transient
does not wind it up), and is clamped to their `integral_limit`.

Integral action on position: e_i accumulates e_x only while nothing limited the previous
step's command (tilt limit, vertical clamp, mixer: conditional integration) and only
while |e_x| is inside the position loop's `integral_band` per axis (integral separation,
as `pid_band`: a 2 m waypoint jump does not wind it up), clamped to `integral_limit`.

e_R has magnitude sin(angle) about its axis, so the attitude loop is almost globally
attractive: it rights the vehicle from any attitude error short of 180 deg (tested from
160 deg of roll).

Gains by pole placement (`mjpid.control.gains.LoopDesign`, the same closed-loop poles
as the PID loops on a unit double integrator); the committed numbers are in
`mjpid/configs/se3.json`, found by `train/tune_baselines.py`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from mjpid.control.base import ControlOutput
from mjpid.control.gains import LoopDesign, check_loops
from mjpid.control.limits import attitude_first, limit_acceleration
from mjpid.errors import ConfigError
from mjpid.files import read_json_file
from mjpid.paths import PACKAGE_DIR
from mjpid.sim.mixer import Mixer
from mjpid.sim.state import quat_to_euler
from mjpid.sim.vehicle import QuadrotorParams

SE3_CONFIG = PACKAGE_DIR / "configs" / "se3.json"
#: Least collective thrust, as a fraction of the weight m g. Lee's f = F_d . R e3 is
#: negative past 90 deg of attitude error; at f = 0 the rotors (thrust >= 0) have no
#: room for a torque, so a vehicle on its back could never right itself. 0.3 m g leaves
#: the reference vehicle about 29 rad/s^2 of roll (binds only past ~72 deg of error).
MIN_COLLECTIVE = 0.3


@dataclasses.dataclass(frozen=True)
class GeometricDesign:
    """Gains and limits of the geometric controllers (`se3`, and the loops of `indi`
    and `se3_l1`). Loops are pole-placement designs on a unit double integrator."""

    xy: LoopDesign
    """Horizontal position loop (Kx, Ki, Kv on x, y), 1/s^2, 1/s^3, 1/s."""
    z: LoopDesign
    """Vertical position loop (Kx, Ki, Kv on z)."""
    roll_pitch: LoopDesign
    """Attitude loop on the roll and pitch components of e_R: (KR, KI, KW) from the
    pole placement (integral_ratio 0: PD, KR = w^2, KW = 2 zeta w)."""
    yaw: LoopDesign
    """Attitude loop on the yaw component of e_R (as roll_pitch)."""
    max_tilt_deg: float = 25.0
    """Largest angle of the desired thrust direction from the vertical, deg (the PID's)."""
    max_vertical_accel: float = 10.0
    """Limit on the vertical part of the acceleration command, m/s^2 (the PID's)."""
    source: str = ""
    """How the design was obtained (free text, kept with the numbers)."""

    def __post_init__(self):
        check_loops(self, "design")
        if not self.max_vertical_accel > 0:
            raise ConfigError(f"max_vertical_accel must be > 0, got {self.max_vertical_accel}")

    @property
    def max_tilt(self) -> float:
        return math.radians(self.max_tilt_deg)

    def position_gains(self) -> np.ndarray:
        """(Kx, Ki, Kv) of x, y, z, shape=(3, 3)."""
        xy, z = self.xy.gains(), self.z.gains()
        return np.stack([xy, xy, z])

    def attitude_gains(self) -> np.ndarray:
        """(KR, KI, KW) of the roll, pitch, yaw components, rad/s^2 per rad, per rad s
        and per rad/s, shape=(3, 3)."""
        return np.stack([d.gains() for d in (self.roll_pitch, self.roll_pitch, self.yaw)])

    def attitude_integral_limits(self) -> np.ndarray:
        """Clamp on |e_IR| per component, rad s, shape=(3,)."""
        return np.array([d.integral_limit for d in (self.roll_pitch, self.roll_pitch, self.yaw)])

    def to_dict(self) -> dict:
        data = dataclasses.asdict(self)
        return data

    @classmethod
    def from_dict(cls, data: dict) -> GeometricDesign:
        try:
            loops = {k: LoopDesign(**data[k]) for k in ("xy", "z", "roll_pitch", "yaw")}
            rest = {k: v for k, v in data.items() if k not in loops}
            return cls(**loops, **rest)
        except (KeyError, TypeError) as exc:
            raise ConfigError(f"malformed geometric controller design: {exc}") from None


def load_config(path: str | Path, what: str) -> dict:
    """A controller's JSON config as a dict (`ConfigError` when unreadable)."""
    data = read_json_file(path, what)
    if not isinstance(data, dict):
        raise ConfigError(f"{what} {path} must hold a JSON object")
    return data


# ------------------------------------------------------------------------------------
# SO(3) helpers (rotation matrices body -> world, ZYX Euler angles as in mjpid.sim.state)
def rotation_from_euler(euler) -> np.ndarray:
    """R = Rz(psi) Ry(theta) Rx(phi), body -> world, shape=(3, 3), from (phi, theta, psi) rad."""
    phi, theta, psi = (float(v) for v in euler)
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array(
        [
            [cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
            [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
            [-st, ct * sf, ct * cf],
        ]
    )


def vee(skew: np.ndarray) -> np.ndarray:
    """The vector w of a skew-symmetric matrix hat(w), shape=(3,)."""
    return np.array([skew[2, 1], skew[0, 2], skew[1, 0]])


def attitude_error(rotation: np.ndarray, desired: np.ndarray) -> np.ndarray:
    """Lee's e_R = vee(R_d^T R - R^T R_d) / 2, body frame, shape=(3,): |e_R| = sin(angle)
    of the rotation R_d^T R about its axis."""
    m = desired.T @ rotation
    return 0.5 * vee(m - m.T)


def desired_rotation(force: np.ndarray, yaw: float) -> np.ndarray:
    """R_d = [b1d, b2d, b3d] with b3d along `force` (world) and b1d in the plane of b3d and
    the heading (cos yaw, sin yaw, 0), shape=(3, 3)."""
    b3 = force / np.linalg.norm(force)
    b1c = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    b2 = np.cross(b3, b1c)
    b2 /= np.linalg.norm(b2)
    return np.column_stack([np.cross(b2, b3), b2, b3])


def inertia_parts(params: QuadrotorParams) -> tuple[np.ndarray, np.ndarray]:
    """(J, J^-1) of the vehicle, body axes, kg m^2, shape=(3, 3) each."""
    tensor = np.array(params.inertia_tensor, dtype=float)
    return tensor, np.linalg.inv(tensor)


def control_output(
    thrusts: np.ndarray,
    inputs: np.ndarray,
    saturated: bool,
    desired: np.ndarray,
    obs: Mapping[str, np.ndarray],
    e_x: np.ndarray,
    e_i: np.ndarray,
    e_v: np.ndarray,
    e_r: np.ndarray,
    e_w: np.ndarray,
    commands: np.ndarray,
    position_gains: np.ndarray,
    attitude_gains: np.ndarray,
    feedforward: np.ndarray | None = None,
    e_ir: np.ndarray | None = None,
) -> ControlOutput:
    """A `ControlOutput` of a geometric controller in the per-axis layout of `AXES`:
    roll, pitch, yaw carry (-e_R, -e_IR, -e_W) and (KR, KI, KW); z carries (-e_x, -e_i, -e_v)
    and (Kx, Ki, Kv) of z (errors as reference minus measurement, like the PID's)."""
    euler = obs["euler"]
    references = np.empty(4)
    references[:3] = quat_to_euler(_matrix_to_quat(desired))
    references[3] = obs["reference_position"][2]
    measurements = np.array([euler[0], euler[1], euler[2], obs["position"][2]])
    errors = np.zeros((4, 3))
    errors[:3, 0], errors[:3, 2] = -e_r, -e_w
    if e_ir is not None:
        errors[:3, 1] = -e_ir
    errors[3] = (-e_x[2], -e_i[2], -e_v[2])
    gains = np.zeros((4, 3))
    gains[:3] = attitude_gains
    gains[3] = position_gains[2]
    return ControlOutput(
        thrusts=thrusts,
        inputs=inputs,
        saturated=saturated,
        references=references,
        measurements=measurements,
        errors=errors,
        commands=commands,
        gains=gains,
        feedforward=feedforward,
    )


def _matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s)
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = ((r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s)
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = ((r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = ((r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s)
    return np.array(q)


# ------------------------------------------------------------------------------------
class SE3Controller:
    """Lee's geometric tracking controller with position integral action (module doc)."""

    name = "se3"

    def __init__(
        self,
        params: QuadrotorParams,
        design: GeometricDesign | None = None,
        dt: float = 0.01,
        *,
        label: str = "se3",
    ):
        """Args:
        params: the vehicle (mass, inertia tensor; its mixer: allocation B, rotor limits).
        design: gains and limits; default the committed `mjpid/configs/se3.json`.
        dt: control period, s.
        label: name shown in reports.
        """
        self.params = params
        self.design = design or GeometricDesign.from_dict(load_config(SE3_CONFIG, "se3 design"))
        self.dt = dt
        self.label = label
        self.mixer = Mixer(params)
        self.inertia, self.inertia_inv = inertia_parts(params)
        self.position_gains = self.design.position_gains()
        self.attitude_gains = self.design.attitude_gains()
        self._band = np.array([self.design.xy.integral_band] * 2 + [self.design.z.integral_band])
        self._limit = np.array([self.design.xy.integral_limit] * 2 + [self.design.z.integral_limit])
        self._attitude_limit = self.design.attitude_integral_limits()
        loops = (self.design.roll_pitch, self.design.roll_pitch, self.design.yaw)
        self._attitude_band = np.array([d.integral_band for d in loops])
        self.reset()

    def reset(self) -> None:
        self.integral = np.zeros(3)
        """e_i: the integral of e_x = x - x_d, m s, world frame, shape=(3,)."""
        self.attitude_integral = np.zeros(3)
        """e_IR: the integral of e_R, rad s, body frame, shape=(3,)."""
        self._limited = False  # whether the last step's command was limited

    def acceleration_command(self, obs: Mapping[str, np.ndarray]) -> tuple:
        """The position loop: (acc (3,) m/s^2 world, e_x, e_i, e_v), integrator stepped."""
        e_x = obs["position"] - obs["reference_position"]
        e_v = obs["velocity"] - obs["reference_velocity"]
        if not self._limited:
            inside = np.abs(e_x) < self._band
            stepped = self.integral + inside * e_x * self.dt
            self.integral = np.clip(stepped, -self._limit, self._limit)
        k = self.position_gains
        acc = -k[:, 0] * e_x - k[:, 1] * self.integral - k[:, 2] * e_v
        acc = acc + reference_acceleration(obs)
        return acc, e_x, self.integral.copy(), e_v

    def attitude(self, obs: Mapping[str, np.ndarray], specific_thrust: np.ndarray) -> tuple:
        """(R, R_d, e_R, e_W, alpha_d) for a desired specific thrust vector (world, m/s^2):
        alpha_d = -KR e_R - KI e_IR - KW e_W, rad/s^2, body frame (e_IR stepped)."""
        rotation = rotation_from_euler(obs["euler"])
        desired = desired_rotation(specific_thrust, float(obs["reference_yaw"][0]))
        e_r = attitude_error(rotation, desired)
        e_w = np.asarray(obs["body_rates"], dtype=float)  # W_d = 0 (module doc)
        if not self._limited:
            inside = np.abs(e_r) < self._attitude_band
            stepped = self.attitude_integral + inside * e_r * self.dt
            self.attitude_integral = np.clip(stepped, -self._attitude_limit, self._attitude_limit)
        k = self.attitude_gains
        alpha = -k[:, 0] * e_r - k[:, 1] * self.attitude_integral - k[:, 2] * e_w
        return rotation, desired, e_r, e_w, alpha

    def collective(self, specific_thrust: np.ndarray, rotation: np.ndarray) -> float:
        """f = m s . R e3, N, at least MIN_COLLECTIVE m g."""
        p = self.params
        f = p.mass * float(specific_thrust @ rotation[:, 2])
        return max(f, MIN_COLLECTIVE * p.mass * p.gravity)

    def mix(self, wrench: np.ndarray) -> tuple[np.ndarray, bool]:
        """Rotor thrusts for a wrench (f N, M N m), with the attitude-first thrust cap."""
        wrench = wrench.copy()
        wrench[0] = attitude_first(wrench[0], wrench[1], wrench[2], self.mixer)
        mixed = self.mixer.mix(wrench[None])
        return mixed.thrusts[0], bool(mixed.saturated[0])

    def baseline(self, obs: Mapping[str, np.ndarray]) -> tuple:
        """The SE(3) law before mixing: (wrench (4,), the pieces for `control_output`)."""
        p, d = self.params, self.design
        acc, e_x, e_i, e_v = self.acceleration_command(obs)
        s, limited = limit_acceleration(acc, p.gravity, d.max_tilt, d.max_vertical_accel)
        rotation, desired, e_r, e_w, alpha = self.attitude(obs, s)
        rates = np.asarray(obs["body_rates"], dtype=float)
        wrench = np.empty(4)
        wrench[0] = self.collective(s, rotation)
        wrench[1:] = self.inertia @ alpha + np.cross(rates, self.inertia @ rates)
        commands = np.array([alpha[0], alpha[1], alpha[2], s[2] - p.gravity])
        return wrench, limited, (desired, e_x, e_i, e_v, e_r, e_w, commands)

    def act(self, obs: Mapping[str, np.ndarray]) -> ControlOutput:
        wrench, limited, parts = self.baseline(obs)
        thrusts, saturated = self.mix(wrench)
        self._limited = limited or saturated
        return control_output(
            thrusts,
            wrench,
            saturated,
            parts[0],
            obs,
            *parts[1:],
            position_gains=self.position_gains,
            attitude_gains=self.attitude_gains,
            e_ir=self.attitude_integral,
        )


def reference_acceleration(obs: Mapping[str, np.ndarray]) -> np.ndarray:
    """The reference's acceleration a_d, m/s^2, world, shape=(3,): the observation's
    `reference_acceleration` when the task gives one, else 0 (the tasks give position and
    velocity only: a_d is left to the loop, as for the PID)."""
    a = obs.get("reference_acceleration")
    return np.zeros(3) if a is None else np.asarray(a, dtype=float)
