"""The checks of the vehicle file itself, behind `mjpid validate`: lift, the physics step,
the mixer, the actuator wrench, hover, MuJoCo against the rigid body open and closed loop,
and the forces the analytic models lack (`extra_forces`).

Each returns a plain dict (its JSON keys are in docs/json.md); `mjpid.apps.validate.assess`
marks it passed or failed.
"""

from __future__ import annotations

import copy
from pathlib import Path

import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco

from mjpid.sim.eq1 import Eq1Model
from mjpid.sim.mixer import Mixer
from mjpid.sim.physics import MujocoPhysics
from mjpid.sim.rigid_body import RigidBodyModel
from mjpid.sim.state import QuadState, attitude_error, quat_to_matrix
from mjpid.sim.vehicle import ModelLayout, QuadrotorParams
from mjpid.tasks.quadrotor import DEFAULT_CONTROL_TIMESTEP

#: The control period every task flies at, s (100 Hz).
CONTROL_PERIOD_S = DEFAULT_CONTROL_TIMESTEP


def check_lift(params: QuadrotorParams) -> dict:
    """Maximum total thrust over the weight, and the hover thrust of each rotor."""
    return {
        "thrust_to_weight": float(params.thrust_to_weight),
        "hover_thrust_N": [float(v) for v in params.hover_thrust],
        "thrust_max_N": [float(v) for v in params.thrust_max],
    }


def check_physics_step(params: QuadrotorParams, control_period: float = CONTROL_PERIOD_S) -> dict:
    """Whether the control period is a whole number (>= 1) of physics steps."""
    ratio = control_period / params.timestep
    return {
        "timestep_s": float(params.timestep),
        "control_period_s": float(control_period),
        "steps_per_control_period": float(ratio),
        "whole": bool(round(ratio) >= 1 and abs(ratio - round(ratio)) <= 1e-9),
    }


def check_mixer(params: QuadrotorParams, rng: np.random.Generator, samples: int) -> dict:
    """Round trip u -> thrusts -> u; with b and d, Eq. 2 on Omega against B on thrusts
    (None and rotor_speeds "unknown" without them)."""
    mixer = Mixer(params)
    n = params.n_rotors
    thrusts = rng.uniform(params.thrust_min, params.thrust_max, size=(samples, n))
    u = mixer.inputs(thrusts)
    roundtrip = np.abs(mixer.inputs(mixer.thrusts(u)) - u).max()
    hover = mixer.inputs(params.hover_thrust[None])[0]
    out = {
        "samples": samples,
        "n_rotors": n,
        "roundtrip_max_err": float(roundtrip),
        "rotor_speeds": "known" if params.has_rotor_speeds else "unknown",
        "omega_form_max_err": None,
        "hover_torque_Nm": [float(v) for v in hover[1:]],
        "printed_yaw_row_at_hover_Nm": None,
    }
    if params.has_rotor_speeds:
        omega = params.rotor_speeds(thrusts)
        out["omega_form_max_err"] = float(np.abs(mixer.inputs_from_omega(omega) - u).max())
        if n == 4:  # the paper's Eq. 2 as printed: u4 = d (W4 + W2 - W1 + W3)
            w = params.rotor_speeds(params.hover_thrust) ** 2
            out["printed_yaw_row_at_hover_Nm"] = float(
                params.torque_coefficient * (w[3] + w[1] - w[0] + w[2])
            )
    return out


def check_actuator_wrench(
    model: mujoco.MjModel, layout: ModelLayout, params: QuadrotorParams, rng, samples: int
) -> dict:
    """MuJoCo's actuator generalized force against B f, random thrusts and attitudes.

    For a free joint, qfrc_actuator holds the world-frame force (3) then the body-frame
    torque about the body origin (3); B f gives (T along body z, tau about the centre of
    mass c), so the torque about the origin is tau + c x (0, 0, T).
    """
    data = mujoco.MjData(model)
    mixer = Mixer(params)
    worst_force = worst_torque = 0.0
    va = layout.qvel_adr
    for _ in range(samples):
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        data.qpos[layout.qpos_adr + 3 : layout.qpos_adr + 7] = quat
        thrusts = rng.uniform(params.thrust_min, params.thrust_max)
        data.ctrl[list(layout.actuator_ids)] = thrusts
        mujoco.mj_forward(model, data)
        wrench = mixer.inputs(thrusts)
        force_body = np.array([0.0, 0.0, wrench[0]])
        force_world = quat_to_matrix(quat) @ force_body
        torque_origin = wrench[1:] + np.cross(params.com, force_body)
        worst_force = max(worst_force, np.abs(data.qfrc_actuator[va : va + 3] - force_world).max())
        worst_torque = max(
            worst_torque, np.abs(data.qfrc_actuator[va + 3 : va + 6] - torque_origin).max()
        )
    return {
        "samples": samples,
        "max_force_err_N": float(worst_force),
        "max_torque_err_Nm": float(worst_torque),
        "max_err": float(max(worst_force, worst_torque)),
    }


