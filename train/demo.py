"""The main job (`make demo`): validate the physics, train A3C-PID and A2C-PID briefly on
the square, evaluate them beside the static PID, draw the paper's figures, show one
adaptation result (a +60 % payload picked up mid-flight: static pid, pid_dob, the shipped
converged checkpoint, the trained A3C-PID frozen and learning online) and a video.

    python train/demo.py [--out out/demo] [--episodes 32]

About 5.6 minutes on the 2-core reference machine (measured in a fresh clone, quiet
machine, 2026-12-23, each step printing its time: physics check 64 s, static PID 17 s,
training A3C 49 s and A2C 94 s on the batched plant, frozen evaluations 57 s, report
7 s, payload pick-up 11 s, video 37 s; 7.5 min before it for `make setup` and `make
test`). Ends by printing where everything is.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

from mjpid.apps.controllers import CONTROLLER_NAMES, is_named
from mjpid.apps.evaluate import evaluate, save_evaluation
from mjpid.errors import MjpidError
from mjpid.files import LOCK_NAME, format_table, one_writer, write_json
from mjpid.learning.config import TrainConfig
from mjpid.learning.train import config_from_args, train
from mjpid.viz.report import build_report

HERE = Path(__file__).resolve().parent
#: The shipped learned checkpoint (package data, mjpid/checkpoints) flown beside the static
#: PID: the converged study's best run on validation (docs/robustness/converged.md), A2C
#: over 16 environments with the validation guard, its tuner also setting the
#: feed-forward gain; its best validation at 800,000 steps.
SHIPPED = "converged_return_ff_scheduled_guarded"
#: The adaptation result: a +60 % payload picked up at 30 s of the square, 45 s flown.
ADAPTATION_SCENARIO, ADAPTATION_SECONDS = "payload_60_step", 45.0


class Steps:
    """Prints each step's title, and how long the one before it took."""

    def __init__(self):
        self.started: float | None = None

    def __call__(self, title: str) -> None:
        now = time.perf_counter()
        if self.started is not None:
            print(f"   ({now - self.started:.0f} s)", flush=True)
        self.started = now
        print(f"\n== {title}", flush=True)


def mjpid(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "mjpid.cli", *args], check=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/demo"))
    parser.add_argument(
        "--episodes",
        type=int,
        default=32,
        help="training episodes per algorithm (32: two claims of E by each A3C worker, four "
        "lockstep rounds of A2C; no core waits on a last part-round)",
    )
    parser.add_argument(
        "--envs",
        type=int,
        default=8,
        help="environments per worker on the batched plant (A3C: 2 workers x E; A2C: E lockstep)",
    )
    parser.add_argument(
        "--shipped",
        default=SHIPPED,
        help="the shipped checkpoint flown beside the static PID (default: %(default)s)",
    )
    parser.add_argument(
        "--video-seconds", type=float, default=50.0, help="flight in the video, s (one lap)"
    )
    parser.add_argument(
        "--video-speed", type=float, default=4.0, help="time-lapse factor of the video"
    )
    args = parser.parse_args()
    out = args.out
    try:
        with one_writer(out, "train/demo.py"):  # one demo per folder at a time
            if any(p.name != LOCK_NAME for p in out.iterdir()):
                raise SystemExit(f"{out} is not empty; remove it or pass --out somewhere else")
            demo(args, out)
    except MjpidError as exc:
        raise SystemExit(f"train/demo.py: error: {exc}") from None


