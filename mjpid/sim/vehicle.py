"""Quadrotor parameters, read from a compiled MJCF model (the single source of truth).

Every physical number mjpid uses comes from the model file: mass and inertia from the
vehicle body's inertial, the arm length from the rotor sites, b and d from the
``<custom><numeric>`` entries ``thrust_coefficient`` and ``torque_coefficient``, the
yaw reaction from the actuator gear, the rotor limits from the actuator ctrlrange,
gravity and the step from ``<option>``. A model that lacks any of it is refused with a
`ModelError` naming what is missing.

Conventions a model must follow (see models/README.md): one free-floating body with
its centre of mass at the body origin and principal axes along the body axes; four
actuators with site transmission on sites of that body, declared in rotor order
1..4 at (+l, 0), (0, -l), (-l, 0), (0, +l) in body x-y ("+" layout, x forward, y left,
z up); each actuator's control is the rotor thrust b Omega^2 in newtons, with gear
(0, 0, 1, 0, 0, s_i d/b) where s = (-1, +1, -1, +1).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import mujoco
import numpy as np

from mjpid.errors import ModelError

#: Yaw reaction sign of rotors 1..4 (Eq. 2, corrected): -d, +d, -d, +d times Omega^2.
YAW_SIGNS = np.array([-1.0, 1.0, -1.0, 1.0])
#: Unit direction (body x, y) of rotors 1..4 in the "+" layout.
ROTOR_DIRECTIONS = np.array([[1.0, 0.0], [0.0, -1.0], [-1.0, 0.0], [0.0, 1.0]])

THRUST_COEFFICIENT_NAME = "thrust_coefficient"
TORQUE_COEFFICIENT_NAME = "torque_coefficient"

_REL_TOL = 1e-6


@dataclasses.dataclass(frozen=True, eq=False)
class QuadrotorParams:
    """Physical parameters of a "+" quadrotor. SI units; body frame x forward, y left, z up."""

    mass: float
    """Total vehicle mass m, kg."""
    inertia: np.ndarray
    """Principal moments of inertia (Jx, Jy, Jz) about the body axes, kg m^2, shape=(3,)."""
    arm_length: float
    """Distance l from the centre of mass to each rotor axis, m."""
    rotor_positions: np.ndarray
    """Rotor site positions in the body frame, m, shape=(4, 3), rotor order 1..4."""
    thrust_coefficient: float
    """b: rotor thrust = b Omega^2, N s^2."""
    torque_coefficient: float
    """d: rotor reaction torque magnitude = d Omega^2, N m s^2."""
    thrust_min: float
    """Lowest rotor thrust command (actuator ctrlrange), N."""
    thrust_max: float
    """Highest rotor thrust command (actuator ctrlrange), N."""
    gravity: float
    """Gravitational acceleration g (acting along world -z), m/s^2."""
    timestep: float
    """Physics step of the model, s."""
    integrator: str
    """MuJoCo integrator name (e.g. "RK4")."""
    ground_clearance: float
    """Height of the centre of mass above the lowest collision point when level, m."""

    @property
    def drag_ratio(self) -> float:
        """d / b, m: yaw reaction torque per newton of thrust."""
        return self.torque_coefficient / self.thrust_coefficient

    @property
    def omega_max(self) -> float:
        """Highest rotor speed sqrt(thrust_max / b), rad/s."""
        return float(np.sqrt(self.thrust_max / self.thrust_coefficient))

    @property
    def hover_thrust(self) -> float:
        """Per-rotor thrust that balances gravity, m g / 4, N."""
        return self.mass * self.gravity / 4.0

    @property
    def hover_omega(self) -> float:
        """Rotor speed at hover sqrt(m g / 4 b), rad/s."""
        return float(np.sqrt(self.hover_thrust / self.thrust_coefficient))

    @property
    def thrust_to_weight(self) -> float:
        """Largest total thrust over weight, 4 thrust_max / (m g)."""
        return 4.0 * self.thrust_max / (self.mass * self.gravity)


@dataclasses.dataclass(frozen=True)
class ModelLayout:
    """Where the quadrotor lives inside a compiled MjModel (indices, names)."""

    body_id: int
    body_name: str
    joint_name: str
    qpos_adr: int
    """Address of the free joint in qpos: position (3) then quaternion w, x, y, z (4)."""
    qvel_adr: int
    """Address of the free joint in qvel: world linear velocity (3), body angular velocity (3)."""
    actuator_ids: tuple[int, ...]
    """Actuator ids of rotors 1..4."""
    actuator_names: tuple[str, ...]
    site_names: tuple[str, ...]
    geom_ids: tuple[int, ...]
    """Collision geoms of the vehicle (those that can touch something)."""


def load_mjcf(path: str | Path) -> mujoco.MjModel:
    """Compile an MJCF file, turning every failure into a one-line `ModelError`."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"model file not found: {path}")
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:  # MuJoCo reports XML and compile errors as ValueError
        first = " ".join(str(exc).split())
        raise ModelError(f"cannot compile model {path}: {first}") from None


