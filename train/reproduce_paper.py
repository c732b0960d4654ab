"""Reproduce the paper's comparison on MuJoCo: A3C-PID (2 workers) against A2C-PID (one
agent) on the square, for both readings of the objective, over several seeds, next to
the static PID it starts from.

    python train/reproduce_paper.py                 # the default below: about 25 min
    python train/reproduce_paper.py --episodes 6 --seeds 0 --out runs/quick   # ~3 min
    python train/reproduce_paper.py --engine ray [--address ADDR]  # the runs as Ray tasks

What it does, top to bottom:

1. Static PID baseline: one 100 s episode of the square on MuJoCo and on Eq. 1.
2. For each objective (paper, tracking) and seed: train A3C (train/configs/a3c.json) and
   A2C (train/configs/a2c.json) with the same episode budget, each into its own run
   folder (config.json, metrics.jsonl, checkpoint.pt): one after another, or with
   `--engine ray` all at once as Ray tasks (A2C runs come out bit for bit the same).
3. Evaluate every checkpoint with frozen weights on the square (deterministic start),
   on MuJoCo and on Eq. 1 (the same checkpoint, the analytic model), and a static PID
   that holds the learned controller's mean gains fixed (does the adaptation itself
   matter, or only where the gains end up?).
4. Write OUT/summary.json and print the table; `mjpid report OUT --out OUT/report`
   then draws the paper's figures.

Expected run time on the 2-core reference machine with the defaults (30 episodes of
100 s, 3 seeds, 2 objectives): A3C 2 workers ~40 s and A2C ~75 s per run, 12 runs,
plus ~2 min of evaluation: about 25 minutes. A3C is not bit-for-bit reproducible (its
workers interleave as the OS schedules them); A2C and every evaluation are.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from mjpid.apps.evaluate import evaluate, save_evaluation
from mjpid.control import CascadePID
from mjpid.errors import MjpidError
from mjpid.files import format_table, one_writer, write_json
from mjpid.learning.config import TrainConfig
from mjpid.learning.ray_engine import check_engine, session
from mjpid.learning.run_folder import RunFolder, read_metrics_log
from mjpid.learning.train import RunJob, config_from_args, train_runs

HERE = Path(__file__).resolve().parent
BACKENDS = ("mujoco", "eq1")


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description="A3C-PID vs A2C-PID vs static PID on the square")
    p.add_argument("--episodes", type=int, default=30, help="episodes per run (default: 30)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument(
        "--objectives", nargs="+", default=["paper", "tracking"], choices=["paper", "tracking"]
    )
    p.add_argument("--algos", nargs="+", default=["a3c", "a2c"], choices=["a3c", "a2c"])
    p.add_argument("--out", type=Path, default=Path("runs/paper"))
    p.add_argument("--resume", action="store_true", help="continue runs already in OUT")
    p.add_argument(
        "--engine",
        choices=["mp", "ray"],
        default="mp",
        help="train the runs one after another (mp) or as Ray tasks (ray) (default: mp)",
    )
    p.add_argument("--address", help="Ray cluster to join (with --engine ray; default: local)")
    return p.parse_args(argv)


def evaluate_into(folder: Path, controller, label: str) -> dict:
    """Fly the square on each backend with frozen weights; save metrics and trajectories."""
    out = {}
    for backend in BACKENDS:
        result, episode = evaluate("square", controller, backend, seed=0)
        save_evaluation(folder, f"square_{backend}", result, episode)
        out[backend] = result
        print(
            f"  {label:32s} {backend:7s} RMSE xyz {result['rmse_m']['xyz']:.4f} m  ({result['termination']})"
        )
    return out


def held_gains_controller(run: Path):
    """A static PID with the learned controller's mean gains over its MuJoCo evaluation."""
    gains = np.load(run / "eval" / "square_mujoco.npz")["gains"].mean(axis=0)

    def build(params, dt):
        return CascadePID(params, dt=dt, axis_gains=gains, label="pid, learned gains held")

    return build, gains


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        check_engine(args.engine, args.address)
        with session(args.engine, args.address):
            _main(args)
    except MjpidError as exc:
        print(f"train/reproduce_paper.py: error: {exc}", file=sys.stderr)
        return 2
    return 0


def _main(args) -> None:
    with one_writer(args.out, "train/reproduce_paper.py"):
        _study(args)


