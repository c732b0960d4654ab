"""The fair baselines of issue 12: the best fixed gains in a range, and the event oracle.

Best fixed (`--bounds LO HI`): the gain multipliers K / K^s of the four inner loops,
roll and pitch sharing theirs, yaw held at 1, z separate: six numbers (Kp, Ki, Kd of
roll/pitch and of z), each in [LO, HI] (0.5 1.5: the paper's +-50 % range; 0.25 3: the
wide variant). Searched by coordinate search (as `train/tune_static_pid.py` searches its
grid): from all ones (clipped into the range), each coordinate in turn is tried at
`--points` values spread geometrically over [LO, HI] with the others held, the best
feasible kept; `--passes` rounds over the six. The candidates of one coordinate fly in
parallel over the cores.

Each candidate flies `--seeds` episodes of `--task` (`--seconds` long, default one 50 s
lap of the square) under each of `--scenario` (comma-separated; default `randomized`,
the training distribution, the episode seed seeding its draws, so the score is
deterministic), plus one nominal episode from the nominal start for the overshoot rule.
The seeds are the first N (`--seeds`) on which the static gains (all ones) finish every
scenario (`training_seeds`: the static PID crashes in some randomized draws).
Acceptance (as in tune_static_pid.py): it finishes every episode, and the nominal
episode's max overshoot is <= 5 %. Score: the mean headline cost (`headline_cost_m`)
over the episodes. Writes a gains file (`mjpid.control.schedule`, format mjpid-gains).

With `--xy` the x/y outer loop's (Kp, Ki, Kd) multipliers (x and y sharing them) are
three more numbers (a six-row gains file), the fair baseline of the six-agent variants
(`outer_agents`); `--start FILE` starts the search from a gains file's multipliers (its
x/y ones 1 if it has four rows) and `--only xy` searches only those three.

Oracle (`--oracle SCENARIO --fixed FILE`): for an event scenario (payload_60_step,
rotor_loss_60; event at 30 s), gains before the event are FILE's, and the multipliers
after it are searched as above on that one scenario (seed 0, nominal start), which the
oracle knows: written as a scheduled gains file switching at the event. It bounds what
any gain schedule within the range can do on that event (as far as a coordinate search
from the static gains finds the best after-event gains).

Run times on the 2-core machine (`--workers 2`), measured while its cores were shared
with other jobs (load ~5): best fixed with the defaults (4 randomized seeds, 5 points,
2 passes: 61 candidates x 5 laps of 50 s) 24 min; `--passes 1` 13 min; an oracle
(61 candidates x 2 laps) 7 min. A 50 s lap costs about 0.6 s of one idle core, so on an
idle machine these are about 2-3 min and 1 min (use `--passes 1` or `--points 3` to
shorten further).

    python train/best_fixed_gains.py --bounds 0.5 1.5 --out mjpid/configs/gains/best_fixed_pm50.json
    python train/best_fixed_gains.py --bounds 0.25 3 --passes 1 --out mjpid/configs/gains/best_fixed_wide.json
    python train/best_fixed_gains.py --bounds 0.5 1.5 --xy --only xy \\
        --start mjpid/configs/gains/best_fixed_pm50.json --out mjpid/configs/gains/best_fixed_xy_pm50.json
    python train/best_fixed_gains.py --bounds 0.5 1.5 --oracle payload_60_step \\
        --fixed mjpid/configs/gains/best_fixed_pm50.json \\
        --out mjpid/configs/gains/oracle_payload_60_step_pm50.json
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import multiprocessing
import os
import sys
import time
from pathlib import Path

import numpy as np

from mjpid.control.schedule import GainsFile, ScheduledPID
from mjpid.errors import ConfigError
from mjpid.eval.metrics import episode_metrics
from mjpid.eval.rollout import run_episode
from mjpid.tasks import load
from mjpid.tasks.scenarios import get_scenario

MAX_OVERSHOOT_PCT = 5.0
#: The six searched numbers: (row, column) of the (4, 3) multiplier matrix they set;
#: roll/pitch share (rows 0 and 1), yaw (row 2) stays 1.
COORDINATES = (
    ("roll/pitch Kp", (0, 1), 0),
    ("roll/pitch Ki", (0, 1), 1),
    ("roll/pitch Kd", (0, 1), 2),
    ("z Kp", (3,), 0),
    ("z Ki", (3,), 1),
    ("z Kd", (3,), 2),
)
#: --xy: three more, the x/y outer loop's (rows 4 and 5 of a (6, 3) matrix, shared).
XY_COORDINATES = (
    ("x/y Kp", (4, 5), 0),
    ("x/y Ki", (4, 5), 1),
    ("x/y Kd", (4, 5), 2),
)


def multipliers(x: np.ndarray) -> np.ndarray:
    """The six (or, with the x/y ones, nine) numbers -> the (4, 3) (or (6, 3)) multiplier
    matrix (yaw row all ones)."""
    coords = COORDINATES + (XY_COORDINATES if len(x) > len(COORDINATES) else ())
    m = np.ones((6 if len(x) > len(COORDINATES) else 4, 3))
    for (_, rows, col), value in zip(coords, x, strict=True):
        m[list(rows), col] = value
    return m


def numbers(m: np.ndarray, xy: bool) -> np.ndarray:
    """The searched numbers of a multiplier matrix (its roll, z and, with xy, x rows;
    1 for x/y when it has four rows): the inverse of `multipliers`."""
    coords = COORDINATES + (XY_COORDINATES if xy else ())
    return np.array([m[rows[0], col] if rows[0] < len(m) else 1.0 for _, rows, col in coords])


def fly(gains: GainsFile, task: str, scenario: str, seed: int, seconds: float) -> dict:
    env = load(task, seed=seed, time_limit=seconds, scenario=scenario)
    ctrl = ScheduledPID(env.physics.params, gains, dt=env.control_timestep())
    episode = run_episode(env, ctrl)
    return episode_metrics(
        episode, env.task.reference, env.physics.params.hover_thrust, env.task.scenario.events
    )


def evaluate(job: tuple) -> tuple[bool, float]:
    """(feasible, score) of one candidate: job = (gains dict, task, scenarios, seeds, seconds)."""
    data, task, scenarios, seeds, seconds = job
    gains = GainsFile.from_dict(data)
    runs = [fly(gains, task, s, seed, seconds) for s in scenarios for seed in seeds]
    nominal = fly(gains, task, "nominal", 0, seconds)
    ok = (
        not any(m["terminated"] for m in [*runs, nominal])
        and (nominal["step_response"]["max_overshoot_pct"] or 0.0) <= MAX_OVERSHOOT_PCT
    )
    return ok, float(np.mean([m["headline_cost_m"] for m in runs]))


def training_seeds(make_gains, task: str, scenarios: list[str], n: int, seconds: float) -> list:
    """The first n episode seeds (0, 1, ...) on which the static gains (all ones) finish
    every scenario: the static PID itself may crash in some randomized draws (it did in
    seeds 2 and 6 of `randomized`, 50 s, when best_fixed_pm50.json was searched; it no
    longer does), and "finishes every episode" is meant against it."""
    static = GainsFile.from_dict(make_gains(np.ones(len(COORDINATES))))  # x/y: flown the same
    seeds: list[int] = []
    for seed in range(8 * n):
        if not any(fly(static, task, s, seed, seconds)["terminated"] for s in scenarios):
            seeds.append(seed)
            if len(seeds) == n:
                return seeds
    raise ConfigError(f"the static gains finish fewer than {n} of seeds 0..{8 * n - 1}")


def search(
    make_gains,
    bounds: tuple[float, float],
    *,
    task: str,
    scenarios: list[str],
    seeds: list[int],
    seconds: float,
    points: int,
    passes: int,
    workers: int,
    coordinates: tuple[int, ...] = tuple(range(len(COORDINATES))),
    start: np.ndarray | None = None,
    log=None,
) -> tuple[np.ndarray, float, int, float]:
    """Coordinate search of the numbers (six, or nine with the x/y ones: `start`'s
    length; default six ones); make_gains(x) -> a gains dict to fly. Returns (best x,
    its score, candidates flown, the score of the start, clipped into the range; inf
    where infeasible). log: a line printer (default print, flushed)."""
    log = log or functools.partial(print, flush=True)
    lo, hi = bounds
    grid = np.geomspace(lo, hi, points)
    names = COORDINATES + XY_COORDINATES
    x = np.clip(np.ones(len(COORDINATES)) if start is None else np.asarray(start, float), lo, hi)
    best_ok, best = evaluate((make_gains(x), task, scenarios, seeds, seconds))
    if not best_ok:
        best = np.inf
    start, flown = best, 1
    with contextlib.ExitStack() as stack:
        if workers > 1:
            pool = stack.enter_context(multiprocessing.get_context("spawn").Pool(workers))
            mapper = pool.map
        else:
            mapper = map  # in-process (tests load this file by path)
        for p in range(passes):
            for c in coordinates:
                trials = [x.copy() for _ in grid]
                for t, v in zip(trials, grid, strict=True):
                    t[c] = v
                jobs = [(make_gains(t), task, scenarios, seeds, seconds) for t in trials]
                for t, (ok, score) in zip(trials, mapper(evaluate, jobs), strict=True):
                    flown += 1
                    log(
                        f"pass {p + 1} {names[c][0]:<14} = {t[c]:.3f}: score "
                        f"{score:.5f} m {'ok' if ok else '-'}"
                    )
                    if ok and score < best:
                        best, x = score, t
    if not np.isfinite(best):
        raise ConfigError("no candidate met the constraints")
    return x, best, flown, start


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bounds", type=float, nargs=2, default=(0.5, 1.5), metavar=("LO", "HI"))
    parser.add_argument("--scenario", default="randomized", help="comma-separated scenarios")
    parser.add_argument(
        "--seeds", type=int, default=4, help="episodes per scenario (default 4), see above"
    )
    parser.add_argument("--task", default="square")
    parser.add_argument("--seconds", type=float, default=50.0, help="episode length, s")
    parser.add_argument("--points", type=int, default=5, help="values per coordinate")
    parser.add_argument("--passes", type=int, default=2, help="rounds over the six numbers")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument(
        "--xy", action="store_true", help="search the x/y outer loop's multipliers too"
    )
    parser.add_argument("--start", type=Path, help="start from this gains file's multipliers")
    parser.add_argument(
        "--only", choices=("xy",), help="search only these numbers (xy: needs --xy)"
    )
    parser.add_argument("--oracle", metavar="SCENARIO", help="an event scenario")
    parser.add_argument("--fixed", type=Path, help="the gains before the event (--oracle)")
    parser.add_argument("--label", help="label in the file (default: the output's stem)")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    try:
        return _run(args)
    except ConfigError as exc:
        print(f"best_fixed_gains: error: {exc}", file=sys.stderr)
        return 2


def _run(args) -> int:
    lo, hi = args.bounds
    if not 0 < lo <= 1 <= hi:
        raise ConfigError(f"--bounds must satisfy 0 < LO <= 1 <= HI, got {lo} {hi}")
    if args.points < 2 or args.passes < 1 or args.seeds < 1 or args.workers < 1:
        raise ConfigError("--points >= 2, --passes, --seeds and --workers >= 1")
    if args.only == "xy" and not args.xy:
        raise ConfigError("--only xy needs --xy")
    if args.xy and args.oracle:
        raise ConfigError("--xy searches best fixed gains, not an oracle")
    label = args.label or args.out.stem
    t0 = time.time()
    start = None
    if args.start is not None:
        start = numbers(GainsFile.load(args.start).multipliers, args.xy)
    elif args.xy:
        start = np.ones(len(COORDINATES) + len(XY_COORDINATES))
    coordinates = tuple(range(len(COORDINATES) + (len(XY_COORDINATES) if args.xy else 0)))
    if args.only == "xy":
        coordinates = coordinates[len(COORDINATES) :]
    if args.oracle:
        if args.fixed is None:
            raise ConfigError("--oracle needs --fixed FILE (the gains before the event)")
        before = GainsFile.load(args.fixed)
        events = get_scenario(args.oracle).events
        if not events:
            raise ConfigError(f"scenario '{args.oracle}' has no event to switch at")
        at = events[0][0]
        scenarios, seeds = [args.oracle], [0]

        def make(x):
            return GainsFile(
                before.multipliers, ((at, multipliers(x)),), before.dob, label
            ).to_dict()
    else:
        scenarios = [s for s in args.scenario.split(",") if s]
        for s in scenarios:
            get_scenario(s)  # a bad name fails here, in one line

        def make(x):
            return GainsFile(multipliers(x), label=label).to_dict()

        seeds = training_seeds(make, args.task, scenarios, args.seeds, args.seconds)

    x, score, flown, unit = search(
        make,
        (lo, hi),
        task=args.task,
        scenarios=scenarios,
        seeds=seeds,
        seconds=args.seconds,
        points=args.points,
        passes=args.passes,
        workers=args.workers,
        coordinates=coordinates,
        start=start,
    )
    searched = (
        "x/y" if args.only == "xy" else ("roll/pitch, z and x/y" if args.xy else "roll/pitch and z")
    )
    held = f"; the others {args.start}'s" if args.only == "xy" else ""
    what = (
        f"oracle for {args.oracle}: before the event ({at:g} s) {args.fixed}'s gains, after it"
        if args.oracle
        else "best fixed gains:"
    )
    source = (
        f"train/best_fixed_gains.py {' '.join(sys.argv[1:])}: {what} coordinate search of "
        f"{searched} (Kp, Ki, Kd) multipliers in [{lo:g}, {hi:g}] (yaw 1{held}), "
        f"{args.points} points x {args.passes} passes, {flown} candidates, on {args.task} "
        f"{args.seconds:g} s x {', '.join(scenarios)} x seeds {seeds}; feasible: every "
        f"episode finished, nominal overshoot <= {MAX_OVERSHOOT_PCT:g}%; score (mean "
        f"headline cost) {score:.5f} m against {unit:.5f} m at the start "
        f"({'all ones' if args.start is None else args.start}); "
        f"{time.time() - t0:.0f} s."
    )
    data = GainsFile.from_dict(make(x))
    out = GainsFile(data.multipliers, data.schedule, data.dob, label, source)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    out.save(args.out)
    print(f"{source}\n-> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
