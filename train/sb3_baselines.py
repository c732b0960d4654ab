"""Stable-Baselines3 baselines on the mjpid Gymnasium environments, trained, saved with
SB3's own `save`, and flown through `mjpid eval --controller sb3:PATH`.

    python train/sb3_baselines.py --out runs/sb3 [--only ppo_gains ...] [--steps-scale 1] [--envs E]

Baselines (SB3 default hyperparameters, one environment, CPU, one torch thread; with
--envs E > 1, E environments of one process on the batched plant, SB3's VecEnv over
the native vector environment, `mjpid.gym.sb3_vec`: PPO's rollouts are then n_steps x E):

- ppo_gains: PPO on mjpid/GainTuning-v0, the square, random initial states;
- sac_gains: SAC on the same;
- ppo_gains_randomized: PPO on GainTuning-v0 with scenario "randomized" (needs the
  scenario layer of `mjpid.tasks`; refused with a one-line error where it is absent);
- ppo_thrust: PPO on mjpid/RotorThrust-v0 (end to end, no PID).

Each is trained for its budget of environment steps (BASELINES; --steps-scale scales
them), then flown once on the nominal square (seed 0, nominal start, 100 s, frozen) as
docs/gym.md's table is. Writes OUT/NAME.zip, OUT/NAME.eval.json and OUT/summary.json
(training cost: environment steps and wall time). Needs `pip install 'mjpid[sb3]'`.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import gymnasium
import torch

import mjpid.gym  # noqa: F401  (registers the environments)
from mjpid.apps.evaluate import evaluate
from mjpid.control import CascadeDesign
from mjpid.errors import MjpidError
from mjpid.files import one_writer, write_json
from mjpid.gym.sb3 import save_model, stable_baselines3, training_logger

#: name -> (algorithm, env id, env kwargs, environment steps). Budgets fit a few minutes
#: each on the 2-core reference machine.
BASELINES = {
    "ppo_gains": ("ppo", "mjpid/GainTuning-v0", {"random_init": True}, 100_000),
    "sac_gains": ("sac", "mjpid/GainTuning-v0", {"random_init": True}, 20_000),
    "ppo_gains_randomized": (
        "ppo",
        "mjpid/GainTuning-v0",
        {"random_init": True, "scenario": "randomized"},
        100_000,
    ),
    "ppo_thrust": ("ppo", "mjpid/RotorThrust-v0", {"random_init": True}, 100_000),
}


def train_baseline(
    name: str, out: Path, *, steps: int, seed: int = 0, eval_task: str = "square", envs: int = 1
) -> dict:
    """Train one baseline for `steps` environment steps (over `envs` environments), save
    it, fly it; its summary."""
    sb3 = stable_baselines3()
    algo, env_id, env_kwargs, _ = BASELINES[name]
    if envs > 1:
        from mjpid.gym.sb3_vec import make_sb3_vec_env

        env = make_sb3_vec_env(env_id, envs, **env_kwargs)
    else:
        env = gymnasium.make(env_id, **env_kwargs)
    cls = getattr(sb3, algo.upper())
    model = cls("MlpPolicy", env, seed=seed, device="cpu", verbose=0)
    model.set_logger(training_logger(out / f"{name}_log"))  # SB3's metrics, progress.csv
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - t0
    env.close()
    training = {"env_steps": int(model.num_timesteps), "wall_s": wall, "seed": seed}
    if envs > 1:  # one environment: the keys as before
        training["envs"] = envs
    meta = {"env_id": env_id, "env_kwargs": env_kwargs, "algo": algo, "training": training}
    if env_id.endswith(
        "GainTuning-v0"
    ):  # the K^s the multipliers scale, so it flies the same later
        meta["static_pid"] = CascadeDesign.load().to_dict()
    path = save_model(model, out / name, meta)
    result, _ = evaluate(task=eval_task, controller=f"sb3:{path}", seed=0)
    result["training"] = training
    write_json(out / f"{name}.eval.json", result)
    return {"name": name, "model": str(path), **training, "rmse_xyz_m": result["rmse_m"]["xyz"]}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/sb3"))
    parser.add_argument("--only", nargs="+", choices=list(BASELINES), help="baselines to train")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--steps-scale", type=float, default=1.0, help="multiply every budget (e.g. 0.05 to try)"
    )
    parser.add_argument(
        "--envs", type=int, default=1, help="environments per baseline (batched plant if > 1)"
    )
    args = parser.parse_args(argv)
    if args.envs < 1:
        print(f"sb3_baselines: error: --envs must be >= 1, got {args.envs}", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    summary = []
    try:
        with one_writer(args.out, "train/sb3_baselines.py"):
            return _train_all(args, summary)
    except MjpidError as exc:
        print(f"sb3_baselines: error: {exc}", file=sys.stderr)
        return 2


def _train_all(args, summary: list) -> int:
    try:
        for name in args.only or list(BASELINES):
            steps = max(1, round(BASELINES[name][3] * args.steps_scale))
            print(f"== {name}: {steps:,} environment steps", flush=True)
            s = train_baseline(name, args.out, steps=steps, seed=args.seed, envs=args.envs)
            print(
                f"   {s['wall_s']:.0f} s, RMSE 3-D on the square {s['rmse_xyz_m']:.3f} m",
                flush=True,
            )
            summary.append(s)
    finally:
        if summary:
            write_json(args.out / "summary.json", summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
