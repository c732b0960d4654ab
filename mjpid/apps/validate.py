"""`mjpid validate`: the MuJoCo multirotor checked against its allocation B, Eq. 1 and a
rigid body.

Each check returns a plain dict (its JSON keys are listed in docs/json.md), and
`assess` marks each one passed or failed against a documented tolerance (`Tolerances`):

- lift: the rotors can lift the vehicle with a margin to control it;
- physics_step: the physics step is a whole fraction of the 100 Hz control period;
- mixer: round trip u -> actuator thrusts -> u on random inputs (and, with b and d, the
  rotor-speed form of Eq. 2);
- actuator_wrench: the generalized force MuJoCo applies (qfrc_actuator) against B f;
- hover: the hover keyframe held open loop, position drift;
- mujoco_vs_rigid_body: open loop under random rotor commands around hover, same
  integrator and step: agreement to integration round-off;
- mujoco_vs_eq1: open loop under an attitude manoeuvre designed on Eq. 1, for a sweep
  of tilt amplitudes: how the small-angle simplification's error grows.

Forces the analytic models lack (air density, viscosity or wind; contacts) are reported
under `extra_forces`: the comparisons run with them switched off, and their size is
measured on the rigid-body input sequence with them on.

Two verdicts. Whether the vehicle file is right is decided by its own checks
(`VEHICLE_CHECKS`: lift, physics step, mixer, actuator wrench, hover, MuJoCo vs rigid
body, the closed-loop flights on MuJoCo and the rigid body); they set the exit status.
Whether the paper's Eq. 1 fits the vehicle (`EQ1_CHECKS`: the open-loop tilt sweep and the
closed-loop square on Eq. 1) is always measured and reported under `eq1`, with the
reasons Eq. 1 departs from this vehicle (`eq1_departures`: off-diagonal inertia,
centre-of-mass offset, tilt amplitude); it fails the command only where Eq. 1 is
claimed to hold: the reference vehicle (an MJCF with `<numeric name="eq1_reference"
data="1"/>`, the bundled quadrotor: a regression test of the paper's model), or when
asked (`require_eq1`, `mjpid validate --require-eq1`).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco

from mjpid.sim.eq1 import Eq1Model
from mjpid.sim.mixer import Mixer
from mjpid.sim.physics import MujocoPhysics
from mjpid.sim.rigid_body import RigidBodyModel
from mjpid.sim.state import QuadState, attitude_error, quat_to_matrix
from mjpid.sim.vehicle import ModelLayout, QuadrotorParams, load_model
from mjpid.tasks.quadrotor import DEFAULT_CONTROL_TIMESTEP

DEFAULT_TILTS_DEG = (2.0, 5.0, 10.0, 20.0, 30.0)
#: The checks of the vehicle file itself: they decide the verdict (and the exit status).
VEHICLE_CHECKS = (
    "lift", "physics_step", "mixer", "actuator_wrench", "hover", "mujoco_vs_rigid_body",
    "closed_loop",
)  # fmt: skip
#: The comparisons with the paper's Eq. 1: part of the verdict only where Eq. 1 is required.
EQ1_CHECKS = ("mujoco_vs_eq1", "closed_loop_eq1")
#: The MJCF custom numeric that marks the reference vehicle (the paper's, where Eq. 1 must
#: hold): `<custom><numeric name="eq1_reference" data="1"/></custom>`.
EQ1_REFERENCE_NAME = "eq1_reference"
#: Relative size (|J_ij| over the smallest diagonal term) above which off-diagonal inertia
#: counts as present; below it is round-off in the MJCF's numbers.
OFF_DIAGONAL_MIN = 1e-9
#: Distance of the centre of mass from the body origin above which it counts, m.
COM_OFFSET_MIN_M = 1e-12
#: The control period every task flies at, s (100 Hz).
CONTROL_PERIOD_S = DEFAULT_CONTROL_TIMESTEP


@dataclass(frozen=True)
class Tolerances:
    """What each check must meet to pass (`mjpid validate` exits 1 when one fails).

    The round-off bounds sit orders of magnitude above what the reference model measures
    (1e-13 to 1e-15) and orders below any modelling error, so they fail on a real mismatch
    (a wrong gear, a missing term) and never on floating-point noise.
    """

    thrust_to_weight_min: float = 1.2
    """lift: all rotors at full thrust over the weight; at 1.2 hover needs 83 % of the
    rotors' range, leaving the rest to steer (the reference model has 2.4)."""
    mixer_roundtrip_max_err: float = 1e-9
    """mixer: round trip u -> actuator thrusts -> u, N and N m."""
    actuator_wrench_max_err: float = 1e-9
    """actuator_wrench: MuJoCo's qfrc_actuator against B f, N and N m."""
    hover_max_drift_m: float = 1e-3
    """hover: drift of the hover keyframe (or B^+ (m g, 0, 0, 0)) over the hover time, m."""
    rigid_body_max_err: float = 1e-9
    """mujoco_vs_rigid_body and closed_loop rigid body: position m and attitude rad; the
    same ODE and integrator, so they agree to round-off."""
    eq1_growth_exponent_min: float = 1.5
    """mujoco_vs_eq1: Eq. 1's error must vanish like tilt^p with p at least this (measured
    2.04 / 1.82): an error that does not shrink with the tilt is a modelling mismatch, not
    the small-angle simplification."""
    closed_loop_eq1_max_pos_diff_m: float = 1e-2
    """closed_loop on the square: MuJoCo vs Eq. 1 under the static PID, m (measured 4.1e-7)."""
    closed_loop_eq1_max_att_diff_rad: float = 1e-2
    """closed_loop on the square: MuJoCo vs Eq. 1, rad (measured 1.6e-6)."""