def check_hover(
    model: mujoco.MjModel, layout: ModelLayout, params: QuadrotorParams, seconds: float
) -> dict:
    """Hold the `hover` keyframe open loop; report position drift (without a keyframe: the
    hover allocation B^+ (m g, 0, 0, 0) from the model's initial pose)."""
    data = mujoco.MjData(model)
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "hover")
    if key >= 0:
        mujoco.mj_resetDataKeyframe(model, data, key)
    else:
        data.ctrl[list(layout.actuator_ids)] = params.hover_thrust
    start = data.qpos[layout.qpos_adr : layout.qpos_adr + 3].copy()
    steps = round(seconds / params.timestep)
    drift = 0.0
    for _ in range(steps):
        mujoco.mj_step(model, data)
        drift = max(drift, np.linalg.norm(data.qpos[layout.qpos_adr : layout.qpos_adr + 3] - start))
    ctrl = data.ctrl[list(layout.actuator_ids)]
    return {
        "seconds": seconds,
        "keyframe": bool(key >= 0),
        "ctrl_N": [float(c) for c in ctrl],
        "ctrl_err_vs_hover_allocation_N": float(np.abs(ctrl - params.hover_thrust).max()),
        "max_drift_m": float(drift),
    }


def compare_open_loop(
    model: mujoco.MjModel,
    analytic: Eq1Model | RigidBodyModel,
    initial: QuadState,
    thrusts: np.ndarray,
    substeps: int,
) -> dict:
    """Run MuJoCo and an analytic model from `initial` under the same held thrusts.

    thrusts: N, shape=(K, n_rotors), each held for `substeps` physics steps.
    Returns the maxima of the errors and, under "series", the errors after each hold.
    """
    physics = MujocoPhysics.from_model(dm_mujoco.wrapper.MjModel(model))
    physics.set_vehicle_state(initial)
    x = analytic.from_state(initial)
    pos_err, att_err, vel_err = [], [], []
    for f in thrusts:
        physics.set_control(f)
        physics.step(substeps)
        x = analytic.step(x, f[None], substeps)
        a, m = analytic.to_state(x), physics.vehicle_state()
        pos_err.append(np.linalg.norm(a.position[0] - m.position[0]))
        vel_err.append(np.linalg.norm(a.velocity[0] - m.velocity[0]))
        att_err.append(float(attitude_error(a.quaternion[0], m.quaternion[0])))
    return {
        "max_pos_err_m": float(np.max(pos_err)),
        "max_vel_err_m_s": float(np.max(vel_err)),
        "max_att_err_rad": float(np.max(att_err)),
        "series": {"pos_err_m": np.asarray(pos_err), "att_err_rad": np.asarray(att_err)},
    }


def extra_forces(model: mujoco.MjModel) -> list[str]:
    """The forces in `model` that the analytic models lack: "air" (density, viscosity or
    wind in <option>) and "contacts" (contact enabled and geoms that can collide)."""
    found = []
    if model.opt.density or model.opt.viscosity or np.any(model.opt.wind):
        found.append("air")
    contact_on = not model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    collidable = (model.geom_contype | model.geom_conaffinity) != 0
    # Geoms of one body never collide with each other: contacts need two bodies.
    if contact_on and len(set(model.geom_bodyid[collidable].tolist())) > 1:
        found.append("contacts")
    return found


def without_extra_forces(model: mujoco.MjModel) -> mujoco.MjModel:
    """A copy of `model` with air (density, viscosity, wind) and contacts switched off."""
    out = copy.copy(model)
    out.opt.density = 0.0
    out.opt.viscosity = 0.0
    out.opt.wind[:] = 0.0
    out.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    return out


