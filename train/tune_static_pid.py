"""Reproducible static-PID tuning: a grid search over loop bandwidths on the Eq. 1 model.

Procedure (what `mjpid/configs/static_pid.json` records):

1. Every loop is designed by pole placement around a unit double integrator
   (`mjpid.control.gains.LoopDesign`): damping 0.9 for all loops, integral poles at
   0.1 w (x/y) and 0.25 w (z, attitude), yaw bandwidth half the roll/pitch bandwidth;
   integral separation bands 0.2 m (x/y), 0.1 m (z), 0.05 rad (roll/pitch), 0.1 rad (yaw).
2. Grid over the three bandwidths that matter: x/y position, altitude, roll/pitch.
3. Each candidate flies one lap (50 s) of the paper's square on the Eq. 1 backend (the
   paper's model, not the MuJoCo plant it will be evaluated on).
4. Keep candidates with max overshoot <= 10% at every corner, <= 1% saturated steps and
   no crash. Among those within 2% of the lowest 3-D position RMSE, pick the one with
   the least control effort: the gentlest design that tracks (nearly) as well as the
   most aggressive one, since past the tilt limit more bandwidth buys little.
5. Check the winner on MuJoCo (the full 100 s episode) and write the config.

Run: python train/tune_static_pid.py [--out mjpid/configs/static_pid.json]
About 3 minutes on a 2-core machine.
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path

from mjpid.control import CascadeDesign, CascadePID, LoopDesign
from mjpid.control.gains import STATIC_PID_CONFIG
from mjpid.metrics import episode_metrics, run_episode
from mjpid.tasks import load

XY_BANDWIDTHS = (1.0, 1.5, 2.0, 2.5, 3.0)  # rad/s
Z_BANDWIDTHS = (2.0, 3.0, 4.0, 5.0)  # rad/s
ATTITUDE_BANDWIDTHS = (8.0, 12.0, 16.0)  # rad/s
MAX_OVERSHOOT_PCT = 10.0
MAX_SATURATION = 0.01
RMSE_TOLERANCE = 0.02  # within 2% of the best RMSE
LAP_SECONDS = 50.0


def design(w_xy: float, w_z: float, w_att: float, source: str = "") -> CascadeDesign:
    return CascadeDesign(
        xy=LoopDesign(w_xy, damping=0.9, integral_ratio=0.1, integral_limit=1.0, integral_band=0.2),
        z=LoopDesign(w_z, damping=0.9, integral_ratio=0.25, integral_limit=0.5, integral_band=0.1),
        roll_pitch=LoopDesign(
            w_att, damping=0.9, integral_ratio=0.25, integral_limit=0.2, integral_band=0.05
        ),
        yaw=LoopDesign(
            w_att / 2.0, damping=0.9, integral_ratio=0.25, integral_limit=0.5, integral_band=0.1
        ),
        max_tilt_deg=25.0,
        max_vertical_accel=6.0,
        min_tilt_cos=0.5,
        source=source,
    )


def fly(cascade: CascadeDesign, backend: str, seconds: float) -> dict:
    env = load("square", backend=backend, seed=0, time_limit=seconds)
    controller = CascadePID(env.physics.params, cascade, dt=env.control_timestep())
    episode = run_episode(env, controller)
    return episode_metrics(episode, env.task.reference, env.physics.params.hover_thrust)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=STATIC_PID_CONFIG)
    args = parser.parse_args()

    t0 = time.time()
    results = []
    grid = list(itertools.product(XY_BANDWIDTHS, Z_BANDWIDTHS, ATTITUDE_BANDWIDTHS))
    for i, (w_xy, w_z, w_att) in enumerate(grid, 1):
        m = fly(design(w_xy, w_z, w_att), "eq1", LAP_SECONDS)
        ok = (
            not m["crashed"]
            and m["step_response"]["max_overshoot_pct"] <= MAX_OVERSHOOT_PCT
            and m["saturation_frac"] <= MAX_SATURATION
        )
        results.append((ok, m["rmse_m"]["xyz"], (w_xy, w_z, w_att), m))
        print(
            f"[{i:2d}/{len(grid)}] w_xy={w_xy:<5} w_z={w_z:<4} w_att={w_att:<5} "
            f"rmse_xyz={m['rmse_m']['xyz']:.4f} m  overshoot={m['step_response']['max_overshoot_pct']:.1f}%  "
            f"sat={100 * m['saturation_frac']:.2f}%  {'ok' if ok else '-'}"
        )
    feasible = [r for r in results if r[0]]
    if not feasible:
        raise SystemExit("no candidate met the overshoot and saturation limits")
    best = min(r[1] for r in feasible)
    near = [r for r in feasible if r[1] <= (1.0 + RMSE_TOLERANCE) * best]
    _, rmse, (w_xy, w_z, w_att), chosen_m = min(near, key=lambda r: r[3]["control_effort"])
    check = fly(design(w_xy, w_z, w_att), "mujoco", 2 * LAP_SECONDS)
    source = (
        f"train/tune_static_pid.py: grid w_xy {list(XY_BANDWIDTHS)}, w_z {list(Z_BANDWIDTHS)}, "
        f"w_att {list(ATTITUDE_BANDWIDTHS)} rad/s (damping 0.9, yaw w = w_att / 2) on one 50 s lap of "
        f"'square' on the Eq. 1 backend; constraint max overshoot <= {MAX_OVERSHOOT_PCT:g}%, "
        f"saturation <= {100 * MAX_SATURATION:g}%; {len(feasible)}/{len(grid)} feasible, best RMSE xyz "
        f"{best:.4f} m; chose the least control effort ({chosen_m['control_effort']:.4f} N) within "
        f"{100 * RMSE_TOLERANCE:g}% of it: RMSE xyz {rmse:.4f} m. "
        f"On MuJoCo, 100 s: RMSE xyz {check['rmse_m']['xyz']:.4f} m, "
        f"max overshoot {check['step_response']['max_overshoot_pct']:.1f}%."
    )
    chosen = design(w_xy, w_z, w_att, source)
    args.out.write_text(json.dumps(chosen.to_dict(), indent=2) + "\n")
    print(f"\nchose w_xy={w_xy}, w_z={w_z}, w_att={w_att} -> {args.out} ({time.time() - t0:.0f} s)")
    print(source)


if __name__ == "__main__":
    main()