@dataclass(frozen=True)
class ValidationConfig:
    """Sizes of the validation experiments."""

    seed: int = 0
    """Seed of every random input."""
    samples: int = 1000
    """Random samples for the mixer and actuator-wrench checks."""
    hover_seconds: float = 5.0
    """Length of the open-loop hover, s."""
    rigid_body_seconds: float = 2.0
    """Length of the MuJoCo vs rigid-body comparison, s."""
    rigid_body_noise: float = 0.1
    """Rotor thrust noise around hover, as a fraction of hover thrust."""
    command_period: float = 0.01
    """How long each random rotor command is held, s (the 100 Hz control period)."""
    eq1_seconds: float = 2.0
    """Length of each MuJoCo vs Eq. 1 manoeuvre, s."""
    tilts_deg: tuple[float, ...] = DEFAULT_TILTS_DEG
    """Attitude amplitudes of the Eq. 1 sweep, deg."""
    tolerances: Tolerances = Tolerances()
    """What each check must meet to pass."""


# --------------------------------------------------------------------------------------
# Checks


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


def _compare(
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
    result = _compare(model, RigidBodyModel(params), initial, thrusts, substeps)
    result.pop("series")
    return {"seconds": seconds, "integrator": params.integrator, "noise_frac": noise, **result}


def eq1_manoeuvre(
    params: QuadrotorParams, amplitude: float, seconds: float, period: float
) -> tuple[QuadState, np.ndarray]:
    """Initial state and actuator thrusts (K, N) under which Eq. 1 flies a tilting manoeuvre.

    Euler angles follow phi = A sin(w1 t), theta = A sin(w2 t + 1), psi = A sin(w3 t)
    (w = 2 pi (1.0, 0.7, 0.5) rad/s); the wrench inverts Eq. 1 at each command's
    midpoint, T holds altitude (m g / cos(phi) cos(theta)). Amplitude A in rad.
    """
    w = 2.0 * np.pi * np.array([1.0, 0.7, 0.5])
    phase = np.array([0.0, 1.0, 0.0])
    jx, jy, jz = params.inertia
    m, g = params.mass, params.gravity
    mixer = Mixer(params)

    def path(t):
        eta = amplitude * np.sin(w * t + phase)
        deta = amplitude * w * np.cos(w * t + phase)
        ddeta = -amplitude * w**2 * np.sin(w * t + phase)
        return eta, deta, ddeta

    k = round(seconds / period)
    inputs = np.empty((k, 4))
    for i in range(k):
        eta, deta, ddeta = path((i + 0.5) * period)
        inputs[i, 0] = m * g / (np.cos(eta[0]) * np.cos(eta[1]))
        inputs[i, 1] = jx * (ddeta[0] - deta[1] * deta[2] * (jy - jz) / jx)
        inputs[i, 2] = jy * (ddeta[1] - deta[0] * deta[2] * (jz - jx) / jy)
        inputs[i, 3] = jz * (ddeta[2] - deta[0] * deta[1] * (jx - jy) / jz)
    eta0, deta0, _ = path(0.0)
    initial = QuadState.from_euler([0.0, 0.0, 1.0], [0.0, 0.0, 0.0], eta0, deta0)
    return initial, mixer.thrusts(inputs)


def check_eq1(model, params: QuadrotorParams, seconds: float, period: float, tilts_deg) -> dict:
    """MuJoCo vs Eq. 1 over a sweep of tilt amplitudes; fits err ~ A^p."""
    substeps = round(period / params.timestep)
    eq1 = Eq1Model(params)
    cases = []
    for tilt in tilts_deg:
        initial, thrusts = eq1_manoeuvre(params, np.radians(tilt), seconds, period)
        saturated = bool(np.any(thrusts < params.thrust_min) or np.any(thrusts > params.thrust_max))
        result = _compare(model, eq1, initial, thrusts, substeps)
        cases.append(
            {
                "tilt_amplitude_deg": float(tilt),
                "max_pos_err_m": result["max_pos_err_m"],
                "max_vel_err_m_s": result["max_vel_err_m_s"],
                "max_att_err_rad": result["max_att_err_rad"],
                "saturated": saturated,
                "series": {"time_s": period * np.arange(1, len(thrusts) + 1), **result["series"]},
            }
        )
    amps = np.log([c["tilt_amplitude_deg"] for c in cases])
    fit = {}
    if len(cases) >= 2:
        for key in ("max_pos_err_m", "max_att_err_rad"):
            errs = np.log([max(c[key], 1e-300) for c in cases])
            fit[key] = float(np.polyfit(amps, errs, 1)[0])
    return {"seconds": seconds, "growth_exponent": fit, "cases": cases}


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


def is_eq1_reference(model: mujoco.MjModel) -> bool:
    """Whether the MJCF marks itself the reference vehicle, where Eq. 1 must hold: a custom
    numeric `eq1_reference` with a non-zero value (the bundled quadrotor carries it)."""
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, EQ1_REFERENCE_NAME)
    return bool(i >= 0 and model.numeric_size[i] >= 1 and model.numeric_data[model.numeric_adr[i]])


