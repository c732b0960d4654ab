"""The text report of `mjpid validate`: an assessed validation report (`run_validation`'s
dict) written as the lines the command prints.
"""

from __future__ import annotations

import numpy as np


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
