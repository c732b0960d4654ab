"""E vehicles of one MJCF stepped together: the batched plant, array in, array out.

Every backend gives the same small contract (the one a GPU backend, MuJoCo Warp or MJX,
would implement too; docs/batched.md):

    plant = make_batched_plant("mujoco", model_path, num_envs=E, nthread=2)
    plant.set_states(indices, QuadState)     # restart those vehicles at rest, time 0
    plant.advance(thrusts, force, n)         # n physics steps; thrusts N (E, n_rotors),
                                             # world force at the COM N (E, 3) or None
    plant.vehicle_state()                    # QuadState over E (the free joint's)
    plant.time, plant.diverged               # s, (E,); bool, (E,)
    plant.ground_contact()                   # bool, (E,)
    plant.set_mass_properties(i, props)      # vehicle i's MassProperties (None: nominal)

- `BatchedMujocoPlant`: MuJoCo's own threaded rollout (`mujoco.rollout.Rollout`, one
  persistent thread pool) advances all E states together; one `MjModel` per mass
  configuration in use (a scenario's payload recompiles through `MjSpec`, shared by
  every vehicle that carries the same, released when none does), applied forces through
  `xfrc_applied`. Measured
  fastest here (docs/batched.md): a Python loop over E `MjData` and a Python thread
  pool over them both lose to it.
- `BatchedAnalyticPlant`: the numpy Eq. 1 or rigid-body model on the (E, k) native
  state, one model per mass configuration (rows grouped by it).

Vehicle i of a batch flies exactly the numbers it flies alone (`tests/test_batched.py`):
each step is the same function of the same inputs whatever E is.

Frames and units follow `mjpid.sim.state` (world z up, body x forward / y left / z up,
SI units).
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from mjpid.errors import ConfigError, ModelError
from mjpid.paths import DEFAULT_SCENE
from mjpid.sim import BACKENDS
from mjpid.sim.eq1 import Eq1Model
from mjpid.sim.rigid_body import RigidBodyModel
from mjpid.sim.scene import load_scene, scene_spec
from mjpid.sim.state import QuadState
from mjpid.sim.vehicle import QuadrotorParams, inspect_model

_FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS
_CONTROLS = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED


def params_with_mass(params: QuadrotorParams, props) -> QuadrotorParams:
    """The nominal `params` with a scenario's `MassProperties` (None: `params` itself):
    inertia tensor from the principal moments along `props.axes`, torques moved to the
    new centre of mass."""
    if props is None:
        return params
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, np.asarray(props.axes, dtype=float))
    rot = rot.reshape(3, 3)
    return params.with_mass_properties(props.mass, rot @ np.diag(props.inertia) @ rot.T, props.com)


def model_with_mass(model_path: Path, body_name: str, props) -> mujoco.MjModel:
    """The scene recompiled through `mujoco.MjSpec` with the vehicle body's mass, inertia,
    centre of mass and principal axes set to `props` (so every derived constant follows)."""
    spec = scene_spec(model_path)
    body = spec.body(body_name)
    body.explicitinertial = True
    body.mass = props.mass
    body.inertia = props.inertia
    body.ipos = props.com
    body.iquat = props.axes
    return spec.compile()


class BatchedPlant:
    """The contract shared by every backend (see the module docstring)."""

    backend: str
    num_envs: int
    params: QuadrotorParams
    """The nominal vehicle (what a controller is told)."""
    timestep: float
    """Physics step, s."""
    time: np.ndarray
    """Simulated time of each vehicle since its restart, s, shape=(E,)."""
    diverged: np.ndarray
    """Whether the vehicle's state stopped being meaningful, shape=(E,)."""

    def set_states(self, indices: np.ndarray, state: QuadState) -> None:
        raise NotImplementedError

    def advance(self, thrusts: np.ndarray, force: np.ndarray | None, n: int) -> None:
        raise NotImplementedError

    def vehicle_state(self) -> QuadState:
        raise NotImplementedError

    def ground_contact(self, rows: np.ndarray | None = None) -> np.ndarray:
        """Whether each vehicle touches the ground (rows: a mask of the ones that matter)."""
        raise NotImplementedError

    def set_mass_properties(self, i: int, props) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """Release threads (nothing by default)."""


