"""`mjpid eval --task T --controller C [--backend B] [--seed S] [--seconds S] [--json PATH] [--plot PATH]`."""

from __future__ import annotations

import argparse

from mjpid.commands import add_flight_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_flight_arguments(parser)
    parser.add_argument("--seconds", type=float, help="episode length, s (default: the task's)")
    parser.add_argument(
        "--online", action="store_true", help="learned controllers keep learning during the episode"
    )
    parser.add_argument("--json", metavar="PATH", help="write the metrics as JSON")
    parser.add_argument(
        "--plot", metavar="PATH", help="plot reference vs flown x, y, z, roll, pitch, yaw (PNG)"
    )
    parser.add_argument("--trajectory", metavar="PATH", help="save the flown trajectory (.npz)")


def run(args: argparse.Namespace) -> int:
    from mjpid.evaluation import evaluate, render_metrics, save_trajectory
    from mjpid.io import write_json

    result, episode = evaluate(
        task=args.task,
        controller=args.controller,
        backend=args.backend,
        seed=args.seed,
        seconds=args.seconds,
        model_path=args.model,
        random_init=args.random_init,
        online=args.online,
        scenario=args.scenario,
    )
    print(render_metrics(result))
    if args.json:
        write_json(args.json, result)
        print(f"wrote {args.json}")
    if args.trajectory:
        save_trajectory(args.trajectory, episode)
        print(f"wrote {args.trajectory}")
    if args.plot:
        from mjpid.plots import plot_tracking

        plot_tracking({result["controller"]: episode.trajectory}, args.plot, title=_title(result))
        print(f"wrote {args.plot}")
    return 0


def _title(result: dict) -> str:
    return (
        f"{result['controller']} on '{result['task']}' ({result['backend']}): "
        f"RMSE xyz {result['rmse_m']['xyz']:.3f} m"
    )
