"""Multirotor parameters, read from a compiled MJCF model (the single source of truth).

Every physical number mjpid uses comes from the model file: the vehicle is the subtree
of the model's one free joint, its mass, centre of mass and full inertia tensor about
that centre come from the bodies' inertials, and each actuator's body-frame wrench per
unit control (site frame, gear, gain; the gear's last component carries the rotor's yaw
reaction) gives one column of the allocation matrix B (4 x N: thrust, tau_x, tau_y,
tau_z). The rotor limits are the actuator ctrlranges; gravity, step and integrator come
from ``<option>``. Optionally the ``<custom><numeric>`` entries ``thrust_coefficient``
(b) and ``torque_coefficient`` (d) give rotor speeds (thrust = b Omega^2) and Eq. 2.
A model that cannot be flown is refused with a one-line `ModelError` saying why.

What a model must hold (see models/README.md): one free joint whose subtree is rigid
(no other joints) and carries every actuator; N >= 4 plain force actuators (fixed gain,
no bias, no activation dynamics, a ctrlrange) with site transmission on sites of that
subtree, each pushing along the vehicle's body +z axis; a B of rank 4 (all four wrench
components reachable). Frames: body x forward, y left, z up; world z up. The scene the
vehicle flies in (a vehicle alone attached into the arena) is `mjpid.sim.scene`'s.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import mujoco
import numpy as np

from mjpid.errors import ModelError

#: Yaw reaction sign of rotors 1..4 of the reference "+" vehicle (Eq. 2, corrected).
YAW_SIGNS = np.array([-1.0, 1.0, -1.0, 1.0])

THRUST_COEFFICIENT_NAME = "thrust_coefficient"
TORQUE_COEFFICIENT_NAME = "torque_coefficient"

_REL_TOL = 1e-6
#: A thrust direction more than this far (rad) from body +z is "not along the common axis".
_AXIS_TOL = 1e-9


@dataclasses.dataclass(frozen=True, eq=False)
class QuadrotorParams:
    """Physical parameters of a multirotor with N rotors. SI units; body frame x forward,
    y left, z up (the free joint's frame: positions are of the body origin)."""

    mass: float
    """Total vehicle mass m (the free joint's subtree), kg."""
    inertia_tensor: np.ndarray
    """Full inertia tensor J about the centre of mass, body axes, kg m^2, shape=(3, 3)."""
    com: np.ndarray
    """Centre of mass in the body frame, m, shape=(3,)."""
    allocation: np.ndarray
    """B: body wrench (thrust N along body z, tau_x, tau_y, tau_z N m about the centre of
    mass) per unit control of each actuator, shape=(4, N)."""
    rotor_positions: np.ndarray
    """Rotor (actuator site) positions in the body frame, m, shape=(N, 3), actuator order."""
    thrust_coefficient: float | None
    """b: rotor thrust = b Omega^2, N s^2; None when the model does not give it."""
    torque_coefficient: float | None
    """d: rotor reaction torque magnitude = d Omega^2, N m s^2; None when not given."""
    thrust_min: np.ndarray
    """Lowest command of each actuator (ctrlrange), N, shape=(N,)."""
    thrust_max: np.ndarray
    """Highest command of each actuator (ctrlrange), N, shape=(N,)."""
    gravity: float
    """Gravitational acceleration g (acting along world -z), m/s^2."""
    timestep: float
    """Physics step of the model, s."""
    integrator: str
    """MuJoCo integrator name ("RK4" or "EULER"; the analytic models mirror it)."""
    ground_clearance: float
    """Height of the body origin above the lowest collision point when level, m."""

    @property
    def n_rotors(self) -> int:
        """Number of actuators N."""
        return self.allocation.shape[1]

    @property
    def inertia(self) -> np.ndarray:
        """Diagonal (Jxx, Jyy, Jzz) of the inertia tensor, kg m^2, shape=(3,) (the principal
        moments when the principal axes are the body axes)."""
        return np.diag(self.inertia_tensor).copy()

    @property
    def arm_length(self) -> float:
        """Mean distance of the rotors from the centre of mass in body x-y, m (descriptive:
        nothing in the control or dynamics reads it; B carries the geometry)."""
        return float(np.mean(np.linalg.norm(self.rotor_positions[:, :2] - self.com[:2], axis=1)))

    @property
    def has_rotor_speeds(self) -> bool:
        """Whether b and d are known (rotor speeds and Eq. 2 can be reported)."""
        return self.thrust_coefficient is not None

    @property
    def drag_ratio(self) -> float | None:
        """d / b, m: yaw reaction torque per newton of thrust (None without b, d)."""
        if not self.has_rotor_speeds:
            return None
        return self.torque_coefficient / self.thrust_coefficient

    @property
    def hover_thrust(self) -> np.ndarray:
        """Actuator commands that balance gravity with no torque, B^+ (m g, 0, 0, 0), N,
        shape=(N,) (m g / 4 each on the reference vehicle)."""
        return allocation_inverse(self.allocation)[:, 0] * (self.mass * self.gravity)

    @property
    def thrust_to_weight(self) -> float:
        """Largest total thrust (every actuator at its maximum) over the weight."""
        return float(self.allocation[0] @ self.thrust_max / (self.mass * self.gravity))

    def with_mass_properties(
        self, mass: float, inertia_tensor: np.ndarray, com: np.ndarray
    ) -> QuadrotorParams:
        """These parameters with another mass, inertia tensor (about the new centre of mass,
        body axes) and centre of mass (body frame), m; B's torques move to the new centre:
        tau' = tau + (c - c') x (0, 0, T)."""
        com = np.asarray(com, dtype=float)
        shift = self.com - com
        allocation = self.allocation.copy()
        thrust = allocation[0]
        allocation[1] = allocation[1] + shift[1] * thrust
        allocation[2] = allocation[2] - shift[0] * thrust
        return dataclasses.replace(
            self,
            mass=float(mass),
            inertia_tensor=np.array(inertia_tensor, dtype=float),
            com=com.copy(),
            allocation=allocation,
        )

    def rotor_speeds(self, thrusts: np.ndarray) -> np.ndarray:
        """Rotor speeds sqrt(f / b), rad/s, for thrusts f, N (needs b)."""
        if not self.has_rotor_speeds:
            raise ModelError("rotor speeds are unknown: the model gives no thrust_coefficient")
        return np.sqrt(np.maximum(np.asarray(thrusts, dtype=float), 0.0) / self.thrust_coefficient)

    @property
    def omega_max(self) -> float | None:
        """Highest rotor speed sqrt(max thrust_max / b), rad/s (None without b)."""
        return float(self.rotor_speeds(self.thrust_max).max()) if self.has_rotor_speeds else None

    @property
    def hover_omega(self) -> float | None:
        """Largest rotor speed at hover, rad/s (None without b)."""
        return float(self.rotor_speeds(self.hover_thrust).max()) if self.has_rotor_speeds else None


def allocation_inverse(allocation: np.ndarray) -> np.ndarray:
    """B^+ (B^-1 for four actuators), shape=(N, 4): f = B^+ u realises the wrench u.

    Inverted with each row scaled to unit size (B = D Bn, B^+ = Bn^+ D^-1): the reference
    vehicle's Bn holds only 0 and +-1, so its inverse comes out exact (0.25, +-0.5), with
    no 1e-16 residues where zeros belong.
    """
    scale = np.abs(allocation).max(axis=1)
    normalized = allocation / scale[:, None]
    n = allocation.shape[1]
    inv = np.linalg.inv(normalized) if n == 4 else np.linalg.pinv(normalized)
    return inv / scale[None, :]


@dataclasses.dataclass(frozen=True)
class ModelLayout:
    """Where the vehicle lives inside a compiled MjModel (indices, names)."""

    body_id: int
    body_name: str
    joint_name: str
    qpos_adr: int
    """Address of the free joint in qpos: position (3) then quaternion w, x, y, z (4)."""
    qvel_adr: int
    """Address of the free joint in qvel: world linear velocity (3), body angular velocity (3)."""
    actuator_ids: tuple[int, ...]
    """Actuator ids of rotors 1..N."""
    actuator_names: tuple[str, ...]
    site_names: tuple[str, ...]
    geom_ids: tuple[int, ...]
    """Collision geoms of the vehicle (those that can touch something)."""
    body_ids: tuple[int, ...] = ()
    """Every body of the vehicle (the free joint's subtree)."""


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
    """Compile an MJCF file and read the vehicle's parameters and layout from it."""
    model = load_mjcf(path)
    params, layout = inspect_model(model, source=str(path))
    return model, params, layout


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(model, obj, i) or f"#{i}"


def _numeric(model: mujoco.MjModel, name: str, source: str) -> float | None:
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    if i < 0:
        return None
    adr, size = model.numeric_adr[i], model.numeric_size[i]
    if size != 1:
        raise ModelError(f'{source}: <numeric name="{name}"> must hold one number, has {size}')
    value = float(model.numeric_data[adr])
    if not value > 0.0:
        raise ModelError(f'{source}: <numeric name="{name}"> must be positive, is {value}')
    return value


def _collision_clearance(
    model: mujoco.MjModel, geom_ids: list[int], poses: dict[int, tuple[np.ndarray, np.ndarray]]
) -> float:
    """Depth of the lowest collision-geom point below the body origin, level attitude, m."""
    lowest = 0.0
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    for g in geom_ids:
        center, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, model.geom_quat[g])
        body_pos, body_rot = poses[int(model.geom_bodyid[g])]
        local = model.geom_pos[g] + (center + signs * half) @ rot.reshape(3, 3).T
        corners = body_pos + local @ body_rot.T
        lowest = min(lowest, float(corners[:, 2].min()))
    return -lowest