def demo(args: argparse.Namespace, out: Path) -> None:
    t0 = time.perf_counter()
    step = Steps()

    step("1/7 physics: MuJoCo against Eq. 2, Eq. 1 and the rigid body")
    mjpid("validate", "--json", str(out / "validate.json"), "--plot", str(out / "validate.png"))

    step("2/7 the static PID on the square (MuJoCo and Eq. 1)")
    for backend in ("mujoco", "eq1"):
        result, episode = evaluate("square", "pid", backend)
        save_evaluation(out / "static_pid", f"square_{backend}", result, episode)
        print(f"  static PID on {backend}: RMSE xyz {result['rmse_m']['xyz']:.4f} m")
    write_json(out / "static_pid" / "config.json", {"controller": "pid"})

    runs = {}
    for algo in ("a3c", "a2c"):
        step(
            f"3/7 training {algo.upper()}-PID: {args.episodes} episodes of the 100 s square, "
            f"{args.envs} environments per worker"
        )
        config = config_from_args(
            TrainConfig.load(HERE / "configs" / f"{algo}.json"),
            episodes=args.episodes,
            envs=args.envs,
        )
        runs[algo] = out / algo
        train(config, runs[algo], command=f"train/demo.py ({algo})")

    step("4/7 evaluating the checkpoints with frozen weights (MuJoCo, and Eq. 1)")
    for algo, run in runs.items():
        for backend in ("mujoco", "eq1"):
            result, episode = evaluate("square", str(run), backend)
            save_evaluation(run, f"square_{backend}", result, episode)
            print(f"  {algo.upper()}-PID on {backend}: RMSE xyz {result['rmse_m']['xyz']:.4f} m")
    result, _ = evaluate("square", args.shipped, "mujoco")
    write_json(out / "shipped" / "square_mujoco.json", {"controller": args.shipped, **result})
    print(
        f"  shipped {args.shipped} on mujoco: RMSE xyz {result['rmse_m']['xyz']:.4f} m "
        "(trained to its best on validation, docs/convergence.md)"
    )

    step("5/7 report: the paper's figures and the metrics table")
    report = build_report([out / "static_pid", *runs.values()], out / "report")
    print(f"  {report}")

    step(f"6/7 adaptation: {ADAPTATION_SCENARIO} (+60 % payload picked up at 30 s), MuJoCo")
    adaptation(out / "adaptation", runs["a3c"], args.shipped)

    step(f"7/7 video of the A3C-PID flying the square ({args.video_speed:g}x time-lapse)")
    video = out / "a3c_square.mp4"
    mjpid(
        "render", "--task", "square", "--controller", str(runs["a3c"]), "--seconds", str(args.video_seconds),
        "--speed", str(args.video_speed), "--fps", "20", "--width", "480", "--height", "360",
        "--out", str(video),
    )  # fmt: skip

    step("done")
    print(f"Done in {(time.perf_counter() - t0) / 60:.1f} min. Outputs in {out}/:")
    print("  validate.json, validate.png   physics cross-validation")
    print("  report/report.md              metrics table and the paper's figures")
    print("  adaptation/adaptation.md      the payload pick-up: peak deviation and recovery")
    print(
        "  a3c/, a2c/, static_pid/       run folders (config, metrics.jsonl, checkpoint.pt, eval/)"
    )
    print("  shipped/                      the shipped checkpoint on the square")
    print(f"  {video.name}               the video")


def adaptation(folder: Path, a3c_run: Path, shipped: str) -> None:
    """Fly the payload pick-up with the static PID, the disturbance observer, the shipped
    checkpoint and the trained A3C-PID (frozen and online); print and save peak deviation
    and recovery."""
    flown = [("static pid", "pid", False), ("pid_dob", "pid_dob", False)]
    flown += [(f"shipped {shipped}", shipped, False)]
    flown += [("A3C-PID, frozen", str(a3c_run), False), ("A3C-PID, online", str(a3c_run), True)]
    rows, results = [], {}
    for label, controller, online in flown:
        if not is_named(controller) and not Path(controller).exists():
            print(f"  {label}: not in this checkout (controllers: {', '.join(CONTROLLER_NAMES)})")
            continue
        result, episode = evaluate(
            "square", controller, "mujoco", seconds=ADAPTATION_SECONDS, online=online,
            scenario=ADAPTATION_SCENARIO,
        )  # fmt: skip
        name = label.replace(" ", "_").replace(",", "")
        save_evaluation(folder, name, result, episode)
        # No event entry: the flight ended before the pick-up.
        event = result["events"][0] if result["events"] else {}
        results[label] = {
            "peak_deviation_m": event.get("peak_deviation_m"),
            "recovery_s": event.get("recovery_s"),
            "headline_cost_m": result["headline_cost_m"],
            "termination": result["termination"],
        }
        peak, rec = event.get("peak_deviation_m"), event.get("recovery_s")
        rows.append(
            [
                label,
                "–" if peak is None else f"{peak:.3f}",
                "not back" if rec is None else f"{rec:.2f}",
                f"{result['headline_cost_m']:.4f} ({result['termination']})",
            ]
        )
    table = format_table(
        rows, ["controller", "peak deviation (m)", "back within 5 cm (s)", "headline cost (m)"]
    )
    print(table)
    write_json(folder / "adaptation.json", {"scenario": ADAPTATION_SCENARIO, "results": results})
    (folder / "adaptation.md").write_text(
        f"{ADAPTATION_SCENARIO}, square, MuJoCo, {ADAPTATION_SECONDS:g} s, nominal start\n\n"
        f"```\n{table}\n```\n"
    )


if __name__ == "__main__":
    main()
