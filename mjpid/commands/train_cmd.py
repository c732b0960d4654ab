"""`mjpid train --algo a3c|a2c --workers W --episodes E --task square --objective paper|tracking|return|horizon
--seed S --out DIR [--outer-agents] [--config FILE] [--resume] [--engine mp|ray [--address ADDR]]`."""

from __future__ import annotations

import argparse
import shlex
import sys

from mjpid.commands import add_scenario_argument, parse_seed
from mjpid.learning.bounds import DEFAULT_BOUNDS, WIDE_BOUNDS
from mjpid.learning.config import (
    ALGOS,
    ENGINES,
    FEEDFORWARDS,
    IDENTIFIER_PRIORS,
    OBJECTIVES,
    TUNER_INPUT_SETS,
    AgentConfig,
    TrainConfig,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--algo", choices=ALGOS, help=f"training algorithm (default: {TrainConfig.algo})"
    )
    parser.add_argument(
        "--workers",
        type=int,
        help=f"A3C worker processes / A2C lockstep environments (default: {TrainConfig.workers})",
    )
    parser.add_argument(
        "--envs",
        type=int,
        help="environments per worker, stepped together on one batched plant (A2C: W x E "
        "lockstep environments; A3C: each worker's updates over its E, either engine; "
        f"default: {TrainConfig.envs})",
    )
    parser.add_argument(
        "--episodes",
        type=int,
        help=f"total episodes over all workers (default: {TrainConfig.episodes})",
    )
    parser.add_argument("--task", help=f"task to train on: {{tasks}} (default: {TrainConfig.task})")
    parser.add_argument(
        "--seconds",
        type=float,
        dest="episode_seconds",
        help="episode length, s (default: the task's)",
    )
    parser.add_argument("--backend", help=f"plant: {{backends}} (default: {TrainConfig.backend})")
    parser.add_argument(
        "--model",
        help="plant MJCF: a scene, or a vehicle alone, flown in the arena (default: the "
        "bundled scene)",
    )
    add_scenario_argument(parser, default=None)
    parser.add_argument(
        "--objective",
        choices=OBJECTIVES,
        help=f"learning objective (default: {AgentConfig.objective})",
    )
    parser.add_argument(
        "--gain-bounds",
        type=float,
        nargs=2,
        metavar=("LO", "HI"),
        help="each tuned gain stays within K^s x (LO, HI), 0 < LO < 1 < HI "
        f"(default: {' '.join(f'{v:g}' for v in DEFAULT_BOUNDS)}; the wide variant is "
        f"{' '.join(f'{v:g}' for v in WIDE_BOUNDS)})",
    )
    parser.add_argument(
        "--tuner-inputs",
        choices=TUNER_INPUT_SETS,
        help="the tuner's inputs: the paper's 7, or plus the identifier residual and the "
        f"feed-forward per axis (default: {AgentConfig.tuner_inputs})",
    )
    parser.add_argument(
        "--feedforward",
        choices=FEEDFORWARDS,
        help=f"identifier-driven disturbance feed-forward (default: {AgentConfig.feedforward})",
    )
    parser.add_argument(
        "--identifier-prior",
        choices=IDENTIFIER_PRIORS,
        help="identification net: learned from scratch, or a correction to the nominal "
        f"plant (default: {AgentConfig.identifier_prior})",
    )
    parser.add_argument(
        "--outer-agents",
        action="store_true",
        default=None,
        help="six SISO agents: x and y tune the outer loop's position gains too "
        "(default: four, the outer loop static)",
    )
    parser.add_argument("--seed", type=parse_seed, help=f"base seed (default: {TrainConfig.seed})")
    parser.add_argument(
        "--rollout",
        type=int,
        dest="rollout_length",
        help=f"control steps per update, L (default: {AgentConfig.rollout_length})",
    )
    parser.add_argument(
        "--checkpoint-every",
        type=int,
        help=f"episodes between checkpoints (default: {TrainConfig.checkpoint_every})",
    )
    parser.add_argument(
        "--validate-every",
        type=int,
        metavar="STEPS",
        help="control steps between validation flights of the frozen weights, kept in "
        "DIR/best.pt when best (default: 0, none; docs/convergence.md)",
    )
    parser.add_argument(
        "--plateau-min-steps",
        type=int,
        metavar="STEPS",
        help="stop at the validation plateau from this many steps on (default: 0, never)",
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
    parser.add_argument(
        "--engine",
        choices=ENGINES,
        default="mp",
        help="where A3C's workers run: processes of this machine (mp), or Ray actors placed "
        "by Ray's scheduler, one CPU each (ray; needs mjpid[ray]) (default: %(default)s)",
    )
    parser.add_argument(
        "--address",
        metavar="ADDR",
        help="Ray cluster to join (host:port of `ray start --head`, or 'auto'); "
        "default: a local Ray instance (with --engine ray)",
    )
    parser.add_argument(
        "--tensorboard",
        action="store_true",
        help="also write the metrics as TensorBoard scalars in DIR/tensorboard "
        "(needs: pip install 'mjpid[tensorboard]'; then tensorboard --logdir DIR)",
    )
    parser.add_argument(
        "--max-restarts",
        type=int,
        default=3,
        help="--engine ray: lost worker actors replaced (from the current global weights) "
        "before the run stops (default: %(default)s)",
    )


def run(args: argparse.Namespace) -> int:
    from mjpid.files import check_output_dir
    from mjpid.learning.config import TrainConfig, worker_warning
    from mjpid.learning.ray_engine import check_engine
    from mjpid.learning.train import Interrupted, config_from_args, saved_config, train

    check_engine(args.engine, args.address)  # before anything is read: Ray may be missing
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
        envs=args.envs,
        episodes=args.episodes,
        task=args.task,
        episode_seconds=args.episode_seconds,
        backend=args.backend,
        model=args.model,
        scenario=args.scenario,
        seed=args.seed,
        checkpoint_every=args.checkpoint_every,
        validate_every=args.validate_every,
        plateau_min_steps=args.plateau_min_steps,
        objective=args.objective,
        rollout_length=args.rollout_length,
        gain_bounds=None if args.gain_bounds is None else tuple(args.gain_bounds),
        tuner_inputs=args.tuner_inputs,
        feedforward=args.feedforward,
        identifier_prior=args.identifier_prior,
        outer_agents=args.outer_agents,
    )
    check_output_dir(args.out)
    check_engine(args.engine, args.address, config.algo)
    # A cluster's scheduler places Ray workers; a local instance shares this machine's cores.
    on_this_machine = args.engine == "mp" or args.address is None
    warning = worker_warning(config) if on_this_machine else None
    if warning:
        print(f"mjpid train: warning: {warning}", file=sys.stderr, flush=True)
    command = "mjpid " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    try:
        state = train(
            config,
            args.out,
            resume=args.resume,
            progress=not args.quiet,
            command=command,
            engine=args.engine,
            address=args.address,
            max_restarts=args.max_restarts,
            tensorboard=args.tensorboard,
        )
    except Interrupted as exc:
        print(f"mjpid train: {exc}", file=sys.stderr)
        return exc.exit_code
    reason = getattr(state, "stop_reason", None) or ""
    if reason.startswith("plateau"):
        print(f"mjpid train: stopped at the {reason}", file=sys.stderr)
    print(
        f"trained {state.episodes} episodes ({state.updates} updates, {state.sim_seconds:.0f} s simulated) "
        f"-> {args.out}/checkpoint.pt; fly it with: mjpid eval --controller {args.out}"
    )
    return 0