def _subtree(model: mujoco.MjModel, root: int) -> list[int]:
    """Bodies of the subtree rooted at `root`, root first."""
    out = [root]
    for b in range(root + 1, model.nbody):
        if int(model.body_parentid[b]) in out:
            out.append(b)
    return out


def _relative_poses(model: mujoco.MjModel, bodies: list[int]) -> dict[int, tuple]:
    """Pose (position (3,), rotation (3, 3)) of each body in the root body's frame, at qpos0."""
    root = bodies[0]
    poses = {root: (np.zeros(3), np.eye(3))}
    for b in bodies[1:]:
        parent_pos, parent_rot = poses[int(model.body_parentid[b])]
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, model.body_quat[b])
        poses[b] = (parent_pos + parent_rot @ model.body_pos[b], parent_rot @ rot.reshape(3, 3))
    return poses


def _mass_properties(model, bodies, poses) -> tuple[float, np.ndarray, np.ndarray]:
    """Total mass, centre of mass (root frame) and inertia tensor about it (root axes)."""
    mass = float(sum(model.body_mass[b] for b in bodies))
    if not mass > 0.0:
        raise ModelError("the vehicle has no mass")
    parts = []
    for b in bodies:
        pos, rot = poses[b]
        iquat = np.empty(9)
        mujoco.mju_quat2Mat(iquat, model.body_iquat[b])
        axes = rot @ iquat.reshape(3, 3)
        parts.append(
            (
                float(model.body_mass[b]),
                pos + rot @ model.body_ipos[b],
                axes @ np.diag(model.body_inertia[b]) @ axes.T,
            )
        )
    com = sum(m * c for m, c, _ in parts) / mass
    if len(parts) == 1:  # one body: MuJoCo's numbers as they are (no round-off from sums)
        return mass, np.array(parts[0][1], dtype=float), parts[0][2]
    tensor = np.zeros((3, 3))
    for m, c, j in parts:
        r = c - com
        tensor += j + m * (r @ r * np.eye(3) - np.outer(r, r))
    return mass, com, tensor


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
    bodies = _subtree(model, body)
    others = [j for j in range(model.njnt) if j != joint and int(model.jnt_bodyid[j]) in bodies]
    if others:
        name = _name(model, mujoco.mjtObj.mjOBJ_JOINT, others[0])
        raise ModelError(
            f"{source}: the vehicle must be one rigid body; joint '{name}' moves a part of it"
        )
    poses = _relative_poses(model, bodies)
    mass, com, tensor = _mass_properties(model, bodies, poses)

    n = model.nu
    if n < 4:
        raise ModelError(
            f"{source}: needs at least four thrust actuators (N >= 4) to control thrust, "
            f"roll, pitch and yaw, has {n}"
        )
    site_trn = mujoco.mjtTrn.mjTRN_SITE
    for a in range(n):
        name = _name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
        if (
            model.actuator_trntype[a] != site_trn
            or int(model.site_bodyid[model.actuator_trnid[a, 0]]) not in bodies
        ):
            raise ModelError(
                f"{source}: actuator '{name}' must act on a site of the vehicle "
                f"(body '{body_name}' and its children)"
            )

    b = _numeric(model, THRUST_COEFFICIENT_NAME, source)
    d = _numeric(model, TORQUE_COEFFICIENT_NAME, source)
    if (b is None) != (d is None):
        missing = THRUST_COEFFICIENT_NAME if b is None else TORQUE_COEFFICIENT_NAME
        raise ModelError(
            f'{source}: gives one of b, d but not <custom><numeric name="{missing}">: '
            "give both (rotor speeds, Eq. 2) or neither"
        )

    timestep = float(model.opt.timestep)
    if not (math.isfinite(timestep) and timestep > 0.0):
        raise ModelError(
            f"{source}: <option timestep> must be a finite positive number of seconds, is {timestep}"
        )
    integrator = mujoco.mjtIntegrator(model.opt.integrator).name.removeprefix("mjINT_")
    if integrator not in ("RK4", "EULER"):
        raise ModelError(
            f"{source}: integrator {integrator} has no analytic mirror; use RK4 or Euler"
        )

    g_vec = np.asarray(model.opt.gravity, dtype=float)
    if not (g_vec[0] == 0.0 and g_vec[1] == 0.0 and g_vec[2] < 0.0):
        raise ModelError(f"{source}: gravity must point along world -z, is {g_vec.tolist()}")

    allocation = np.zeros((4, n))
    positions = np.zeros((n, 3))
    names, sites, lo, hi = [], [], [], []
    for a in range(n):
        act_name = _name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
        site = int(model.actuator_trnid[a, 0])
        names.append(act_name)
        sites.append(_name(model, mujoco.mjtObj.mjOBJ_SITE, site))
        if (
            model.actuator_gaintype[a] != mujoco.mjtGain.mjGAIN_FIXED
            or model.actuator_biastype[a] != mujoco.mjtBias.mjBIAS_NONE
        ):
            raise ModelError(f"{source}: actuator '{act_name}' must be a plain force actuator")
        if model.actuator_dyntype[a] != mujoco.mjtDyn.mjDYN_NONE:
            raise ModelError(f"{source}: actuator '{act_name}' must have no activation dynamics")
        if not model.actuator_ctrllimited[a]:
            raise ModelError(f"{source}: actuator '{act_name}' needs a ctrlrange (rotor limits)")
        lo.append(float(model.actuator_ctrlrange[a, 0]))
        hi.append(float(model.actuator_ctrlrange[a, 1]))
        if not hi[-1] > lo[-1]:
            raise ModelError(f"{source}: actuator '{act_name}' needs ctrlrange min < max")
        gain = float(model.actuator_gainprm[a, 0])
        body_pos, body_rot = poses[int(model.site_bodyid[site])]
        srot = np.empty(9)
        mujoco.mju_quat2Mat(srot, model.site_quat[site])
        rot = body_rot @ srot.reshape(3, 3)  # site axes in the vehicle's body frame
        positions[a] = body_pos + body_rot @ model.site_pos[site]
        gear = model.actuator_gear[a]
        force = gain * (rot @ gear[:3])
        torque = gain * (rot @ gear[3:]) + np.cross(positions[a] - com, force)
        magnitude = float(np.linalg.norm(force))
        if (
            not magnitude > 0.0
            or force[2] <= 0.0
            or (math.hypot(force[0], force[1]) > _AXIS_TOL * magnitude)
        ):
            raise ModelError(
                f"{source}: actuator '{act_name}' must push along the vehicle's body +z axis "
                f"(the common thrust axis), its force per unit control is {force.tolist()}"
            )
        allocation[:, a] = (force[2], *torque)
        if b is not None:
            reaction = abs(gear[5] / gear[2]) if gear[2] else math.inf
            if not math.isclose(reaction, d / b, rel_tol=_REL_TOL) or np.any(gear[3:5]):
                raise ModelError(
                    f"{source}: actuator '{act_name}' needs gear \"0 0 1 0 0 +-{d / b:.10g}\" "
                    f"(thrust along the site's z, yaw reaction d/b), has {gear.tolist()}"
                )

    row_size = np.abs(allocation).max(axis=1)
    # Rank on rows scaled to unit size (thrust in N and torques in N m differ by 1e2).
    sv = (
        np.linalg.svd(allocation / row_size[:, None], compute_uv=False)
        if np.all(row_size > 0.0)
        else np.zeros(1)
    )
    if sv[-1] <= 1e-9 * sv[0]:
        raise ModelError(
            f"{source}: the actuators cannot produce all four of thrust, roll, pitch and yaw "
            f"torque (the allocation matrix B has rank < 4; rotor layout and gear yaw signs)"
        )

    collision = [
        g
        for g in range(model.ngeom)
        if int(model.geom_bodyid[g]) in bodies
        and (model.geom_contype[g] or model.geom_conaffinity[g])
    ]
    params = QuadrotorParams(
        mass=mass,
        inertia_tensor=np.array(tensor, dtype=float),
        com=np.array(com, dtype=float),
        allocation=allocation,
        rotor_positions=positions,
        thrust_coefficient=b,
        torque_coefficient=d,
        thrust_min=np.array(lo),
        thrust_max=np.array(hi),
        gravity=float(-g_vec[2]),
        timestep=timestep,
        integrator=integrator,
        ground_clearance=_collision_clearance(model, collision, poses),
    )
    layout = ModelLayout(
        body_id=body,
        body_name=body_name,
        joint_name=_name(model, mujoco.mjtObj.mjOBJ_JOINT, joint),
        qpos_adr=int(model.jnt_qposadr[joint]),
        qvel_adr=int(model.jnt_dofadr[joint]),
        actuator_ids=tuple(range(n)),
        actuator_names=tuple(names),
        site_names=tuple(sites),
        geom_ids=tuple(collision),
        body_ids=tuple(bodies),
    )
    return params, layout
