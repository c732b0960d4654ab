"""dm_control `Physics` for the multirotor on three backends: MuJoCo, Eq. 1, rigid body.

All three expose the same small named getters (position, velocity, euler, ...) and
the dm_control Physics protocol (step, time, timestep, set_control, reset_context), so
one `Task` and one `control.Environment` run on any of them. The analytic backends read
their parameters from the same MJCF file as MuJoCo. A model file that holds a vehicle
alone is flown inside the arena (`mjpid.sim.scene.scene_spec`: floor, light, cameras).

Frames and units follow `mjpid.sim.state`: world z up, body x forward / y left / z up,
ZYX Euler angles (roll phi, pitch theta, yaw psi), SI units.

A scenario's plant effects (`mjpid.tasks.scenarios.PlantRuntime`, set with
`set_plant`) run inside `step`, once per physics step, identically on every backend:
each backend only provides `set_mass_properties` and one step under given rotor thrusts
and an external world-frame force. `params` stays the nominal vehicle (what a
controller is told); the plant's true mass properties are the runtime's.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.rl import control

from mjpid.errors import ConfigError, ModelError
from mjpid.paths import DEFAULT_SCENE
from mjpid.sim import BACKENDS
from mjpid.sim.eq1 import Eq1Model
from mjpid.sim.rigid_body import RigidBodyModel
from mjpid.sim.scene import load_scene, scene_spec
from mjpid.sim.state import QuadState, euler_rates_from_body_rates, quat_to_euler
from mjpid.sim.vehicle import QuadrotorParams, inspect_model

# MuJoCo warnings that mean the state is no longer meaningful.
_DIVERGENCE_WARNINGS = tuple(
    int(w)
    for w in (
        mujoco.mjtWarning.mjWARN_BADQPOS,
        mujoco.mjtWarning.mjWARN_BADQVEL,
        mujoco.mjtWarning.mjWARN_BADQACC,
        mujoco.mjtWarning.mjWARN_BADCTRL,
    )
)


@dataclasses.dataclass(eq=False, slots=True)
class Kinematics:
    """One vehicle's kinematic quantities, derived once per physics state (read-only by
    convention; not frozen because frozen dataclasses are slow to build, every step)."""

    position: np.ndarray
    """Body-origin position (the free joint's; the centre of mass when it sits there),
    world frame, m, shape=(3,)."""
    velocity: np.ndarray
    """Body-origin velocity, world frame, m/s, shape=(3,)."""
    quaternion: np.ndarray
    """Attitude body -> world (w, x, y, z), shape=(4,)."""
    body_rates: np.ndarray
    """Angular velocity in the body frame (p, q, r), rad/s, shape=(3,)."""
    euler: np.ndarray
    """ZYX Euler angles (phi, theta, psi), rad, shape=(3,)."""
    euler_rates: np.ndarray
    """ZYX Euler-angle rates, rad/s, shape=(3,)."""
    tilt: float
    """Angle between body z and world z, rad, in [0, pi]."""
    finite: bool
    """Whether every quantity is finite."""

    @classmethod
    def from_state(cls, state: QuadState) -> Kinematics:
        position, velocity = state.position[0], state.velocity[0]
        q, omega = state.quaternion[0], state.body_rates[0]
        euler = quat_to_euler(q)
        qs = q.tolist()
        cos_tilt = 1.0 - 2.0 * (qs[1] * qs[1] + qs[2] * qs[2])
        # A NaN or inf anywhere makes the plain sum non-finite (inf - inf is NaN).
        total = sum(position.tolist()) + sum(velocity.tolist()) + sum(qs) + sum(omega.tolist())
        return cls(
            position=position,
            velocity=velocity,
            quaternion=q,
            body_rates=omega,
            euler=euler,
            euler_rates=euler_rates_from_body_rates(euler, omega),
            tilt=math.acos(min(max(cos_tilt, -1.0), 1.0)) if math.isfinite(cos_tilt) else math.nan,
            finite=math.isfinite(total),
        )


class QuadrotorGetters:
    """Named getters shared by every backend, built on `vehicle_state()`.

    (dm_control's own `state()`, `position()` and `velocity()` mean the full MuJoCo
    qpos/qvel and keep that meaning; the vehicle's are prefixed.)

    Subclasses provide `vehicle_state() -> QuadState` (one vehicle), `rotor_thrusts()`,
    `ground_contact()`, the attributes `params` and `diverged`, and call
    `_state_changed()` whenever the state changes. Derived quantities are computed once
    per state (`kinematics()`): a control step reads them several times.
    """

    params: QuadrotorParams
    diverged: bool
    _kinematics: Kinematics | None = None
    plant = None
    """The scenario's `PlantRuntime`, or None for the nominal plant."""

    def set_plant(self, plant) -> None:
        """Fly under a scenario's plant effects from now on (None: the nominal plant);
        applies its initial mass properties."""
        self.plant = plant
        if plant is None:
            self.set_mass_properties(None)
        else:
            plant.start(self)

    def set_mass_properties(self, props) -> None:
        """Give the vehicle body these `MassProperties` (None: the nominal ones), keeping
        the state."""
        raise NotImplementedError

    def _advance(self, thrusts: np.ndarray, force: np.ndarray | None, n: int) -> None:
        """n physics steps under these rotor thrusts (N, (n_rotors,)) and world force (N, (3,))."""
        raise NotImplementedError

    def _step_plant(self, command: np.ndarray, nstep: int) -> None:
        """`nstep` physics steps of the commanded thrusts through the plant effects."""
        plant, h = self.plant, self.params.timestep
        remaining = nstep
        while remaining:
            thrusts, force = plant.inputs(self, command)
            t = self.time()
            n = remaining if plant.static_until(t, t + remaining * h) else 1
            self._advance(thrusts, force, n)
            remaining -= n

    def vehicle_state(self) -> QuadState:
        raise NotImplementedError

    def _state_changed(self) -> None:
        self._kinematics = None

    def kinematics(self) -> Kinematics:
        """Position, velocity, attitude, rates and tilt of the vehicle now (cached)."""
        if self._kinematics is None:
            self._kinematics = Kinematics.from_state(self.vehicle_state())
        return self._kinematics

    def vehicle_position(self) -> np.ndarray:
        """Centre-of-mass position, world frame, m, shape=(3,)."""
        return self.kinematics().position

    def vehicle_velocity(self) -> np.ndarray:
        """Centre-of-mass velocity, world frame, m/s, shape=(3,)."""
        return self.kinematics().velocity

    def quaternion(self) -> np.ndarray:
        """Attitude body -> world (w, x, y, z), shape=(4,)."""
        return self.kinematics().quaternion

    def body_rates(self) -> np.ndarray:
        """Angular velocity in the body frame (p, q, r), rad/s, shape=(3,)."""
        return self.kinematics().body_rates

    def euler(self) -> np.ndarray:
        """ZYX Euler angles (phi, theta, psi), rad, shape=(3,)."""
        return self.kinematics().euler

    def euler_rates(self) -> np.ndarray:
        """ZYX Euler-angle rates, rad/s, shape=(3,)."""
        return self.kinematics().euler_rates

    def height(self) -> float:
        """Altitude of the centre of mass above z = 0, m."""
        return float(self.kinematics().position[2])

    def tilt(self) -> float:
        """Angle between body z and world z, rad, in [0, pi]."""
        return self.kinematics().tilt

    def state_is_finite(self) -> bool:
        """Whether the state is finite and the backend did not report divergence."""
        return self.kinematics().finite and not self.diverged


class MujocoPhysics(QuadrotorGetters, dm_mujoco.Physics):
    """The MuJoCo quadrotor (the plant mjpid trains and evaluates on)."""

    backend = "mujoco"

    _model_path: Path | None = None
    _nominal_model = None
    _mass_key: tuple | None = None

    def _reload_from_data(self, data):
        # dm_control's reload ends with after_reset(), which needs these already.
        self._raw_model, self._raw_data = data.model.ptr, data.ptr
        if self._mass_key is None:  # a fresh model (not one of set_mass_properties')
            self.params, self.layout = inspect_model(self._raw_model)
            self._nominal_model = data.model
            self.diverged = False
        qa, va = self.layout.qpos_adr, self.layout.qvel_adr
        # Views into MjData, kept so the hot loop does not rebuild them.
        self._pos = self._raw_data.qpos[qa : qa + 3]
        self._quat = self._raw_data.qpos[qa + 3 : qa + 7]
        self._vel = self._raw_data.qvel[va : va + 3]
        self._omega = self._raw_data.qvel[va + 3 : va + 6]
        self._ctrl = self._raw_data.ctrl
        self._warnings = self._raw_data.warning.number  # a live view of the counters
        self._vehicle_geoms = frozenset(self.layout.geom_ids)
        super()._reload_from_data(data)

    def step(self, nstep: int = 1) -> None:
        """Advance `nstep` physics steps; divergence is recorded, not raised."""
        if self.plant is not None:
            command = self._ctrl.copy()
            self._step_plant(command, nstep)
            np.copyto(self._ctrl, command)  # rotor_thrusts() reports the command
            return
        w = self._warnings
        before = [w[i] for i in _DIVERGENCE_WARNINGS]
        mujoco.mj_step(self._raw_model, self._raw_data, nstep)
        self._state_changed()
        if [w[i] for i in _DIVERGENCE_WARNINGS] != before:
            self.diverged = True

    def _advance(self, thrusts: np.ndarray, force: np.ndarray | None, n: int) -> None:
        np.copyto(self._ctrl, thrusts)
        self._raw_data.xfrc_applied[self.layout.body_id, :3] = 0.0 if force is None else force
        w = self._warnings
        before = [w[i] for i in _DIVERGENCE_WARNINGS]
        mujoco.mj_step(self._raw_model, self._raw_data, n)
        self._state_changed()
        if [w[i] for i in _DIVERGENCE_WARNINGS] != before:
            self.diverged = True

    def set_mass_properties(self, props) -> None:
        """Recompile the model through `mujoco.MjSpec` with the body's new mass, inertia,
        centre of mass and principal axes, and carry the state (qpos, qvel, act, ctrl,
        time, applied forces, warm start) over. Editing `body_mass` alone would leave the
        derived constants (dof_M0, subtree masses, ...) at the old values."""
        key = None if props is None else props.key()
        if key == (self._mass_key or None):
            return
        if key is None:
            model = self._nominal_model
        else:
            if self._model_path is None:
                raise ModelError("changing the vehicle's mass needs the physics built from a file")
            spec = scene_spec(self._model_path)
            body = spec.body(self.layout.body_name)
            body.explicitinertial = True
            body.mass = props.mass
            body.inertia = props.inertia
            body.ipos = props.com
            body.iquat = props.axes
            model = dm_mujoco.wrapper.MjModel(spec.compile())
        old = self._raw_data
        self._mass_key = key or ()
        self._reload_from_model(model)
        new = self._raw_data
        for name in ("qpos", "qvel", "act", "ctrl", "qacc_warmstart", "xfrc_applied"):
            np.copyto(getattr(new, name), getattr(old, name))
        new.time = old.time
        mujoco.mj_forward(self._raw_model, new)
        self._state_changed()

    def time(self) -> float:
        return self._raw_data.time

    def reset(self, keyframe_id=None):
        super().reset(keyframe_id)
        self._state_changed()
        self.diverged = False

    def after_reset(self):
        mujoco.mj_forward(self._raw_model, self._raw_data)

    def set_control(self, control):
        np.copyto(self._ctrl, control)

    def vehicle_state(self) -> QuadState:
        return QuadState(
            position=self._pos[None].copy(),
            velocity=self._vel[None].copy(),
            quaternion=self._quat[None].copy(),
            body_rates=self._omega[None].copy(),
        )

    def set_vehicle_state(self, state: QuadState) -> None:
        """Set position, attitude and velocities of the vehicle (batch of one)."""
        self._pos[:] = state.position[0]
        self._quat[:] = state.quaternion[0]
        self._vel[:] = state.velocity[0]
        self._omega[:] = state.body_rates[0]
        mujoco.mj_forward(self._raw_model, self._raw_data)
        self._state_changed()

    def rotor_thrusts(self) -> np.ndarray:
        """Commanded rotor thrusts (actuator controls), N, shape=(n_rotors,)."""
        return self._ctrl.copy()

    def ground_contact(self) -> bool:
        """Whether a vehicle geom touches anything, or the hull is below z = 0."""
        d = self._raw_data
        for i in range(d.ncon):
            c = d.contact[i]
            if c.geom1 in self._vehicle_geoms or c.geom2 in self._vehicle_geoms:
                return True
        return self.height() < self.params.ground_clearance


class AnalyticPhysics(QuadrotorGetters, control.Physics):
    """An analytic model (Eq. 1 or rigid body) behind the dm_control Physics protocol.

    Parameters come from the same compiled MJCF; rotor controls are clamped to the
    actuator range like MuJoCo's; there is no floor, so ground contact means the hull
    below z = 0.
    """

    def __init__(self, model: Eq1Model | RigidBodyModel, mj_model: mujoco.MjModel):
        self.dynamics = model
        self.backend = model.name
        self.params = model.params
        self._initial = _initial_state(mj_model)
        self._ctrl = np.zeros(model.params.n_rotors)
        self._x = model.from_state(self._initial)
        self._time = 0.0
        self._state: QuadState | None = None
        self.diverged = False

    # dm_control Physics protocol ---------------------------------------------------------
    def step(self, n_sub_steps: int = 1) -> None:
        if self.plant is not None:
            self._step_plant(self._ctrl, n_sub_steps)
            return
        self._advance(self._ctrl, None, n_sub_steps)

    def _advance(self, thrusts: np.ndarray, force: np.ndarray | None, n: int) -> None:
        self._x = self.dynamics.step(
            self._x, thrusts[None], n, None if force is None else force[None]
        )
        for _ in range(n):  # accumulate as MuJoCo does, so times match bit for bit
            self._time += self.params.timestep
        self._state = None
        self._state_changed()
        if not np.all(np.isfinite(self._x)):
            self.diverged = True

    def set_mass_properties(self, props) -> None:
        """The vehicle's new mass, inertia (principal moments along `props.axes`) and centre
        of mass; the allocation's torques move to the new centre of mass."""
        if props is None:
            params = self.params
        else:
            rot = np.empty(9)
            mujoco.mju_quat2Mat(rot, np.asarray(props.axes, dtype=float))
            rot = rot.reshape(3, 3)
            params = self.params.with_mass_properties(
                props.mass, rot @ np.diag(props.inertia) @ rot.T, props.com
            )
        if params is not self.dynamics.params:
            self.dynamics = type(self.dynamics)(params)

    def time(self) -> float:
        return self._time

    def timestep(self) -> float:
        return self.params.timestep

    def set_control(self, control) -> None:
        c = np.asarray(control, dtype=float)
        # As MuJoCo does with bad controls: warn (record) and apply zeros.
        if not np.all(np.isfinite(c)):
            self.diverged = True
            c = np.zeros(len(self._ctrl))
        np.copyto(self._ctrl, c)

    def reset(self) -> None:
        self.set_vehicle_state(self._initial)
        self._ctrl[:] = 0.0
        self._time = 0.0
        self.diverged = False

    def after_reset(self) -> None:
        pass

    # getters -----------------------------------------------------------------------------
    def vehicle_state(self) -> QuadState:
        if self._state is None:
            self._state = self.dynamics.to_state(self._x)
        return self._state

    def set_vehicle_state(self, state: QuadState) -> None:
        """Set position, attitude and velocities of the vehicle (batch of one)."""
        self._x = self.dynamics.from_state(state)
        self._state = None
        self._state_changed()

    def rotor_thrusts(self) -> np.ndarray:
        """Commanded rotor thrusts, clamped to the actuator range, N, shape=(n_rotors,)."""
        return np.clip(self._ctrl, self.params.thrust_min, self.params.thrust_max)

    def ground_contact(self) -> bool:
        return self.height() < self.params.ground_clearance


def _initial_state(mj_model: mujoco.MjModel) -> QuadState:
    """The vehicle's state at the model's qpos0 (body pose in the XML), at rest."""
    _, layout = inspect_model(mj_model)
    q = mj_model.qpos0[layout.qpos_adr : layout.qpos_adr + 7]
    return QuadState(q[None, :3].copy(), np.zeros((1, 3)), q[None, 3:7].copy(), np.zeros((1, 3)))


def make_physics(
    backend: str = "mujoco", model_path: str | Path = DEFAULT_SCENE
) -> MujocoPhysics | AnalyticPhysics:
    """A multirotor Physics on `backend` ("mujoco", "eq1" or "rigid_body") from an MJCF file
    (a scene, or a vehicle alone, which is flown in the arena)."""
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend '{backend}'; choose from: {', '.join(BACKENDS)}")
    mj_model = load_scene(model_path)
    params, _ = inspect_model(mj_model, source=str(model_path))
    if backend == "mujoco":
        physics = MujocoPhysics.from_model(dm_mujoco.wrapper.MjModel(mj_model))
        physics._model_path = Path(model_path)
        return physics
    dynamics = Eq1Model(params) if backend == "eq1" else RigidBodyModel(params)
    return AnalyticPhysics(dynamics, mj_model)
