"""`mjpid validate`: the MuJoCo multirotor checked against its allocation B, Eq. 1 and a
rigid body. This module runs the checks and assesses them (`run_validation`, `assess`,
`Tolerances`); the checks themselves are in `validate_checks` (the vehicle's) and
`validate_eq1` (the paper's Eq. 1), the text report in `validate_report`.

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

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mjpid.apps.validate_checks import (
    check_actuator_wrench,
    check_closed_loop,
    check_extra_forces,
    check_hover,
    check_lift,
    check_mixer,
    check_physics_step,
    check_rigid_body,
    extra_forces,
    without_extra_forces,
)
from mjpid.apps.validate_eq1 import check_eq1, eq1_departures, is_eq1_reference
from mjpid.sim.vehicle import load_model

DEFAULT_TILTS_DEG = (2.0, 5.0, 10.0, 20.0, 30.0)
#: The checks of the vehicle file itself: they decide the verdict (and the exit status).
VEHICLE_CHECKS = (
    "lift", "physics_step", "mixer", "actuator_wrench", "hover", "mujoco_vs_rigid_body",
    "closed_loop",
)  # fmt: skip
#: The comparisons with the paper's Eq. 1: part of the verdict only where Eq. 1 is required.
EQ1_CHECKS = ("mujoco_vs_eq1", "closed_loop_eq1")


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
