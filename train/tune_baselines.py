"""Reproducible tuning of the field's non-learned references: `se3`, `indi`, `se3_l1`.

The same rules as the static PID (`train/tune_static_pid.py`):

1. Every loop is a pole-placement design on a unit double integrator
   (`mjpid.control.gains.LoopDesign`); the attitude loops are PD (KR = w^2, KW = 2 zeta w,
   zeta 0.9, yaw bandwidth half the roll/pitch one); the z loop is fixed at the static
   PID's bandwidth (5 rad/s), damping 1.0; tilt limit 25 deg, vertical clamp 10 m/s^2
   (the PID's).
2. A small grid per controller (below), in this order, each building on the last:
   se3:    x/y bandwidth x z integral ratio x roll/pitch bandwidth (x/y damping 1.0,
           integral ratio 0.1; attitude integral ratio 0.25 as the PID's; integral
           bands 0.3 m x/y, 0.15 m z, 1 rad attitude: wide enough for the standing
           errors a 60 % payload or a 40 % weak rotor leave before the integral acts);
   indi:   x/y bandwidth x the synchronised filter's time constant, on se3's attitude
           loops, with a PD position loop (no integral: INDI is what removes a steady
           force);
   se3_l1: the low-pass cutoffs (thrust and moments together), on se3's chosen
           design, predictor pole a_s = -5 1/s.
   (Kept this small to run in minutes on a shared 2-core machine.)
3. Each candidate flies one lap (50 s) of the paper's square on MuJoCo under each of the
   static PID's tuning scenarios (`tune_static_pid.SCENARIOS`).
4. Keep candidates that finish every scenario, with nominal max overshoot <= 5 % and
   <= 1 % saturated steps; the score is the mean headline cost over the scenarios; among
   the candidates within 5 % of the best, pick the least nominal control effort. The
   static PID's third constraint, a nominal 3-D RMSE no worse than `pid_band`'s, is
   reported, not imposed: the square's RMSE is set by how fast the 2 m waypoint jumps
   are flown, i.e. by the tilt limit, and these controllers limit the tilt of the
   thrust vector (25 deg in all) where the PID limits roll and pitch separately (up to
   ~35 deg on a diagonal): no gain of theirs can meet it (every se3 candidate flew
   0.393-0.400 m against pid_band's 0.390 m).
5. Write mjpid/configs/<controller>.json with the numbers and how they were found.

Run: python train/tune_baselines.py [--controllers se3,indi,se3_l1] [--workers W] [--quick]
Nine candidates, 63 laps: about 8 minutes on two free cores (--quick: one candidate each, 10 s laps, into
--out-dir, to check the script runs).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import multiprocessing
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from tune_static_pid import (
    LAP_SECONDS,
    MAX_OVERSHOOT_PCT,
    MAX_SATURATION,
    SCENARIOS,
    SCORE_TOLERANCE,
)

from mjpid.control import CascadeDesign
from mjpid.control.gains import BAND_PID_CONFIG, LoopDesign
from mjpid.control.indi import INDIController
from mjpid.control.l1 import SE3L1Controller
from mjpid.control.se3 import GeometricDesign, SE3Controller
from mjpid.eval.metrics import episode_metrics
from mjpid.eval.rollout import run_episode
from mjpid.paths import PACKAGE_DIR
from mjpid.tasks import load

SE3_XY_BANDWIDTHS = (2.5, 3.0)  # rad/s
SE3_Z_INTEGRAL_RATIOS = (0.1, 0.25)
SE3_ATTITUDE_BANDWIDTHS = (12.0,)  # rad/s (the static PID's)
INDI_XY_BANDWIDTHS = (3.0,)  # rad/s
INDI_FILTER_TIME_CONSTANTS = (0.05, 0.1, 0.2)  # s
L1_PREDICTOR_POLE = -5.0  # 1/s
L1_THRUST_CUTOFFS = (5.0, 20.0)  # rad/s
L1_MOMENT_CUTOFFS = (5.0, 20.0)  # rad/s
XY_INTEGRAL_BAND = 0.3  # m
Z_INTEGRAL_BAND = 0.15  # m (a 60 % payload's standing error, 0.10 m, is inside)
ATTITUDE_INTEGRAL_BAND = 1.0  # rad (a 40 % weak rotor's standing error, 0.14 rad, too)


def geometric_design(
    w_xy: float, z_ratio: float, w_att: float, *, integral: bool = True
) -> GeometricDesign:
    xy_ratio, att_ratio = (0.1, 0.25) if integral else (0.0, 0.0)
    z_ratio = z_ratio if integral else 0.0
    return GeometricDesign(
        xy=LoopDesign(w_xy, 1.0, xy_ratio, integral_limit=1.0, integral_band=XY_INTEGRAL_BAND),
        z=LoopDesign(5.0, 1.0, z_ratio, integral_limit=1.0, integral_band=Z_INTEGRAL_BAND),
        roll_pitch=LoopDesign(
            w_att, 0.9, att_ratio, integral_limit=0.2, integral_band=ATTITUDE_INTEGRAL_BAND
        ),
        yaw=LoopDesign(
            w_att / 2.0, 0.9, att_ratio, integral_limit=0.5, integral_band=ATTITUDE_INTEGRAL_BAND
        ),
        max_tilt_deg=25.0,
        max_vertical_accel=10.0,
    )


def build(kind: str, candidate: tuple, base: GeometricDesign | None):
    """(params, dt) -> controller for one grid point."""
    if kind == "se3":
        d = geometric_design(*candidate)
        return lambda p, dt: SE3Controller(p, d, dt)
    if kind == "indi":
        w_xy, tau = candidate
        d = geometric_design(w_xy, 0.0, base.roll_pitch.bandwidth, integral=False)
        return lambda p, dt: INDIController(p, d, dt, filter_time_constant=tau)
    thrust, moment = candidate
    return lambda p, dt: SE3L1Controller(
        p,
        dt,
        design=base,
        predictor_pole=L1_PREDICTOR_POLE,
        thrust_cutoff=thrust,
        moment_cutoff=moment,
    )


def fly(factory, scenario: str, seconds: float) -> dict:
    env = load("square", backend="mujoco", seed=0, time_limit=seconds, scenario=scenario)
    controller = factory(env.physics.params, env.control_timestep())
    episode = run_episode(env, controller)
    return episode_metrics(
        episode, env.task.reference, env.physics.params.hover_thrust, env.task.scenario.events
    )


def _run(job: tuple) -> dict:
    """One (candidate, scenario) lap: the pool's unit of work (balanced over workers)."""
    kind, candidate, base, seconds, scenario = job
    return fly(build(kind, candidate, base), scenario, seconds)