def check_extra_forces(
    model: mujoco.MjModel, layout: ModelLayout, thrusts: np.ndarray, substeps: int
) -> dict:
    """How large the forces the analytic models lack are: the same held thrusts (K, N) on
    `model` as it is and with them switched off, from the model's initial pose."""
    present = extra_forces(model)
    out = {"present": present, "compared_without": bool(present)}
    if not present:
        return out
    runs = []
    for m in (model, without_extra_forces(model)):
        data = mujoco.MjData(m)
        positions, passive, contacts = [], 0.0, 0
        for f in thrusts:
            data.ctrl[list(layout.actuator_ids)] = f
            for _ in range(substeps):
                mujoco.mj_step(m, data)
                va = layout.qvel_adr
                passive = max(passive, float(np.abs(data.qfrc_passive[va : va + 6]).max()))
                contacts = max(contacts, int(data.ncon))
            positions.append(data.qpos[layout.qpos_adr : layout.qpos_adr + 3].copy())
        runs.append((np.array(positions), passive, contacts))
    (on, passive, contacts), (off, _, _) = runs
    out.update(
        {
            "max_pos_effect_m": float(np.linalg.norm(on - off, axis=1).max()),
            "max_passive_force": passive,
            "max_contacts": contacts,
        }
    )
    return out


def check_rigid_body(
    model, params: QuadrotorParams, rng, seconds: float, noise: float, period: float
) -> dict:
    """MuJoCo vs the Newton-Euler model: random rotor commands around hover, open loop."""
    substeps = round(period / params.timestep)
    k = round(seconds / period)
    n = params.n_rotors
    thrusts = params.hover_thrust * (1.0 + noise * rng.uniform(-1.0, 1.0, size=(k, n)))
    initial = QuadState.hover(1, height=1.0)
    result = compare_open_loop(model, RigidBodyModel(params), initial, thrusts, substeps)
    result.pop("series")
    return {"seconds": seconds, "integrator": params.integrator, "noise_frac": noise, **result}


def check_closed_loop(
    model_path: str | Path, task: str = "square", seconds: float | None = None
) -> dict:
    """The static PID flies `task` on MuJoCo, Eq. 1 and the rigid body; differences vs MuJoCo.

    Same controller, same seed, same start: the differences are the models' alone.
    """
    from mjpid.control import CascadePID
    from mjpid.eval.rollout import run_episode
    from mjpid.sim.state import euler_to_quat
    from mjpid.tasks import load

    kwargs = {} if seconds is None else {"time_limit": seconds}
    flown = {}
    for backend in ("mujoco", "eq1", "rigid_body"):
        env = load(task, backend=backend, seed=0, model_path=model_path, **kwargs)
        if backend == "mujoco":  # the analytic models have no air: compare without it
            opt = env.physics.model.opt
            opt.density, opt.viscosity = 0.0, 0.0
            opt.wind[:] = 0.0
        episode = run_episode(env, CascadePID(env.physics.params, dt=env.control_timestep()))
        flown[backend] = episode
    ref = flown["mujoco"].trajectory
    out = {"task": task, "controller": "pid", "seconds": flown["mujoco"].seconds}
    for backend in ("eq1", "rigid_body"):
        traj = flown[backend].trajectory
        n = min(len(traj), len(ref))
        pos = np.linalg.norm(traj.position[:n] - ref.position[:n], axis=1)
        att = attitude_error(euler_to_quat(traj.euler[:n]), euler_to_quat(ref.euler[:n]))
        summary = {
            "max_pos_diff_m": float(pos.max()),
            "max_att_diff_rad": float(att.max()),
            "terminations": [flown["mujoco"].termination, flown[backend].termination],
            "series": {"time_s": ref.time[:n], "pos_diff_m": pos, "att_diff_rad": att},
        }
        if backend == "eq1":  # the documented top-level keys (docs/json.md): MuJoCo vs Eq. 1
            out.update({k: summary[k] for k in ("max_pos_diff_m", "max_att_diff_rad")})
            out["series"] = summary["series"]
        out[backend] = {k: v for k, v in summary.items() if k != "series"}
    return out