class BatchedMujocoPlant(BatchedPlant):
    """E MuJoCo vehicles advanced by `mujoco.rollout` on a persistent thread pool.

    The state of vehicle i is row i of `state` (MuJoCo's mjSTATE_FULLPHYSICS: time,
    qpos, qvel, act, ...). MuJoCo's warm start is not carried between control periods
    (rollout restarts it); it only seeds the contact solver, and a vehicle in contact
    has crashed (the episode ends). Divergence: MuJoCo resets a diverging state
    (time back to 0); a vehicle whose time is not where its steps put it, or whose
    state is not finite, has diverged.
    """

    backend = "mujoco"

    def __init__(self, model_path: str | Path, num_envs: int, nthread: int = 2):
        if num_envs < 1:
            raise ConfigError(f"num_envs must be >= 1, got {num_envs}")
        if nthread < 0:
            raise ConfigError(f"nthread must be >= 0, got {nthread}")
        from mujoco import rollout

        self.model_path = Path(model_path)
        self.nominal = load_scene(model_path)
        self.params, self.layout = inspect_model(self.nominal, source=str(model_path))
        self.num_envs = num_envs
        self.timestep = self.params.timestep
        m = self.nominal
        self.nstate = mujoco.mj_stateSize(m, _FULL)
        self.models = [m] * num_envs
        self._mass_keys: list[tuple] = [()] * num_envs
        self._model_cache: dict[tuple, mujoco.MjModel] = {(): m}
        # One vehicle gains nothing from a pool; the calling thread skips its hand-offs.
        self.nthread = nthread if num_envs > 1 else 0
        self._rollout = rollout.Rollout(nthread=self.nthread)
        self._datas = [mujoco.MjData(m) for _ in range(max(self.nthread, 1))]
        self._scratch = mujoco.MjData(m)
        self.state = np.zeros((num_envs, self.nstate))
        qa, va = self.layout.qpos_adr, self.layout.qvel_adr
        # Column addresses in a state row (time first, then qpos, qvel).
        self._pos = slice(1 + qa, 4 + qa)
        self._quat = slice(4 + qa, 8 + qa)
        self._vel = slice(1 + m.nq + va, 4 + m.nq + va)
        self._omega = slice(4 + m.nq + va, 7 + m.nq + va)
        self._nq = m.nq
        self._body = self.layout.body_id
        self._vehicle_geoms = frozenset(self.layout.geom_ids)
        self._contact_height = _contact_free_height(m, self.layout)
        self.diverged = np.zeros(num_envs, dtype=bool)
        self._before_last = self.state.copy()  # the state the last physics step began at
        self._controls: dict[int, np.ndarray] = {}
        self._out: dict[int, np.ndarray] = {}
        mujoco.mj_resetData(m, self._scratch)
        mujoco.mj_forward(m, self._scratch)
        row = np.empty(self.nstate)
        mujoco.mj_getState(m, self._scratch, row, _FULL)
        self.state[:] = row
        self._before_last[:] = row

    @property
    def time(self) -> np.ndarray:
        return self.state[:, 0]

    def set_states(self, indices: np.ndarray, state: QuadState) -> None:
        """Restart these vehicles (time 0, MuJoCo's reset) in `state` (len(indices) rows)."""
        d = self._scratch
        for k, i in enumerate(np.asarray(indices, dtype=int)):
            m = self.models[i]
            mujoco.mj_resetData(m, d)
            qa, va = self.layout.qpos_adr, self.layout.qvel_adr
            d.qpos[qa : qa + 3] = state.position[k]
            d.qpos[qa + 3 : qa + 7] = state.quaternion[k]
            d.qvel[va : va + 3] = state.velocity[k]
            d.qvel[va + 3 : va + 6] = state.body_rates[k]
            mujoco.mj_forward(m, d)
            mujoco.mj_getState(m, d, self.state[i], _FULL)
            self._before_last[i] = self.state[i]
            self.diverged[i] = False

    def advance(self, thrusts: np.ndarray, force: np.ndarray | None, n: int) -> None:
        """n physics steps of every vehicle under rotor thrusts (E, n_rotors), N, and a
        world-frame force at the centre of mass (E, 3), N, or None, both held."""
        e, nu = self.num_envs, self.nominal.nu
        ctrl = self._controls.get(n)
        if ctrl is None:
            ctrl = self._controls[n] = np.zeros((e, n, nu + 6 * self.nominal.nbody))
            self._out[n] = np.empty((e, n, self.nstate))
        ctrl[:, :, :nu] = thrusts[:, None, :]
        col = nu + 6 * self._body
        ctrl[:, :, col : col + 3] = 0.0 if force is None else force[:, None, :]
        out = self._out[n]
        t_expected = self.state[:, 0].copy()
        for _ in range(n):  # the time MuJoCo accumulates, step by step
            t_expected += self.timestep
        self._rollout.rollout(
            self.models,
            self._datas,
            self.state,
            ctrl,
            control_spec=_CONTROLS,
            skip_checks=True,
            nstep=n,
            state=out,
        )
        self._before_last = self.state.copy() if n == 1 else out[:, n - 2].copy()
        np.copyto(self.state, out[:, n - 1])
        bad = (self.state[:, 0] != t_expected) | ~np.isfinite(self.state).all(axis=1)
        self.diverged |= bad

    def vehicle_state(self) -> QuadState:
        s = self.state
        return QuadState(
            position=s[:, self._pos].copy(),
            velocity=s[:, self._vel].copy(),
            quaternion=s[:, self._quat].copy(),
            body_rates=s[:, self._omega].copy(),
        )

    def ground_contact(self, rows: np.ndarray | None = None) -> np.ndarray:
        """Whether a vehicle geom touched anything at the start of the last physics step
        (what `MjData.contact` holds after `mj_step`), or the hull is below z = 0.

        The collision check runs only for vehicles low enough to touch the floor (the
        scene's only other collidable, when that holds; otherwise for every vehicle),
        and only for `rows` (a mask, default all; the others' answer is the hull check).
        """
        height = self.state[:, self._pos][:, 2]
        out = height < self.params.ground_clearance
        before = self._before_last[:, self._pos][:, 2]
        check = np.ones(self.num_envs, dtype=bool) if rows is None else rows.copy()
        if self._contact_height is not None:
            check &= before < self._contact_height
        d = self._scratch
        for i in np.nonzero(check & ~out)[0]:
            m = self.models[i]
            mujoco.mj_setState(m, d, self._before_last[i], _FULL)
            mujoco.mj_fwdPosition(m, d)
            for c in range(d.ncon):
                con = d.contact[c]
                if con.geom1 in self._vehicle_geoms or con.geom2 in self._vehicle_geoms:
                    out[i] = True
                    break
        return out

    def set_mass_properties(self, i: int, props) -> None:
        """Vehicle i's body mass properties (None: nominal); its state is kept."""
        key = () if props is None else props.key()
        if key == self._mass_keys[i]:
            return
        model = self._model_cache.get(key)
        if model is None:
            try:
                model = model_with_mass(self.model_path, self.layout.body_name, props)
            except ValueError as exc:
                raise ModelError(f"cannot recompile the vehicle with new mass: {exc}") from None
            self._model_cache[key] = model
        old = self._mass_keys[i]
        self.models[i] = model
        self._mass_keys[i] = key
        # Keep only the models some vehicle flies: a randomized scenario draws new mass
        # properties every episode, and each model holds MBs of MuJoCo buffers.
        if old != () and old not in self._mass_keys:
            del self._model_cache[old]

    def close(self) -> None:
        if self._rollout is not None:
            self._rollout.close()
            self._rollout = None


