"""Static PID gains by pole placement, and the committed cascade design.

Every loop of the cascade closes around a double integrator once the plant's scale is
divided out (the cascade commands accelerations: roll/pitch/yaw angular accelerations,
vertical and horizontal linear accelerations, and converts them to the wrench with the
model's m and J: T = m (g + a_z) / cos(phi) cos(theta), tau = J alpha). The gains are
therefore the same numbers for every vehicle, and the wrench they ask for scales with
its m and J: a 27 g vehicle and a 1.3 kg one each get the dynamics the design places.

A PID with derivative on measurement on y'' = u places the closed-loop poles at the
roots of

    s^3 + Kd s^2 + Kp s + Ki = (s + alpha w)(s^2 + 2 zeta w s + w^2)

so  Kd = (2 zeta + alpha) w,  Kp = (1 + 2 zeta alpha) w^2,  Ki = alpha w^3.

The 2-DOF form (`integral_mode="back_calculation"`) puts P and I on the weighted error
e_w = b r + (1 - b) LP(r) - y, LP a first-order low-pass of time constant Kp / Ki: the
prefilter's pole cancels the PI zero, and b = 1 / (1 + 2 zeta alpha) cancels the slow
integral pole, so a step in r reaches y through w^2 / (s^2 + 2 zeta w s + w^2) alone
(0.15 % overshoot at zeta 0.9) while the integral still removes any constant load.

A loop is therefore designed by its bandwidth w (rad/s), damping zeta and integral
ratio alpha; the numbers are model-independent and the gains have units of 1/s^2
(Kp), 1/s^3 (Ki) and 1/s (Kd). The committed design (`mjpid/configs/static_pid.json`)
came from the grid search in `train/tune_static_pid.py`, run on the Eq. 1 backend; the
file records how.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from mjpid.control.limits import TILT_LIMITS
from mjpid.errors import ConfigError
from mjpid.files import read_json_file
from mjpid.paths import PACKAGE_DIR

STATIC_PID_CONFIG = PACKAGE_DIR / "configs" / "static_pid.json"
#: The static PID before the 2-DOF redesign (integral separation band), kept as "pid_band".
BAND_PID_CONFIG = PACKAGE_DIR / "configs" / "static_pid_band.json"
INTEGRAL_MODES = ("band", "back_calculation")


@dataclasses.dataclass(frozen=True)
class LoopDesign:
    """Pole-placement design of one PID loop around a unit double integrator."""

    bandwidth: float
    """Natural frequency w of the dominant pole pair, rad/s."""
    damping: float = 0.9
    """Damping ratio zeta of the dominant pair."""
    integral_ratio: float = 0.25
    """alpha: the integral pole sits at -alpha w."""
    integral_limit: float = 1.0
    """Anti-windup clamp on the error integral |e_i|, (error unit) s."""
    integral_band: float = float("inf")
    """Integral separation: the integral accumulates only while |e_p| is below this
    (error unit). Keeps large setpoint steps from winding it up; the integral's zero
    would otherwise add ~20% overshoot to every step, whatever the bandwidth."""

    def gains(self) -> np.ndarray:
        """(Kp, Ki, Kd) for the design, shape=(3,)."""
        w, z, a = self.bandwidth, self.damping, self.integral_ratio
        return np.array([(1.0 + 2.0 * z * a) * w**2, a * w**3, (2.0 * z + a) * w])

    def setpoint_weight(self) -> float:
        """b = 1 / (1 + 2 zeta alpha) of the 2-DOF form: cancels the integral pole."""
        return 1.0 / (1.0 + 2.0 * self.damping * self.integral_ratio)

    def prefilter_time(self) -> float:
        """Time constant Kp / Ki of the reference low-pass of the 2-DOF form, s (inf: none)."""
        kp, ki, _ = self.gains()
        return kp / ki if ki > 0 else float("inf")

    def tracking_time(self) -> float:
        """Back-calculation time constant Tt = 2 sqrt(Ti Td), Ti = Kp / Ki, Td = Kd / Kp, s."""
        kp, ki, kd = self.gains()
        return 2.0 * math.sqrt(kp / ki * kd / kp) if ki > 0 else float("inf")

    def closed_loop_poles(self) -> np.ndarray:
        """Roots of s^3 + Kd s^2 + Kp s + Ki (continuous time), shape=(3,)."""
        kp, ki, kd = self.gains()
        return np.roots([1.0, kd, kp, ki])


@dataclasses.dataclass(frozen=True)
class CascadeDesign:
    """The whole cascade: outer x/y position loop, altitude, attitude, limits."""

    xy: LoopDesign
    """Horizontal position loop: error m -> desired acceleration m/s^2."""
    z: LoopDesign
    """Altitude loop: error m -> vertical acceleration m/s^2 (u1 adds gravity, tilt)."""
    roll_pitch: LoopDesign
    """Roll and pitch loops: error rad -> angular acceleration rad/s^2."""
    yaw: LoopDesign
    """Yaw loop: error rad -> angular acceleration rad/s^2."""
    max_tilt_deg: float = 25.0
    """Limit on the desired roll and pitch from the outer loop, deg (as `tilt_limit` says)."""
    tilt_limit: str = "per_axis"
    """How max_tilt_deg applies (`mjpid.control.limits.TILT_LIMITS`): "per_axis", roll
    and pitch each limited to it (the paper's cascade: on a diagonal the thrust vector
    tilts up to 34.8 deg at 25 deg); "total", the thrust vector's angle from the
    vertical limited to it, as `se3` limits it (`pid_tilt`)."""
    max_vertical_accel: float = 6.0
    """Limit on the altitude loop's acceleration command, m/s^2."""
    min_tilt_cos: float = 0.5
    """Lower bound on cos(phi) cos(theta) in the tilt compensation of u1."""
    integral_mode: str = "band"
    """"band": integral separation (accumulates only while |e_p| < integral_band), clamped,
    frozen while the mixer saturates (the original design, `pid_band`).
    "back_calculation": 2-DOF PID (setpoint weighting with a reference prefilter on the
    x/y and z loops), integral always on with back-calculation anti-windup on the
    applied (post-limit) command, Tt = 2 sqrt(Ti Td); integral_band is ignored."""
    attitude_weighting: bool = True
    """back_calculation only: setpoint weighting on roll and pitch too (their setpoints
    jump with the waypoints); False: b = 1 there (a faster, tilt-overshooting response)."""
    source: str = ""
    """How the design was obtained (free text, kept with the numbers)."""

    def __post_init__(self):
        check_loops(self, "PID design")
        if self.integral_mode not in INTEGRAL_MODES:
            raise ConfigError(
                f"integral_mode must be one of {', '.join(INTEGRAL_MODES)}, got '{self.integral_mode}'"
            )
        if self.tilt_limit not in TILT_LIMITS:
            raise ConfigError(
                f"tilt_limit must be one of {', '.join(TILT_LIMITS)}, got '{self.tilt_limit}'"
            )

    @property
    def max_tilt(self) -> float:
        return math.radians(self.max_tilt_deg)

    def axis_loops(self) -> tuple[LoopDesign, ...]:
        """Designs of the four SISO loops (roll, pitch, yaw, z)."""
        return (self.roll_pitch, self.roll_pitch, self.yaw, self.z)

    def axis_gains(self) -> np.ndarray:
        """Static gains K^s of the four SISO loops (roll, pitch, yaw, z), shape=(4, 3)."""
        return np.stack([d.gains() for d in self.axis_loops()])

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> CascadeDesign:
        try:
            loops = {k: LoopDesign(**data[k]) for k in ("xy", "z", "roll_pitch", "yaw")}
            rest = {k: v for k, v in data.items() if k not in loops}
            return cls(**loops, **rest)
        except (KeyError, TypeError) as exc:
            raise ConfigError(f"malformed PID design: {exc}") from None

    @classmethod
    def load(cls, path: str | Path = STATIC_PID_CONFIG) -> CascadeDesign:
        return cls.from_dict(read_json_file(path, "PID design file"))


def check_loops(design, what: str) -> None:
    """`ConfigError` (one line) unless each of the design's loops (xy, z, roll_pitch, yaw:
    `LoopDesign`) has bandwidth and damping > 0 and integral_ratio >= 0, and its
    max_tilt_deg is in (0, 90) deg; `what` names the design in the message. Shared by
    every cascade designed by pole placement (`CascadeDesign`, `se3.GeometricDesign`)."""
    for name in ("xy", "z", "roll_pitch", "yaw"):
        loop = getattr(design, name)
        if not (loop.bandwidth > 0 and loop.damping > 0 and loop.integral_ratio >= 0):
            raise ConfigError(
                f"{what} '{name}': bandwidth and damping must be > 0, integral_ratio >= 0"
            )
    if not 0.0 < design.max_tilt_deg < 90.0:
        raise ConfigError(f"max_tilt_deg must be in (0, 90), got {design.max_tilt_deg}")
