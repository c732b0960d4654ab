"""Reproducible static-PID tuning: a grid search over loop bandwidths, disturbances included.

Procedure (what `mjpid/configs/static_pid.json` records):

1. Every loop is designed by pole placement around a unit double integrator
   (`mjpid.control.gains.LoopDesign`): damping 0.9 for all loops, integral poles at
   0.1 w (x/y) and 0.25 w (z, attitude), yaw bandwidth half the roll/pitch bandwidth;
   the 2-DOF form (`integral_mode="back_calculation"`: setpoint weighting with a
   reference prefilter, back-calculation anti-windup), a 10 m/s^2 vertical clamp.
2. Grid over the three bandwidths that matter (x/y position, altitude, roll/pitch) and
   whether the roll/pitch loops weight their setpoints.
3. Each candidate flies one lap (50 s) of the paper's square on MuJoCo under each of
   SCENARIOS (the nominal plant, the disturbances it must reject, and a slow motor with
   a late sensor, which bounds the attitude bandwidth; the events of payload_60_step and
   rotor_loss_60 fall at 30 s, inside the lap).
4. Keep candidates that finish every scenario, with max overshoot <= 5 %, <= 1 %
   saturated steps and a 3-D RMSE no worse than `pid_band`'s on the nominal plant. The score is the mean headline cost (position
   RMSE without the first 3 s after each waypoint jump) over the scenarios; among the
   candidates within 5 % of the best score, pick the one with the least nominal control
   effort: the gentlest design that rejects (nearly) as well as the most aggressive one.
5. Check the winner on the full 100 s episode and write the config.

Run: python train/tune_static_pid.py [--out mjpid/configs/static_pid.json] [--workers W]
About 8 minutes on a 2-core machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import multiprocessing
import os
import time
from pathlib import Path

from mjpid.control import CascadeDesign, CascadePID, LoopDesign
from mjpid.control.gains import BAND_PID_CONFIG, STATIC_PID_CONFIG
from mjpid.eval.metrics import episode_metrics
from mjpid.eval.rollout import run_episode
from mjpid.files import write_text
from mjpid.tasks import load

XY_BANDWIDTHS = (2.5, 3.0, 3.5)  # rad/s
Z_BANDWIDTHS = (3.0, 4.0, 5.0)  # rad/s
ATTITUDE_BANDWIDTHS = (12.0, 16.0, 20.0)  # rad/s
ATTITUDE_WEIGHTING = (True, False)
SCENARIOS = (
    "nominal",
    "payload_60",
    "payload_60_step",
    "rotor_loss_60",
    "wind_dryden",
    "motor_lag+sensor_noise",  # 50 ms motor lag and 10 ms of latency: the phase margin
    "inertia_200",  # half the attitude loops' gain: the cascade's margin
)
MAX_OVERSHOOT_PCT = 5.0
MAX_SATURATION = 0.01
SCORE_TOLERANCE = 0.05  # within 5% of the best score
LAP_SECONDS = 50.0


def design(
    w_xy: float, w_z: float, w_att: float, attitude_weighting: bool = True, source: str = ""
) -> CascadeDesign:
    return CascadeDesign(
        xy=LoopDesign(w_xy, damping=0.9, integral_ratio=0.1, integral_limit=1.0),
        z=LoopDesign(w_z, damping=0.9, integral_ratio=0.25, integral_limit=1.0),
        roll_pitch=LoopDesign(w_att, damping=0.9, integral_ratio=0.25, integral_limit=0.2),
        yaw=LoopDesign(w_att / 2.0, damping=0.9, integral_ratio=0.25, integral_limit=0.5),
        max_tilt_deg=25.0,
        max_vertical_accel=10.0,
        min_tilt_cos=0.5,
        integral_mode="back_calculation",
        attitude_weighting=attitude_weighting,
        source=source,
    )


def fly(cascade: CascadeDesign, scenario: str, seconds: float, backend: str = "mujoco") -> dict:
    env = load("square", backend=backend, seed=0, time_limit=seconds, scenario=scenario)
    controller = CascadePID(env.physics.params, cascade, dt=env.control_timestep())
    episode = run_episode(env, controller)
    return episode_metrics(
        episode, env.task.reference, env.physics.params.hover_thrust, env.task.scenario.events
    )


def _candidate(bandwidths: tuple) -> tuple:
    runs = {s: fly(design(*bandwidths), s, LAP_SECONDS) for s in SCENARIOS}
    nominal = runs["nominal"]
    ok = (
        not any(m["terminated"] for m in runs.values())
        and nominal["step_response"]["max_overshoot_pct"] <= MAX_OVERSHOOT_PCT
        and nominal["saturation_frac"] <= MAX_SATURATION
    )
    score = sum(m["headline_cost_m"] for m in runs.values()) / len(runs)
    return ok, score, bandwidths, runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=STATIC_PID_CONFIG)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()

    t0 = time.time()
    grid = list(
        itertools.product(XY_BANDWIDTHS, Z_BANDWIDTHS, ATTITUDE_BANDWIDTHS, ATTITUDE_WEIGHTING)
    )
    band_lap = fly(CascadeDesign.load(BAND_PID_CONFIG), "nominal", LAP_SECONDS)["rmse_m"]["xyz"]
    results = []
    with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
        for i, r in enumerate(pool.imap(_candidate, grid), 1):
            ok, score, (w_xy, w_z, w_att, weighted), runs = r
            n = runs["nominal"]
            ok = ok and n["rmse_m"]["xyz"] <= band_lap
            r = (ok, *r[1:])
            results.append(r)
            print(
                f"[{i:2d}/{len(grid)}] w_xy={w_xy:<4} w_z={w_z:<4} w_att={w_att:<5} "
                f"att_weighting={'on ' if weighted else 'off'} "
                f"score={score:.4f} m  nominal rmse={n['rmse_m']['xyz']:.4f} m "
                f"overshoot={n['step_response']['max_overshoot_pct']:.1f}%  "
                f"sat={100 * n['saturation_frac']:.2f}%  {'ok' if ok else '-'}",
                flush=True,
            )
    feasible = [r for r in results if r[0]]
    if not feasible:
        raise SystemExit("no candidate met the constraints")
    best = min(r[1] for r in feasible)
    near = [r for r in feasible if r[1] <= (1.0 + SCORE_TOLERANCE) * best]
    _, score, (w_xy, w_z, w_att, weighted), runs = min(
        near, key=lambda r: r[3]["nominal"]["control_effort"]
    )
    chosen = design(w_xy, w_z, w_att, weighted)
    check = {s: fly(chosen, s, 2 * LAP_SECONDS) for s in ("nominal", "payload_30")}
    source = (
        f"train/tune_static_pid.py: 2-DOF PID (back-calculation, setpoint weighting), grid "
        f"w_xy {list(XY_BANDWIDTHS)}, w_z {list(Z_BANDWIDTHS)}, w_att {list(ATTITUDE_BANDWIDTHS)} "
        f"rad/s (damping 0.9, yaw w = w_att / 2), attitude setpoint weighting on/off, on one "
        f"50 s lap of 'square' on MuJoCo under {', '.join(SCENARIOS)}; constraints: every "
        f"scenario flown, nominal max overshoot <= {MAX_OVERSHOOT_PCT:g}%, saturation <= "
        f"{100 * MAX_SATURATION:g}%, nominal RMSE xyz <= pid_band's ({band_lap:.4f} m); "
        f"{len(feasible)}/{len(grid)} feasible, best score (mean headline cost) {best:.4f} m; "
        f"chose the least nominal control effort ({runs['nominal']['control_effort']:.4f} N) "
        f"within {100 * SCORE_TOLERANCE:g}% of it: score {score:.4f} m. On MuJoCo, 100 s: "
        f"RMSE xyz {check['nominal']['rmse_m']['xyz']:.4f} m, max overshoot "
        f"{check['nominal']['step_response']['max_overshoot_pct']:.1f}%, payload_30 z "
        f"steady-state error {check['payload_30']['steady_state_error_m']['z']:+.4f} m."
    )
    chosen = dataclasses.replace(chosen, source=source).to_dict()
    for loop in ("xy", "z", "roll_pitch", "yaw"):
        del chosen[loop]["integral_band"]  # unused by the 2-DOF form (and inf is not JSON)
    write_text(args.out, json.dumps(chosen, indent=2, allow_nan=False) + "\n")  # never half
    print(
        f"\nchose w_xy={w_xy}, w_z={w_z}, w_att={w_att}, attitude weighting {weighted} -> "
        f"{args.out} ({time.time() - t0:.0f} s)"
    )
    print(source)


if __name__ == "__main__":
    main()
