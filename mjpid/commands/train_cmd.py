"""`mjpid train --algo a3c|a2c --workers W --episodes E --task square --objective paper|tracking|return|horizon
--seed S --out DIR [--config FILE] [--resume]`."""

from __future__ import annotations

import argparse
import shlex
import sys

from mjpid.commands import add_scenario_argument, parse_seed


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--algo", choices=("a3c", "a2c"), help="training algorithm (default: a3c)")
    parser.add_argument(
        "--workers", type=int, help="A3C worker processes / A2C lockstep environments (default: 2)"
    )
    parser.add_argument(
        "--episodes", type=int, help="total episodes over all workers (default: 10)"
    )
    parser.add_argument("--task", help="task to train on (default: square)")
    parser.add_argument(
        "--seconds",
        type=float,
        dest="episode_seconds",
        help="episode length, s (default: the task's)",
    )
    parser.add_argument("--backend", help="plant: mujoco, eq1 or rigid_body (default: mujoco)")
    parser.add_argument("--model", help="plant MJCF (default: the bundled scene)")
    add_scenario_argument(parser, default=None)
    parser.add_argument(
        "--objective",
        choices=("paper", "tracking", "return", "horizon"),
        help="learning objective (default: tracking)",
    )
    parser.add_argument(
        "--gain-bounds",
        type=float,
        nargs=2,
        metavar=("LO", "HI"),
        help="each tuned gain stays within K^s x (LO, HI), 0 < LO < 1 < HI "
        "(default: 0.5 1.5; the wide variant is 0.25 3)",
    )
    parser.add_argument(
        "--tuner-inputs",
        choices=("paper", "plant"),
        help="the tuner's inputs: the paper's 7, or plus the identifier residual and the "
        "feed-forward per axis (default: paper)",
    )
    parser.add_argument(
        "--feedforward",
        choices=("none", "identifier"),
        help="identifier-driven disturbance feed-forward (default: none)",
    )
    parser.add_argument(
        "--identifier-prior",
        choices=("none", "nominal"),
        help="identification net: learned from scratch, or a correction to the nominal "
        "plant (default: none)",
    )
    parser.add_argument(
        "--outer-agents",
        action="store_true",
        default=None,
        help="six SISO agents: x and y tune the outer loop's position gains too "
        "(default: four, the outer loop static)",
    )
    parser.add_argument("--seed", type=parse_seed, help="base seed (default: 0)")
    parser.add_argument(
        "--rollout",
        type=int,
        dest="rollout_length",
        help="control steps per update, L (default: 50)",
    )
    parser.add_argument(
        "--checkpoint-every", type=int, help="episodes between checkpoints (default: 5)"
    )
    parser.add_argument(
        "--config", metavar="FILE", help="JSON config (TrainConfig fields); flags override it"
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="run folder")
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in DIR from its checkpoint, with its saved config "
        "(flags may change --episodes and --checkpoint-every)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress line")


def run(args: argparse.Namespace) -> int:
    from mjpid.io import check_output_dir
    from mjpid.learning.config import TrainConfig, worker_warning
    from mjpid.learning.train import Interrupted, config_from_args, saved_config, train

    if args.config:
        base = TrainConfig.load(args.config)
    elif args.resume:  # the flags need not be repeated; ones that disagree are refused
        base = saved_config(args.out)
    else:
        base = TrainConfig()
    config = config_from_args(
        base,
        algo=args.algo,
        workers=args.workers,
        episodes=args.episodes,
        task=args.task,
        episode_seconds=args.episode_seconds,
        backend=args.backend,
        model=args.model,
        scenario=args.scenario,
        seed=args.seed,
        checkpoint_every=args.checkpoint_every,
        objective=args.objective,
        rollout_length=args.rollout_length,
        gain_bounds=None if args.gain_bounds is None else tuple(args.gain_bounds),
        tuner_inputs=args.tuner_inputs,
        feedforward=args.feedforward,
        identifier_prior=args.identifier_prior,
        outer_agents=args.outer_agents,
    )
    check_output_dir(args.out)
    warning = worker_warning(config)
    if warning:
        print(f"mjpid train: warning: {warning}", file=sys.stderr, flush=True)
    command = "mjpid " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    try:
        state = train(
            config, args.out, resume=args.resume, progress=not args.quiet, command=command
        )
    except Interrupted as exc:
        print(f"mjpid train: {exc}", file=sys.stderr)
        return exc.exit_code
    print(
        f"trained {state.episodes} episodes ({state.updates} updates, {state.sim_seconds:.0f} s simulated) "
        f"-> {args.out}/checkpoint.pt; fly it with: mjpid eval --controller {args.out}"
    )
    return 0