def load_model(path: str | Path) -> tuple[mujoco.MjModel, QuadrotorParams, ModelLayout]:
    """Compile an MJCF file and read the quadrotor's parameters and layout from it."""
    model = load_mjcf(path)
    params, layout = inspect_model(model, source=str(path))
    return model, params, layout


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(model, obj, i) or f"#{i}"


def _numeric(model: mujoco.MjModel, name: str, source: str) -> float:
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    if i < 0:
        raise ModelError(f'{source}: missing <custom><numeric name="{name}"> (needed for Eq. 2)')
    adr, size = model.numeric_adr[i], model.numeric_size[i]
    if size != 1:
        raise ModelError(f'{source}: <numeric name="{name}"> must hold one number, has {size}')
    value = float(model.numeric_data[adr])
    if not value > 0.0:
        raise ModelError(f'{source}: <numeric name="{name}"> must be positive, is {value}')
    return value


def _collision_clearance(model: mujoco.MjModel, geom_ids: list[int]) -> float:
    """Depth of the lowest collision-geom point below the body origin, level attitude, m."""
    lowest = 0.0
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    for g in geom_ids:
        center, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, model.geom_quat[g])
        corners = model.geom_pos[g] + (center + signs * half) @ rot.reshape(3, 3).T
        lowest = min(lowest, float(corners[:, 2].min()))
    return -lowest