def eq1_departures(params: QuadrotorParams, eq1: dict) -> list[dict]:
    """How this vehicle departs from what the paper's Eq. 1 assumes, one entry each:
    kind, applies (bool), value and unit, and what it does to the comparison.

    - off_diagonal_inertia: Eq. 1 keeps Jx, Jy, Jz only; products of inertia couple the
      axes in MuJoCo (and the rigid body) but not in Eq. 1, an error that does not shrink
      with the tilt (the growth exponent falls).
    - com_offset: the centre of mass off the body origin; Eq. 1 is written about the
      centre of mass and mjpid's Eq. 1 model moves its state there, so this alone barely
      changes the comparison (under 1 %, tests/test_validate.py measures it).
    - tilt_amplitude: the small-angle simplification (body rates taken as Euler-angle
      rates, the yaw coupling dropped); its error grows with the tilt on every vehicle.
    """
    tensor = np.asarray(params.inertia_tensor, dtype=float)
    off = np.abs(tensor - np.diag(np.diag(tensor))).max()
    relative = off / np.abs(np.diag(tensor)).min()
    com = float(np.linalg.norm(params.com))
    worst = max(eq1["cases"], key=lambda c: c["tilt_amplitude_deg"]) if eq1["cases"] else None
    out = [
        {
            "kind": "off_diagonal_inertia",
            "applies": bool(relative > OFF_DIAGONAL_MIN),
            "value": float(off),
            "unit": "kg m^2",
            "relative": float(relative),
            "effect": "Eq. 1 keeps the diagonal Jx, Jy, Jz only: the products of inertia "
            "couple the axes in MuJoCo and not in Eq. 1, an error that does not shrink with "
            "the tilt",
        },
        {
            "kind": "com_offset",
            "applies": bool(com > COM_OFFSET_MIN_M),
            "value": com,
            "unit": "m",
            "effect": "Eq. 1 is written about the centre of mass and mjpid's Eq. 1 model "
            "moves its state there: by itself it changes the comparison by under 1 %",
        },
    ]
    if worst is not None:
        out.append(
            {
                "kind": "tilt_amplitude",
                "applies": True,
                "value": worst["tilt_amplitude_deg"],
                "unit": "deg",
                "max_pos_err_m": worst["max_pos_err_m"],
                "max_att_err_rad": worst["max_att_err_rad"],
                "effect": "the small-angle simplification (body rates as Euler-angle "
                "rates): its error grows with the tilt on every vehicle",
            }
        )
    return out


