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
        "--plot",
        metavar="PATH",
        help="plot reference vs flown x, y, z, roll, pitch, yaw (.png, .pdf or .svg; "
        "no extension: .png)",
    )
    parser.add_argument("--trajectory", metavar="PATH", help="save the flown trajectory (.npz)")


def run(args: argparse.Namespace) -> int:
    from mjpid.apps.evaluate import evaluate, format_metrics, save_trajectory
    from mjpid.files import PLOT_SUFFIXES, check_output_file, write_json, writing

    # Every output is checked before the flight, so a bad path costs no flying.
    json_path = None if args.json is None else check_output_file(args.json, "--json")
    trajectory_path = (
        None
        if args.trajectory is None
        else check_output_file(args.trajectory, "--trajectory", suffixes=(".npz",))
    )
    plot_path = (
        None
        if args.plot is None
        else check_output_file(args.plot, "--plot", suffixes=PLOT_SUFFIXES, default_suffix=".png")
    )
    if args.online:
        import torch

        # Online updates on these tiny nets: one thread is faster than several (as in
        # training and in the matrix workers).
        torch.set_num_threads(1)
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
    print(format_metrics(result))
    if json_path is not None:
        write_json(json_path, result)
        print(f"wrote {json_path}")
    if trajectory_path is not None:
        save_trajectory(trajectory_path, episode)
        print(f"wrote {trajectory_path}")
    if plot_path is not None:
        from mjpid.viz.plots import plot_tracking

        with writing(plot_path):
            plot_tracking(
                {result["controller"]: episode.trajectory}, plot_path, title=_title(result)
            )
        print(f"wrote {plot_path}")
    return 0


def _title(result: dict) -> str:
    return (
        f"{result['controller']} on '{result['task']}' ({result['backend']}): "
        f"RMSE xyz {result['rmse_m']['xyz']:.3f} m"
    )