def _contact_free_height(model: mujoco.MjModel, layout) -> float | None:
    """A height of the body origin above which no vehicle geom can touch the scene, m;
    None when the scene holds collidable geoms other than a level floor at z = 0."""
    vehicle = set(layout.geom_ids)
    bodies = set(layout.body_ids)
    for g in range(model.ngeom):
        if g in vehicle or int(model.geom_bodyid[g]) in bodies:
            continue
        if not (model.geom_contype[g] or model.geom_conaffinity[g]):
            continue
        level = np.allclose(model.geom_quat[g], (1, 0, 0, 0))
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE or not level:
            return None
        if model.geom_pos[g][2] != 0.0 or model.geom_bodyid[g] != 0:
            return None
    # Farthest reach of any vehicle geom from the body origin (bounding spheres, from
    # the geoms' positions at qpos0 relative to the body), plus contact margins.
    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)
    origin = d.xpos[layout.body_id]
    reach = 0.0
    for g in layout.geom_ids:
        reach = max(reach, float(np.linalg.norm(d.geom_xpos[g] - origin) + model.geom_rbound[g]))
    margin = 2.0 * float(model.geom_margin.max(initial=0.0))
    return reach + margin + 0.01


class BatchedAnalyticPlant(BatchedPlant):
    """E vehicles on the numpy Eq. 1 or rigid-body model, state (E, k) in one array."""

    def __init__(self, backend: str, model_path: str | Path, num_envs: int):
        if num_envs < 1:
            raise ConfigError(f"num_envs must be >= 1, got {num_envs}")
        mj_model = load_scene(model_path)
        self.params, self.layout = inspect_model(mj_model, source=str(model_path))
        self.backend = backend
        self._cls = Eq1Model if backend == "eq1" else RigidBodyModel
        nominal = self._cls(self.params)
        self.num_envs = num_envs
        self.timestep = self.params.timestep
        self._models: dict[tuple, object] = {(): nominal}
        self._keys: list[tuple] = [()] * num_envs
        q = mj_model.qpos0[self.layout.qpos_adr : self.layout.qpos_adr + 7]
        initial = QuadState(
            np.tile(q[:3], (num_envs, 1)),
            np.zeros((num_envs, 3)),
            np.tile(q[3:7], (num_envs, 1)),
            np.zeros((num_envs, 3)),
        )
        self.x = nominal.from_state(initial)
        self.time = np.zeros(num_envs)
        self.diverged = np.zeros(num_envs, dtype=bool)
        self._state: QuadState | None = None

    def _groups(self):
        """(model, row indices or None for all rows) per mass configuration in use."""
        keys = self._keys
        if all(k == () for k in keys):
            return [(self._models[()], None)]
        out = []
        for key in dict.fromkeys(keys):
            rows = np.array([i for i, k in enumerate(keys) if k == key])
            out.append((self._models[key], rows))
        return out

    def set_states(self, indices: np.ndarray, state: QuadState) -> None:
        indices = np.asarray(indices, dtype=int)
        for k, i in enumerate(indices):
            model = self._models[self._keys[i]]
            one = QuadState(
                state.position[k : k + 1],
                state.velocity[k : k + 1],
                state.quaternion[k : k + 1],
                state.body_rates[k : k + 1],
            )
            self.x[i] = model.from_state(one)[0]
        self.time[indices] = 0.0
        self.diverged[indices] = False
        self._state = None

    def advance(self, thrusts: np.ndarray, force: np.ndarray | None, n: int) -> None:
        for model, rows in self._groups():
            if rows is None:
                self.x = model.step(self.x, thrusts, n, force)
            else:
                f = None if force is None else force[rows]
                self.x[rows] = model.step(self.x[rows], thrusts[rows], n, f)
        for _ in range(n):  # accumulate as MuJoCo does, so times match bit for bit
            self.time += self.timestep
        self._state = None
        self.diverged |= ~np.isfinite(self.x).all(axis=1)

    def vehicle_state(self) -> QuadState:
        if self._state is None:
            groups = self._groups()
            if groups[0][1] is None:
                self._state = groups[0][0].to_state(self.x)
            else:
                pos, vel = np.empty((self.num_envs, 3)), np.empty((self.num_envs, 3))
                quat, omega = np.empty((self.num_envs, 4)), np.empty((self.num_envs, 3))
                for model, rows in groups:
                    s = model.to_state(self.x[rows])
                    pos[rows], vel[rows] = s.position, s.velocity
                    quat[rows], omega[rows] = s.quaternion, s.body_rates
                self._state = QuadState(pos, vel, quat, omega)
        return self._state

    def ground_contact(self, rows: np.ndarray | None = None) -> np.ndarray:
        """No floor: the hull below z = 0."""
        return self.vehicle_state().position[:, 2] < self.params.ground_clearance

    def set_mass_properties(self, i: int, props) -> None:
        """Vehicle i's mass properties (None: nominal), its native state kept."""
        key = () if props is None else props.key()
        if key == self._keys[i]:
            return
        if key not in self._models:
            self._models[key] = self._cls(params_with_mass(self.params, props))
        # The native state is kept as it is, as the single-vehicle physics keeps it.
        old = self._keys[i]
        self._keys[i] = key
        if old != () and old not in self._keys:  # only the models in use (as MuJoCo's)
            del self._models[old]
        self._state = None


def make_batched_plant(
    backend: str = "mujoco",
    model_path: str | Path = DEFAULT_SCENE,
    num_envs: int = 1,
    *,
    nthread: int = 2,
) -> BatchedPlant:
    """E vehicles of the model at `model_path` on `backend` ("mujoco", "eq1",
    "rigid_body"); nthread: MuJoCo's rollout threads (0: the calling thread)."""
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend '{backend}'; choose from: {', '.join(BACKENDS)}")
    if backend == "mujoco":
        return BatchedMujocoPlant(model_path, num_envs, nthread)
    return BatchedAnalyticPlant(backend, model_path, num_envs)


__all__ = [
    "BatchedAnalyticPlant",
    "BatchedMujocoPlant",
    "BatchedPlant",
    "make_batched_plant",
    "model_with_mass",
    "params_with_mass",
]