def run_validation(
    model_path: str | Path,
    config: ValidationConfig | None = None,
    *,
    closed_loop: bool = True,
    require_eq1: bool = False,
) -> dict:
    """Every check on one model; returns the report dict (with time series).
    require_eq1: let Eq. 1's comparisons decide the verdict on any vehicle (they always
    do on the reference vehicle, `is_eq1_reference`)."""
    config = config or ValidationConfig()
    full_model, params, layout = load_model(model_path)
    present = extra_forces(full_model)
    # The analytic models lack these forces: every comparison runs with them switched off.
    model = without_extra_forces(full_model) if present else full_model
    rng = np.random.default_rng(config.seed)
    substeps = round(config.command_period / params.timestep)
    probe = params.hover_thrust * (
        1.0
        + config.rigid_body_noise
        * np.random.default_rng(config.seed + 1).uniform(
            -1.0,
            1.0,
            size=(round(config.rigid_body_seconds / config.command_period), params.n_rotors),
        )
    )
    report = {
        "model": str(model_path),
        "params": {
            "mass_kg": params.mass,
            "inertia_kg_m2": params.inertia,
            "inertia_tensor_kg_m2": params.inertia_tensor,
            "com_m": params.com,
            "n_rotors": params.n_rotors,
            "allocation": params.allocation,
            "arm_length_m": params.arm_length,
            "thrust_coefficient_N_s2": params.thrust_coefficient,
            "torque_coefficient_N_m_s2": params.torque_coefficient,
            "thrust_max_N": params.thrust_max,
            "omega_max_rad_s": params.omega_max,
            "hover_omega_rad_s": params.hover_omega,
            "thrust_to_weight": params.thrust_to_weight,
            "timestep_s": params.timestep,
            "integrator": params.integrator,
        },
        "extra_forces": check_extra_forces(full_model, layout, probe, substeps),
        "lift": check_lift(params),
        "physics_step": check_physics_step(params),
        "mixer": check_mixer(params, rng, config.samples),
        "actuator_wrench": check_actuator_wrench(model, layout, params, rng, config.samples),
        "hover": check_hover(model, layout, params, config.hover_seconds),
        "mujoco_vs_rigid_body": check_rigid_body(
            model,
            params,
            rng,
            config.rigid_body_seconds,
            config.rigid_body_noise,
            config.command_period,
        ),
        "mujoco_vs_eq1": check_eq1(
            model, params, config.eq1_seconds, config.command_period, config.tilts_deg
        ),
    }
    if closed_loop and not report["physics_step"]["whole"]:
        report["closed_loop"] = {"skipped": "the physics step does not divide the control period"}
    elif closed_loop:
        # The paper's square (the documented keys) and a diagonal 3-D step, whose
        # simultaneous roll and pitch is where Eq. 1's simplification shows.
        report["closed_loop"] = check_closed_loop(model_path, "square")
        report["closed_loop"]["other_tasks"] = [check_closed_loop(model_path, "step")]
    reference = is_eq1_reference(full_model)
    report["eq1"] = {
        "reference_vehicle": reference,
        "required": reference or require_eq1,
        "required_by": "reference vehicle"
        if reference
        else "--require-eq1"
        if require_eq1
        else None,
        "departures": eq1_departures(params, report["mujoco_vs_eq1"]),
    }
    return assess(report, config.tolerances)