def _study(args) -> None:
    t0 = time.perf_counter()
    rows, summary = [], {"episodes": args.episodes, "seeds": args.seeds, "runs": []}

    print("static PID")
    static = evaluate_into(args.out / "static_pid", "pid", "static PID")
    write_json(args.out / "static_pid" / "config.json", {"controller": "pid"})
    summary["static_pid"] = {b: static[b]["rmse_m"] | static[b]["rmse_rad"] for b in BACKENDS}

    planned = []  # (name, run folder, config, job or None when it is trained already)
    for objective in args.objectives:
        for seed in args.seeds:
            for algo in args.algos:
                name = f"{algo}_{objective}_s{seed}"
                run = args.out / name
                base = TrainConfig.load(HERE / "configs" / f"{algo}.json")
                config = config_from_args(
                    base, episodes=args.episodes, seed=seed, objective=objective
                )
                # Finished by its checkpoint (config.json records the episodes asked for,
                # not those done: a stopped run is resumed, not taken for finished).
                status = RunFolder(run).status(config) if args.resume else "new"
                resume, done = status == "unfinished", status == "finished"
                job = None
                if not done:
                    command = f"train/reproduce_paper.py ({name})"
                    job = RunJob(config, run, resume, command, progress=args.engine == "mp")
                planned.append((name, run, config, job))
    jobs = [job for *_, job in planned if job is not None]
    names = [name for name, *_, job in planned if job is not None]
    print(f"training {len(jobs)} run(s) ({'as Ray tasks' if args.engine == 'ray' else 'in turn'})")
    for name, job in zip(names, jobs, strict=True):
        print(f"  {name}: {job.config.episodes} episodes with {job.config.workers} worker(s)")
    figures = train_runs(
        jobs,
        engine=args.engine,
        on_done=lambda k, f: print(
            f"  {names[k]}: trained ({f['updates']} updates, {f['session_wall_s']:.0f} s)",
            flush=True,
        ),
    )
    walls = {name: f["session_wall_s"] for name, f in zip(names, figures, strict=True)}

    for name, run, config, _ in planned:
        algo, objective, seed = config.algo, config.agent.objective, config.seed
        wall = walls.get(name, 0.0)
        learned = evaluate_into(run, str(run), name)
        held, gains = held_gains_controller(run)
        held_result, held_episode = evaluate("square", held, "mujoco", seed=0)
        save_evaluation(run, "square_mujoco_held_gains", held_result, held_episode)
        lines = read_metrics_log(run / "metrics.jsonl")
        sim = sum(m["charts/sim_seconds"] for m in lines)
        entry = {
            "name": name,
            "algo": algo,
            "objective": objective,
            "seed": seed,
            "workers": config.workers,
            "episodes": len(lines),
            "updates": lines[-1]["charts/updates_total"],
            "train_wall_s": lines[-1]["charts/elapsed_s"],
            "train_realtime_factor": sim / lines[-1]["charts/elapsed_s"],
            "train_realtime_factor_per_worker": float(
                np.mean([m["charts/realtime_factor"] for m in lines])
            ),
            "session_wall_s": wall,
            "rmse": {b: learned[b]["rmse_m"] | learned[b]["rmse_rad"] for b in BACKENDS},
            "held_gains_rmse": held_result["rmse_m"] | held_result["rmse_rad"],
            "mean_gains": gains.tolist(),
            "terminations": {b: learned[b]["termination"] for b in BACKENDS},
        }
        summary["runs"].append(entry)
        rows.append(
            [
                name,
                learned["mujoco"]["rmse_m"]["x"],
                learned["mujoco"]["rmse_m"]["y"],
                learned["mujoco"]["rmse_m"]["z"],
                learned["mujoco"]["rmse_m"]["xyz"],
                learned["eq1"]["rmse_m"]["xyz"],
                held_result["rmse_m"]["xyz"],
                entry["train_realtime_factor"],
                entry["train_realtime_factor_per_worker"],
            ]
        )
        write_json(args.out / "summary.json", summary)

    s = static["mujoco"]["rmse_m"]
    rows.insert(
        0,
        [
            "static PID",
            s["x"],
            s["y"],
            s["z"],
            s["xyz"],
            static["eq1"]["rmse_m"]["xyz"],
            s["xyz"],
            None,
            None,
        ],
    )
    headers = [
        "run",
        "x (m)",
        "y (m)",
        "z (m)",
        "xyz (m)",
        "xyz on Eq. 1",
        "xyz, gains held",
        "RTF total",
        "RTF/worker",
    ]
    print("\nRMSE on the square (frozen weights, 100 s, deterministic start):")
    print(format_table([[r if r is not None else "-" for r in row] for row in rows], headers))
    print(f"\n{time.perf_counter() - t0:.0f} s; summary in {args.out / 'summary.json'}")
    print(f"figures: mjpid report {args.out} --out {args.out}/report")


if __name__ == "__main__":
    sys.exit(main())
