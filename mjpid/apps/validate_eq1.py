"""The comparison of the MuJoCo vehicle with the paper's Eq. 1, behind `mjpid validate`: the
open-loop tilt sweep (`check_eq1`), whether the vehicle is the reference one where Eq. 1 must
hold (`is_eq1_reference`), and the reasons Eq. 1 departs from it (`eq1_departures`).
"""

from __future__ import annotations

import mujoco
import numpy as np

from mjpid.apps.validate_checks import compare_open_loop
from mjpid.sim.eq1 import Eq1Model
from mjpid.sim.mixer import Mixer
from mjpid.sim.state import QuadState
from mjpid.sim.vehicle import QuadrotorParams

#: The MJCF custom numeric that marks the reference vehicle (the paper's, where Eq. 1 must
#: hold): `<custom><numeric name="eq1_reference" data="1"/></custom>`.
EQ1_REFERENCE_NAME = "eq1_reference"
#: Relative size (|J_ij| over the smallest diagonal term) above which off-diagonal inertia
#: counts as present; below it is round-off in the MJCF's numbers.
OFF_DIAGONAL_MIN = 1e-9
#: Distance of the centre of mass from the body origin above which it counts, m.
COM_OFFSET_MIN_M = 1e-12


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
        result = compare_open_loop(model, eq1, initial, thrusts, substeps)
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