def assess(report: dict, tol: Tolerances) -> dict:
    """Add `passed` (and the `tolerance` applied) to each check, and the verdicts.

    report["eq1"] (`required` set by the caller) gets `passed` (Eq. 1 fits: every
    comparison in `EQ1_CHECKS` passed), `failed` (those that did not) and `explained`
    (whether a departure that applies accounts for it). report["passed"] is True when
    every vehicle check passed and, where Eq. 1 is required, Eq. 1's; report["failed"]
    names those that did not.
    """
    rb = report["mujoco_vs_rigid_body"]
    growth = report["mujoco_vs_eq1"]["growth_exponent"]
    verdicts = {
        "lift": (
            report["lift"]["thrust_to_weight"] >= tol.thrust_to_weight_min,
            {"thrust_to_weight_min": tol.thrust_to_weight_min},
        ),
        "physics_step": (report["physics_step"]["whole"], {"whole": True}),
        "mixer": (
            report["mixer"]["roundtrip_max_err"] <= tol.mixer_roundtrip_max_err,
            {"roundtrip_max_err": tol.mixer_roundtrip_max_err},
        ),
        "actuator_wrench": (
            report["actuator_wrench"]["max_err"] <= tol.actuator_wrench_max_err,
            {"max_err": tol.actuator_wrench_max_err},
        ),
        "hover": (
            report["hover"]["max_drift_m"] <= tol.hover_max_drift_m,
            {"max_drift_m": tol.hover_max_drift_m},
        ),
        "mujoco_vs_rigid_body": (
            max(rb["max_pos_err_m"], rb["max_att_err_rad"]) <= tol.rigid_body_max_err,
            {"max_pos_err_m": tol.rigid_body_max_err, "max_att_err_rad": tol.rigid_body_max_err},
        ),
        "mujoco_vs_eq1": (
            bool(growth) and min(growth.values()) >= tol.eq1_growth_exponent_min,
            {"growth_exponent_min": tol.eq1_growth_exponent_min},
        ),
    }
    cl = report.get("closed_loop")
    eq1_verdicts = {"mujoco_vs_eq1": verdicts.pop("mujoco_vs_eq1")}
    if cl is not None:
        flown = "skipped" not in cl
        verdicts["closed_loop"] = (
            flown and _closed_loop_passed(cl, tol),
            {
                "max_pos_diff_m": tol.closed_loop_eq1_max_pos_diff_m,
                "max_att_diff_rad": tol.closed_loop_eq1_max_att_diff_rad,
                "rigid_body_max_diff": tol.rigid_body_max_err,
                "terminations": "time_limit",
            },
        )
        eq1_verdicts["closed_loop_eq1"] = (flown and _closed_loop_eq1_passed(cl, tol), None)
        cl["eq1_passed"] = bool(eq1_verdicts["closed_loop_eq1"][0])
    for name, (passed, tolerance) in {**verdicts, **eq1_verdicts}.items():
        if tolerance is not None:
            report[name]["passed"] = bool(passed)
            report[name]["tolerance"] = tolerance
    eq1 = report.setdefault("eq1", {"required": False, "departures": []})
    eq1["failed"] = [name for name, (passed, _) in eq1_verdicts.items() if not passed]
    eq1["passed"] = not eq1["failed"]
    # What Eq. 1 misses beyond the small-angle simplification (which the growth exponent
    # already separates): only off-diagonal inertia changes the comparison.
    eq1["explained"] = (
        None
        if eq1["passed"]
        else any(d["applies"] and d["kind"] == "off_diagonal_inertia" for d in eq1["departures"])
    )
    failed = [name for name, (passed, _) in verdicts.items() if not passed]
    report["vehicle_passed"] = not failed
    report["failed"] = failed + (eq1["failed"] if eq1["required"] else [])
    report["passed"] = not report["failed"]
    return report