def inspect_model(
    model: mujoco.MjModel, source: str = "model"
) -> tuple[QuadrotorParams, ModelLayout]:
    """Read `QuadrotorParams` and `ModelLayout` from a compiled model, or raise `ModelError`."""
    free = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    if len(free) != 1:
        raise ModelError(f"{source}: needs exactly one free joint (the vehicle), found {len(free)}")
    joint = free[0]
    body = int(model.jnt_bodyid[joint])
    body_name = _name(model, mujoco.mjtObj.mjOBJ_BODY, body)
    if model.body_subtreemass[body] != model.body_mass[body]:
        raise ModelError(f"{source}: body '{body_name}' must carry all the vehicle's mass itself")

    site_trn = mujoco.mjtTrn.mjTRN_SITE
    rotors = [
        a
        for a in range(model.nu)
        if model.actuator_trntype[a] == site_trn
        and model.site_bodyid[model.actuator_trnid[a, 0]] == body
    ]
    if len(rotors) != 4 or model.nu != 4:
        raise ModelError(
            f"{source}: needs exactly four thrust actuators on sites of body '{body_name}' "
            f"(and no others), found {len(rotors)} of {model.nu} actuators"
        )

    b = _numeric(model, THRUST_COEFFICIENT_NAME, source)
    d = _numeric(model, TORQUE_COEFFICIENT_NAME, source)

    if not np.allclose(model.body_ipos[body], 0.0, atol=1e-9) or not np.allclose(
        np.abs(model.body_iquat[body]), [1, 0, 0, 0], atol=1e-9
    ):
        raise ModelError(
            f"{source}: body '{body_name}' needs its centre of mass at the body origin and "
            'principal axes along the body axes (inertial pos="0 0 0", diaginertia)'
        )

    timestep = float(model.opt.timestep)
    if not (math.isfinite(timestep) and timestep > 0.0):
        raise ModelError(
            f"{source}: <option timestep> must be a finite positive number of seconds, is {timestep}"
        )

    g_vec = np.asarray(model.opt.gravity, dtype=float)
    if not (g_vec[0] == 0.0 and g_vec[1] == 0.0 and g_vec[2] < 0.0):
        raise ModelError(f"{source}: gravity must point along world -z, is {g_vec.tolist()}")

    positions = np.zeros((4, 3))
    names, sites = [], []
    lo, hi = [], []
    for k, a in enumerate(rotors):
        act_name = _name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
        site = int(model.actuator_trnid[a, 0])
        names.append(act_name)
        sites.append(_name(model, mujoco.mjtObj.mjOBJ_SITE, site))
        if not np.allclose(np.abs(model.site_quat[site]), [1, 0, 0, 0], atol=1e-9):
            raise ModelError(f"{source}: rotor site '{sites[-1]}' must be aligned with the body")
        positions[k] = model.site_pos[site]
        gear = model.actuator_gear[a]
        expected = np.array([0, 0, 1, 0, 0, YAW_SIGNS[k] * d / b])
        if not np.allclose(gear, expected, rtol=_REL_TOL, atol=1e-12):
            raise ModelError(
                f"{source}: actuator '{act_name}' (rotor {k + 1}) needs gear "
                f'"0 0 1 0 0 {expected[5]:+.10g}" (thrust along z, yaw reaction '
                f"{'+' if YAW_SIGNS[k] > 0 else '-'}d/b), has {gear.tolist()}"
            )
        if not model.actuator_ctrllimited[a]:
            raise ModelError(f"{source}: actuator '{act_name}' needs a ctrlrange (rotor limits)")
        if (
            model.actuator_gaintype[a] != mujoco.mjtGain.mjGAIN_FIXED
            or not np.isclose(model.actuator_gainprm[a, 0], 1.0)
            or model.actuator_biastype[a] != mujoco.mjtBias.mjBIAS_NONE
        ):
            raise ModelError(f"{source}: actuator '{act_name}' must be a plain force actuator")
        if model.actuator_dyntype[a] != mujoco.mjtDyn.mjDYN_NONE:
            raise ModelError(f"{source}: actuator '{act_name}' must have no activation dynamics")
        lo.append(float(model.actuator_ctrlrange[a, 0]))
        hi.append(float(model.actuator_ctrlrange[a, 1]))

    arm = float(np.linalg.norm(positions[0, :2]))
    for k in range(4):
        if not np.allclose(positions[k, :2], arm * ROTOR_DIRECTIONS[k], rtol=0, atol=1e-6 * arm):
            raise ModelError(
                f"{source}: rotor {k + 1} (site '{sites[k]}') must sit at "
                f'{(arm * ROTOR_DIRECTIONS[k]).tolist()} in body x-y ("+" layout, rotors '
                f"declared front, right, back, left), is at {positions[k, :2].tolist()}"
            )
    if len(set(lo)) != 1 or len(set(hi)) != 1 or lo[0] < 0.0 or hi[0] <= lo[0]:
        raise ModelError(
            f"{source}: all four rotors need the same ctrlrange [min>=0, max], got {lo}, {hi}"
        )

    collision = [
        g
        for g in range(model.ngeom)
        if model.geom_bodyid[g] == body and (model.geom_contype[g] or model.geom_conaffinity[g])
    ]
    integrator = mujoco.mjtIntegrator(model.opt.integrator).name.removeprefix("mjINT_")
    params = QuadrotorParams(
        mass=float(model.body_mass[body]),
        inertia=np.array(model.body_inertia[body], dtype=float),
        arm_length=arm,
        rotor_positions=positions,
        thrust_coefficient=b,
        torque_coefficient=d,
        thrust_min=lo[0],
        thrust_max=hi[0],
        gravity=float(-g_vec[2]),
        timestep=timestep,
        integrator=integrator,
        ground_clearance=_collision_clearance(model, collision),
    )
    layout = ModelLayout(
        body_id=body,
        body_name=body_name,
        joint_name=_name(model, mujoco.mjtObj.mjOBJ_JOINT, joint),
        qpos_adr=int(model.jnt_qposadr[joint]),
        qvel_adr=int(model.jnt_dofadr[joint]),
        actuator_ids=tuple(int(a) for a in rotors),
        actuator_names=tuple(names),
        site_names=tuple(sites),
        geom_ids=tuple(collision),
    )
    return params, layout
