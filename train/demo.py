"""The main job (`make demo`): validate the physics, train A3C-PID and A2C-PID briefly on
the square, evaluate them beside the static PID, draw the paper's figures and a video.

    python train/demo.py [--out out/demo] [--episodes 40]

About 7 minutes on the 2-core reference machine (measured 6.6 min; training 2 x 2 min,
validation, evaluation and report 1 min, video 2.5 min). Ends by printing where everything is.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

from mjpid.evaluation import evaluate, save_evaluation
from mjpid.io import write_json
from mjpid.learning.config import TrainConfig
from mjpid.learning.train import config_from_args, train
from mjpid.report import build_report

HERE = Path(__file__).resolve().parent


def step(title: str) -> None:
    print(f"\n== {title}", flush=True)


def mjpid(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "mjpid.cli", *args], check=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/demo"))
    parser.add_argument("--episodes", type=int, default=40, help="training episodes per algorithm")
    parser.add_argument(
        "--video-seconds", type=float, default=50.0, help="length of the video (one lap)"
    )
    args = parser.parse_args()
    out = args.out
    if out.exists() and any(out.iterdir()):
        raise SystemExit(f"{out} is not empty; remove it or pass --out somewhere else")
    t0 = time.perf_counter()

    step("1/6 physics: MuJoCo against Eq. 2, Eq. 1 and the rigid body")
    mjpid("validate", "--json", str(out / "validate.json"), "--plot", str(out / "validate.png"))

    step("2/6 the static PID on the square (MuJoCo and Eq. 1)")
    for backend in ("mujoco", "eq1"):
        result, episode = evaluate("square", "pid", backend)
        save_evaluation(out / "static_pid", f"square_{backend}", result, episode)
        print(f"  static PID on {backend}: RMSE xyz {result['rmse_m']['xyz']:.4f} m")
    write_json(out / "static_pid" / "config.json", {"controller": "pid"})

    runs = {}
    for algo in ("a3c", "a2c"):
        step(f"3/6 training {algo.upper()}-PID: {args.episodes} episodes of the 100 s square")
        config = config_from_args(
            TrainConfig.load(HERE / "configs" / f"{algo}.json"), episodes=args.episodes
        )
        runs[algo] = out / algo
        train(config, runs[algo], command=f"train/demo.py ({algo})")

    step("4/6 evaluating the checkpoints with frozen weights (MuJoCo, and Eq. 1)")
    for algo, run in runs.items():
        for backend in ("mujoco", "eq1"):
            result, episode = evaluate("square", str(run), backend)
            save_evaluation(run, f"square_{backend}", result, episode)
            print(f"  {algo.upper()}-PID on {backend}: RMSE xyz {result['rmse_m']['xyz']:.4f} m")

    step("5/6 report: the paper's figures and the metrics table")
    report = build_report([out / "static_pid", *runs.values()], out / "report")
    print(f"  {report}")

    step("6/6 video of the A3C-PID flying the square")
    video = out / "a3c_square.mp4"
    mjpid(
        "render", "--task", "square", "--controller", str(runs["a3c"]), "--seconds", str(args.video_seconds),
        "--fps", "24", "--width", "640", "--height", "480", "--out", str(video),
    )  # fmt: skip

    print(f"\nDone in {(time.perf_counter() - t0) / 60:.1f} min. Outputs in {out}/:")
    print("  validate.json, validate.png   physics cross-validation")
    print("  report/report.md              metrics table and the paper's figures")
    print(
        "  a3c/, a2c/, static_pid/       run folders (config, metrics.jsonl, checkpoint.pt, eval/)"
    )
    print(f"  {video.name}               the video")


if __name__ == "__main__":
    main()