def _flights(cl: dict) -> list[dict]:
    return [cl, *cl.get("other_tasks", [])]


def _closed_loop_passed(cl: dict, tol: Tolerances) -> bool:
    """The vehicle's part: every flight on MuJoCo and the rigid body reached the time limit
    and the two agree to round-off."""
    return all(
        all(t == "time_limit" for t in c["rigid_body"]["terminations"])
        and max(c["rigid_body"]["max_pos_diff_m"], c["rigid_body"]["max_att_diff_rad"])
        <= tol.rigid_body_max_err
        for c in _flights(cl)
    )


def _closed_loop_eq1_passed(cl: dict, tol: Tolerances) -> bool:
    """Eq. 1's part: every flight on Eq. 1 reached the time limit, and it agrees with MuJoCo
    on the square within its tolerance (the diagonal step is reported only)."""
    ended = all(t == "time_limit" for c in _flights(cl) for t in c["eq1"]["terminations"])
    return (
        ended
        and cl["max_pos_diff_m"] <= tol.closed_loop_eq1_max_pos_diff_m
        and cl["max_att_diff_rad"] <= tol.closed_loop_eq1_max_att_diff_rad
    )


def without_series(report: dict) -> dict:
    """A copy of a report without its "series" entries (time series kept for plots)."""
    if isinstance(report, dict):
        return {k: without_series(v) for k, v in report.items() if k != "series"}
    if isinstance(report, list):
        return [without_series(v) for v in report]
    return report