def _judge(candidate: tuple, runs: dict) -> tuple:
    nominal = runs["nominal"]
    ok = (
        not any(m["terminated"] for m in runs.values())
        and (nominal["step_response"]["max_overshoot_pct"] or 0.0) <= MAX_OVERSHOOT_PCT
        and nominal["saturation_frac"] <= MAX_SATURATION
    )
    score = sum(m["headline_cost_m"] for m in runs.values()) / len(runs)
    return ok, score, candidate, runs


GRIDS = {
    "se3": (
        ("w_xy", "z_integral_ratio", "w_att"),
        list(itertools.product(SE3_XY_BANDWIDTHS, SE3_Z_INTEGRAL_RATIOS, SE3_ATTITUDE_BANDWIDTHS)),
    ),
    "indi": (
        ("w_xy", "filter_tau"),
        list(itertools.product(INDI_XY_BANDWIDTHS, INDI_FILTER_TIME_CONSTANTS)),
    ),
    "se3_l1": (
        ("thrust_cutoff", "moment_cutoff"),
        list(zip(L1_THRUST_CUTOFFS, L1_MOMENT_CUTOFFS, strict=True)),
    ),
}


def tune(kind: str, base, pool, seconds: float, scenarios, band_lap: float, quick: bool):
    names, grid = GRIDS[kind]
    if quick:
        grid = grid[:1]
    results = []
    jobs = [(kind, c, base, seconds, s) for c in grid for s in scenarios]
    flown = iter(pool.map(_run, jobs))
    for i, c in enumerate(grid, 1):
        ok, score, candidate, runs = _judge(c, {s: next(flown) for s in scenarios})
        n = runs["nominal"]
        results.append((ok, score, candidate, runs))
        label = " ".join(f"{k}={v:<5}" for k, v in zip(names, candidate, strict=True))
        print(
            f"[{kind} {i:2d}/{len(grid)}] {label} score={score:.4f} m  "
            f"nominal rmse={n['rmse_m']['xyz']:.4f} m "
            f"overshoot={n['step_response']['max_overshoot_pct'] or 0:.1f}%  "
            f"sat={100 * n['saturation_frac']:.2f}%  {'ok' if ok else '-'}",
            flush=True,
        )
    feasible = [r for r in results if r[0]]
    if not feasible:
        raise SystemExit(f"{kind}: no candidate met the constraints")
    best = min(r[1] for r in feasible)
    near = [r for r in feasible if r[1] <= (1.0 + SCORE_TOLERANCE) * best]
    _, score, candidate, runs = min(near, key=lambda r: r[3]["nominal"]["control_effort"])
    grid_text = "(" + ", ".join(names) + ") = " + ", ".join(str(c) for c in grid)
    source = (
        f"train/tune_baselines.py: candidates {grid_text} on one {seconds:g} s lap of 'square' on "
        f"MuJoCo under {', '.join(scenarios)}; constraints: every scenario flown, nominal "
        f"max overshoot <= {MAX_OVERSHOOT_PCT:g}%, saturation <= {100 * MAX_SATURATION:g}%; "
        f"{len(feasible)}/{len(grid)} "
        f"feasible, best score (mean headline cost) {best:.4f} m; chose the least nominal "
        f"control effort ({runs['nominal']['control_effort']:.4f} N) within "
        f"{100 * SCORE_TOLERANCE:g}% of it: "
        + ", ".join(f"{k} {v}" for k, v in zip(names, candidate, strict=True))
        + f", score {score:.4f} m, nominal max overshoot "
        f"{runs['nominal']['step_response']['max_overshoot_pct'] or 0:.1f}%, nominal RMSE "
        f"xyz {runs['nominal']['rmse_m']['xyz']:.4f} m (pid_band's {band_lap:.4f} m: not a "
        f"constraint here, module doc)."
    )
    return candidate, source


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controllers", default="se3,indi,se3_l1")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--out-dir", type=Path, default=PACKAGE_DIR / "configs")
    parser.add_argument("--quick", action="store_true", help="one candidate each, 10 s laps")
    args = parser.parse_args()
    if args.workers < 1:
        raise SystemExit("--workers must be >= 1")
    kinds = [k for k in args.controllers.split(",") if k]
    unknown = [k for k in kinds if k not in GRIDS]
    if unknown:
        raise SystemExit(f"unknown controller {unknown[0]}; choose from {', '.join(GRIDS)}")
    seconds = 10.0 if args.quick else LAP_SECONDS
    scenarios = SCENARIOS[:2] if args.quick else SCENARIOS
    args.out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    band = CascadeDesign.load(BAND_PID_CONFIG)
    env = load("square", backend="mujoco", seed=0, time_limit=seconds)
    from mjpid.control import CascadePID

    band_lap = episode_metrics(
        run_episode(env, CascadePID(env.physics.params, band, dt=env.control_timestep())),
        env.task.reference,
        env.physics.params.hover_thrust,
    )["rmse_m"]["xyz"]
    se3_path = args.out_dir / "se3.json"
    with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
        for kind in kinds:
            base = None
            if kind != "se3":
                base = GeometricDesign.from_dict(json.loads(se3_path.read_text()))
            candidate, source = tune(kind, base, pool, seconds, scenarios, band_lap, args.quick)
            if kind == "se3":
                data = dataclasses.replace(geometric_design(*candidate), source=source).to_dict()
            elif kind == "indi":
                w_xy, tau = candidate
                design = geometric_design(w_xy, 0.0, base.roll_pitch.bandwidth, integral=False)
                data = {
                    "design": design.to_dict(),
                    "filter_time_constant": tau,
                    "source": source,
                }
            else:
                thrust, moment = candidate
                data = {
                    "design": dataclasses.replace(base, source="").to_dict(),
                    "l1": {
                        "predictor_pole": L1_PREDICTOR_POLE,
                        "thrust_cutoff": thrust,
                        "moment_cutoff": moment,
                    },
                    "source": source,
                }
            out = args.out_dir / f"{kind}.json"
            out.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")
            print(f"-> {out} ({time.time() - t0:.0f} s)\n{source}\n", flush=True)


if __name__ == "__main__":
    main()