def format_report(report: dict) -> str:
    """The validation report as readable text tables."""
    from mjpid.files import format_table

    p = report["params"]
    com = ", ".join(f"{v:.4g}" for v in p["com_m"])
    if p["thrust_coefficient_N_s2"] is None:
        rotor = "b, d not given: rotor speeds unknown"
        speeds = ""
    else:
        rotor = f"b = {p['thrust_coefficient_N_s2']} N s^2, d = {p['torque_coefficient_N_m_s2']} N m s^2"
        speeds = f"hover {p['hover_omega_rad_s']:.1f} rad/s, max {p['omega_max_rad_s']:.1f} rad/s, "
    lines = [
        f"model: {report['model']}",
        f"  {p['n_rotors']} rotors, m = {p['mass_kg']:.6g} kg, J = {_fmt_inertia(p)} kg m^2, "
        f"centre of mass ({com}) m, mean arm {p['arm_length_m']:.4g} m, {rotor}",
        f"  {speeds}thrust/weight {p['thrust_to_weight']:.2f}, {p['integrator']} at "
        f"{p['timestep_s'] * 1e3:g} ms",
    ]
    extra = report["extra_forces"]
    if extra["present"]:
        lines.append(
            f"  forces the analytic models lack: {', '.join(extra['present'])}; every comparison "
            f"runs without them (their effect on the open-loop run: "
            f"{extra['max_pos_effect_m']:.3g} m, largest passive force "
            f"{extra['max_passive_force']:.3g} N or N m, up to {extra['max_contacts']} contacts)"
        )
    lines.append("")
    mixer, wrench, hover = report["mixer"], report["actuator_wrench"], report["hover"]
    rb, lift, step = report["mujoco_vs_rigid_body"], report["lift"], report["physics_step"]
    rb_input = f"{rb['seconds']:g} s, +-{rb['noise_frac']:.0%} thrust"
    rows = [
        [
            "thrust / weight",
            "all rotors at full thrust",
            lift["thrust_to_weight"],
            f">= {lift['tolerance']['thrust_to_weight_min']:g}",
            "",
            lift,
        ],
        [
            "control steps per physics step",
            f"{step['control_period_s'] * 1e3:g} ms / {step['timestep_s'] * 1e3:g} ms",
            step["steps_per_control_period"],
            "whole",
            "",
            step,
        ],
        [
            "mixer round trip u -> f -> u",
            f"{mixer['samples']} random",
            mixer["roundtrip_max_err"],
            f"<= {mixer['tolerance']['roundtrip_max_err']:g}",
            "N / N m",
            mixer,
        ],
        [
            "actuator wrench vs B f",
            f"{wrench['samples']} random",
            wrench["max_err"],
            f"<= {wrench['tolerance']['max_err']:g}",
            "N / N m",
            wrench,
        ],
        [
            "hover keyframe drift",
            f"{hover['seconds']:g} s open loop",
            hover["max_drift_m"],
            f"<= {hover['tolerance']['max_drift_m']:g}",
            "m",
            hover,
        ],
        [
            "MuJoCo vs rigid body, position",
            rb_input,
            rb["max_pos_err_m"],
            f"<= {rb['tolerance']['max_pos_err_m']:g}",
            "m",
            rb,
        ],
        [
            "MuJoCo vs rigid body, attitude",
            rb_input,
            rb["max_att_err_rad"],
            f"<= {rb['tolerance']['max_att_err_rad']:g}",
            "rad",
            rb,
        ],
    ]
    rows = [[*row[:5], _verdict(row[5])] for row in rows]
    lines.append(format_table(rows, ["check", "input", "value", "tolerance", "unit", "result"]))
    if mixer["printed_yaw_row_at_hover_Nm"] is not None:
        lines.append(
            f"(Eq. 2 as printed would give a yaw torque of "
            f"{mixer['printed_yaw_row_at_hover_Nm']:.4f} N m at hover; the corrected row gives 0.)"
        )
    eq1 = report["mujoco_vs_eq1"]
    lines += ["", f"MuJoCo vs Eq. 1 (open loop, {eq1['seconds']:g} s attitude manoeuvre):"]
    rows = [
        [
            c["tilt_amplitude_deg"],
            c["max_pos_err_m"],
            c["max_att_err_rad"],
            np.degrees(c["max_att_err_rad"]),
        ]
        for c in eq1["cases"]
    ]
    lines.append(
        format_table(rows, ["tilt amplitude, deg", "max pos err, m", "max att err, rad", "deg"])
    )
    if eq1["growth_exponent"]:
        g = eq1["growth_exponent"]
        lines.append(
            f"error grows as amplitude^p: p = {g['max_pos_err_m']:.2f} (position), "
            f"{g['max_att_err_rad']:.2f} (attitude); must be >= "
            f"{eq1['tolerance']['growth_exponent_min']:g}: {_verdict(eq1)}"
        )
    cl = report.get("closed_loop")
    if cl is not None and "skipped" in cl:
        lines += ["", f"closed loop: not flown ({cl['skipped']}): FAIL"]
    elif cl is not None:
        t = cl["tolerance"]
        lines += ["", "closed loop: the static PID flies each task on the three models:"]
        rows = [
            [
                f"'{c['task']}' ({c['seconds']:.0f} s)",
                f"MuJoCo vs {name}",
                c[key]["max_pos_diff_m"],
                c[key]["max_att_diff_rad"],
                " / ".join(c[key]["terminations"]),
            ]
            for c in [cl, *cl.get("other_tasks", [])]
            for key, name in (("eq1", "Eq. 1"), ("rigid_body", "rigid body"))
        ]
        lines.append(
            format_table(
                rows, ["task", "comparison", "max pos diff, m", "max att diff, rad", "ended"]
            )
        )
        lines.append(
            f"vehicle: every MuJoCo and rigid-body flight to the time limit, agreeing to "
            f"<= {t['rigid_body_max_diff']:g}: {_verdict(cl)}; Eq. 1: every flight to the "
            f"time limit, the square <= {t['max_pos_diff_m']:g} m / {t['max_att_diff_rad']:g} "
            f"rad: {'pass' if cl['eq1_passed'] else 'FAIL'}"
        )
    lines += ["", *_eq1_lines(report["eq1"]), "", _summary(report)]
    return "\n".join(lines)


def _eq1_lines(eq1: dict) -> list[str]:
    """Whether Eq. 1 fits this vehicle, why it departs, and whether that decides."""
    if eq1["passed"]:
        head = "Eq. 1 fits this vehicle within its tolerances"
    else:
        head = f"Eq. 1 does not fit this vehicle ({', '.join(eq1['failed'])})"
    lines = [f"{head}. How the vehicle departs from what Eq. 1 assumes:"]
    for d in eq1["departures"]:
        if d["kind"] == "off_diagonal_inertia":
            what = (
                f"off-diagonal inertia: largest |J_ij| {d['value']:.3g} kg m^2 "
                f"({d['relative']:.1%} of the smallest diagonal term)"
                if d["applies"]
                else "off-diagonal inertia: none (diagonal tensor)"
            )
        elif d["kind"] == "com_offset":
            what = (
                f"centre of mass {d['value']:.3g} m off the body origin"
                if d["applies"]
                else "centre of mass: at the body origin"
            )
        else:
            what = (
                f"tilt amplitude: up to {d['value']:g} deg, Eq. 1 off by "
                f"{d['max_pos_err_m']:.3g} m / {d['max_att_err_rad']:.3g} rad there"
            )
        lines.append(f"  - {what}" + (f"; {d['effect']}" if d["applies"] else ""))
    if not eq1["passed"]:
        lines.append(
            "  the off-diagonal inertia accounts for it"
            if eq1["explained"]
            else "  no departure listed accounts for it beyond the small-angle error: a "
            "modelling mismatch"
        )
    if eq1["required"]:
        lines.append(f"Eq. 1 is required here ({eq1['required_by']}): it is part of the verdict.")
    else:
        lines.append(
            "Eq. 1 is not required of this vehicle (not the reference vehicle; "
            "--require-eq1 requires it): reported, not part of the verdict."
        )
    return lines


def _fmt_inertia(p: dict) -> str:
    tensor = np.asarray(p["inertia_tensor_kg_m2"], dtype=float)
    if np.all(tensor == np.diag(np.diag(tensor))):
        return "diag(" + ", ".join(f"{v:.4g}" for v in np.diag(tensor)) + ")"
    return "[" + "; ".join(" ".join(f"{v:.4g}" for v in row) for row in tensor) + "]"


def _verdict(check: dict) -> str:
    return "pass" if check["passed"] else "FAIL"


def _summary(report: dict) -> str:
    if report["passed"] and report["eq1"]["passed"]:
        return "validate: all checks passed"
    if report["passed"]:
        return (
            "validate: the vehicle's checks passed (Eq. 1 does not fit it: "
            f"{', '.join(report['eq1']['failed'])}, reported, not required)"
        )
    return f"validate: FAILED: {', '.join(report['failed'])}"
