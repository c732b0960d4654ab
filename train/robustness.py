"""Adaptation that pays? Train the learned variants on the randomized scenarios, fly them
with the baselines over the held-out scenarios on MuJoCo and on Eq. 1, and report.

    python train/robustness.py --out runs/robustness                  # the study (below)
    python train/robustness.py --out runs/robustness --skip-missing   # without the
        controllers or variants this checkout cannot build yet (listed in the report)
    python train/robustness.py --quick --out /tmp/r                   # a smoke test, ~2 min
    python train/robustness.py --out runs/robustness --engine ray [--address ADDR]
        # the training runs and the matrix episodes as Ray tasks (docs/ray.md)
    python train/robustness.py --out runs/xy --variants return_xy,return_xy_ff \
        --baselines pid,pid_dob4 --backends mujoco --no-online        # a part of the plan

Everything it trains and flies is data, `train/configs/robustness.json` (`--config`):

- variants: named agent-field overrides of `train/configs/<algo>.json` (objective, gain
  bounds, tuner inputs, feed-forward); each is trained with every algorithm (A3C with 2
  workers, A2C with 1 agent) and seed, on `train.scenario` (randomized: the evaluation
  values held out, docs/scenarios.md), `train.episodes` episodes of
  `train.episode_seconds` s;
- baselines: `make_controller` specs (static `pid`, `pid_dob`, best fixed gains files);
- oracles: scenario -> schedule file, flown on that scenario only (beside `pid`);
- the held-out scenarios, the backends (each says whether online learning flies there),
  the evaluation episode length and seeds.

Stages: (i) train every variant x algorithm x seed into OUT/runs/<algo>_<variant>_s<seed>;
(ii) `run_matrices` (mjpid matrix) of baselines + every checkpoint frozen (and `online:`
where the backend says so) over the scenarios, per backend into OUT/matrix/<backend>/,
and each oracle into OUT/matrix/<backend>/oracle_<scenario>/; (iii) OUT/report.md and
OUT/summary.json: the robustness matrix (mean +- std of the headline cost over training
seeds x evaluation seeds, relative to static pid, crash counts), peak deviation and
recovery after the events, the gain traces (OUT/gain_traces.png), the training cost and
the paper's three claims checked (how each is measured is written beside it). The
summary names each run's folder relative to OUT and the plan's files relative to the
repository root, so it holds wherever the folder and the checkout are.

Resumable, one writer: the study holds OUT/.lock while it runs (a second study into OUT
is refused) and records its plan in OUT/plan.json. Run again on OUT with the same plan,
it skips the training runs that finished, resumes the unfinished ones from their
checkpoints, flies only the matrix episodes OUT/matrix/.../episodes.jsonl lacks, and
writes the report; a folder whose plan differs is refused, naming the first differing
field. Results files are written atomically.

Run time on the 2-core reference machine: see docs/robustness.md; the
report states this run's own stage times. `--quick` shrinks every knob (1 seed, 2
episodes of 3 s, two scenarios, 35 s evaluations) for tests.

This script runs the stages; the plan is `robustness_plan`'s, the report
`robustness_report`'s (beside it in train/).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from mjpid.errors import ConfigError, MjpidError

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the study's modules beside it

from robustness_curves import (
    convergence_markdown,
    curves_figure,
    fly_test_curves,
    goals_markdown,
    run_curves,
    validation_level_times,
)
from robustness_plan import (
    DEFAULT_CONFIG,
    REFERENCE,
    check_buildable,
    claim_folder,
    drop_missing,
    env_steps,
    learned_specs,
    load_plan,
    planned_runs,
    portable_plan,
    run_name,
    train_config,
)
from robustness_report import format_report, gain_figure, paper_claims, robustness_tables


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--out",
        type=Path,
        required=True,
        help="output folder: new, empty, or this study's own (then it resumes)",
    )
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="the study's JSON plan")
    p.add_argument(
        "--runs-from",
        type=Path,
        action="append",
        metavar="DIR",
        help="copy in the finished runs of this plan that study folder DIR holds and OUT "
        "lacks (runs trained side by side with --algos / --variants); repeatable",
    )
    p.add_argument("--seeds", type=int, help="training seeds 0..N-1 (default: the plan's)")
    p.add_argument("--episodes", type=int, help="training episodes per run (default: the plan's)")
    p.add_argument("--quick", action="store_true", help="a tiny run of every stage (tests)")
    p.add_argument(
        "--no-train",
        action="store_true",
        help="train nothing: fly and report every run as it stands, an unfinished one with "
        "its best-on-validation weights so far (the report says it is unfinished)",
    )
    p.add_argument(
        "--only-trained",
        action="store_true",
        help="with --no-train: leave out the plan's runs that were never trained (the report "
        "lists them and counts each group's seeds) instead of refusing",
    )
    p.add_argument(
        "--train-only",
        action="store_true",
        help="stage (i) only: train the runs, then stop (run again without it for the rest)",
    )
    p.add_argument(
        "--status",
        action="store_true",
        help="print where each run of the study in OUT stands (finished, training now, "
        "stopped unfinished, new; steps and validations so far) and exit; reads OUT's own "
        "plan, writes nothing, safe beside a running study",
    )
    p.add_argument(
        "--variants", type=_names, help="train only these variants of the plan (comma-separated)"
    )
    p.add_argument(
        "--algos",
        type=_names,
        help="train only these algorithms of the plan (comma-separated: a3c, a2c); two studies "
        "into two folders can then train side by side, and a third folder holding copies of "
        "both folders' runs/ flies them together (its runs are found finished)",
    )
    p.add_argument(
        "--baselines",
        type=_names,
        help="fly only these baselines of the plan, as the plan spells them (comma-separated; "
        f"'{REFERENCE}' must be among them)",
    )
    p.add_argument(
        "--backends", type=_names, help="only these backends of the plan (comma-separated)"
    )
    p.add_argument(
        "--no-online", action="store_true", help="fly the checkpoints frozen only, on every backend"
    )
    p.add_argument(
        "--skip-missing",
        action="store_true",
        help="leave out controllers and variants this checkout cannot build (else: refuse)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="matrix processes (default: the machine's cores, %(default)s)",
    )
    p.add_argument(
        "--engine",
        choices=["mp", "ray"],
        default="mp",
        help="the training runs one after another and the matrix in processes (mp), or both "
        "as Ray tasks (ray; needs mjpid[ray]) (default: %(default)s)",
    )
    p.add_argument("--address", help="Ray cluster to join (with --engine ray; default: local)")
    return p.parse_args(argv)


def _names(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",")]
    if not all(names):
        raise argparse.ArgumentTypeError(f"a comma-separated list of names, got '{text}'")
    return names


def train_all(
    plan: dict, out: Path, engine: str = "mp", train: bool = True, only_trained: bool = False
) -> tuple[list[dict], list[str]]:
    """Stage (i): every variant x algorithm x seed (in turn, or as Ray tasks); their run
    folders and training cost, and the names of runs left out. train False (--no-train):
    take each run as it stands, an unfinished one with what it has learned so far (its
    best.pt), and train nothing; only_trained: leave out (rather than refuse) the runs
    never trained."""
    from mjpid.learning.train import RunJob, train_runs
    from mjpid.viz.report import load_run

    planned = planned_runs(plan)
    jobs, finished = [], []
    for k, (variant, algo, seed) in enumerate(planned):
        config = train_config(plan, variant, algo, seed)
        folder = out / "runs" / run_name(algo, variant, seed)
        status = run_status(folder, config)
        if status == "finished":
            finished.append(k)
        jobs.append(
            RunJob(
                config,
                folder,
                resume=status == "unfinished",
                command=f"train/robustness.py ({run_name(algo, variant, seed)})",
            )
        )
    runs: list[dict | None] = [None] * len(jobs)

    def done(k: int, figures: dict) -> None:
        variant, algo, seed = planned[k]
        job = jobs[k]
        last = load_run(job.folder).metrics[-1]
        runs[k] = {
            "name": run_name(algo, variant, seed),
            "variant": variant,
            "algo": algo,
            "seed": seed,
            "workers": job.config.workers,
            "path": str(job.folder),
            "episodes": int(last["episode"]),
            "env_steps": env_steps(last),
            "train_wall_s": float(last["charts/elapsed_s"]),
            "session_wall_s": figures["session_wall_s"],
            "finished": k in finished or train,
        }  # fmt: skip
        how = "trained earlier" if k in finished else f"{figures['session_wall_s']:.0f} s"
        if not runs[k]["finished"]:
            how = "unfinished, taken as it stands (--no-train)"
        print(
            f"  {runs[k]['name']}: {runs[k]['episodes']} episodes, {runs[k]['env_steps']} "
            f"steps, {how}",
            flush=True,
        )

    todo = [k for k in range(len(jobs)) if k not in finished]
    never = {k for k in todo if not (jobs[k].folder / "metrics.jsonl").exists()}
    if train:
        print(f"(i) {len(jobs)} runs: {len(finished)} finished, {len(todo)} to train", flush=True)
    else:
        print(
            f"(i) {len(jobs)} runs: {len(finished)} finished, {len(todo) - len(never)} "
            f"unfinished (taken as they stand, --no-train), {len(never)} never trained",
            flush=True,
        )
    for k in finished:
        done(k, {"session_wall_s": 0.0})
    left_out = []
    if todo and not train:
        for k in todo:
            if k in never:
                if only_trained:
                    variant, algo, seed = planned[k]
                    left_out.append(run_name(algo, variant, seed))
                    continue
                raise ConfigError(
                    f"--no-train: {jobs[k].folder} has no training yet; run without "
                    "--no-train (or leave such runs out with --only-trained)"
                )
            done(k, {"session_wall_s": 0.0})
        if left_out:
            print(f"  left out, never trained (--only-trained): {', '.join(left_out)}")
        return [r for r in runs if r is not None], left_out
    if todo:
        train_runs([jobs[k] for k in todo], engine=engine, on_done=lambda i, f: done(todo[i], f))
    return runs, left_out


def import_runs(plan: dict, source: Path, out: Path, unfinished: bool = False) -> list[str]:
    """Copy into OUT/runs the finished runs of this plan that another study folder holds
    (trained side by side with --algos / --variants) and OUT lacks; their names. A run is
    taken only when it finished there (DIR/stopped.json) with this plan's config, and
    DIR's lock is held while copying, so no run still training elsewhere is forked (a
    study running in DIR: `ConfigError`). unfinished (with --no-train): unfinished runs
    too, to be flown as they stand. Each copy lands under a temporary name first."""
    import shutil

    from mjpid.files import one_writer

    if not (source / "runs").is_dir():
        raise ConfigError(f"--runs-from {source}: no runs/ folder there")
    taken = []
    with one_writer(source, "train/robustness.py"):
        for variant in plan["variants"]:
            for algo in plan["algos"]:
                for seed in range(plan["seeds"]):
                    name = run_name(algo, variant, seed)
                    there, here = source / "runs" / name, out / "runs" / name
                    config = train_config(plan, variant, algo, seed)
                    if here.exists() or not there.is_dir():
                        continue
                    status = run_status(there, config)
                    if status == "new" or (status == "unfinished" and not unfinished):
                        continue
                    partial = out / "runs" / f".{name}.partial"
                    shutil.rmtree(partial, ignore_errors=True)  # a copy cut short earlier
                    shutil.copytree(there, partial)
                    partial.rename(here)
                    taken.append(name)
    kind = "finished or unfinished" if unfinished else "finished"
    print(f"  took {len(taken)} {kind} run(s) from {source}: {', '.join(taken) or 'none'}")
    return taken


def run_status(folder: Path, config) -> str:
    """ "finished", "unfinished" or "new": `RunFolder.status`."""
    from mjpid.learning.run_folder import RunFolder

    return RunFolder(folder).status(config)


def matrix_all(
    plan: dict, runs: list[dict], out: Path, workers: int, engine: str = "mp"
) -> dict[str, dict]:
    """Stage (ii): per backend the main matrix and one per oracle; backend -> loaded
    matrix.json data ("main", and "oracles": scenario -> data)."""
    from mjpid.apps.matrix import run_matrices

    common = {
        "tasks": [plan["task"]],
        "seeds": plan["eval_seeds"],
        "seconds": plan["eval_seconds"],
        "workers": workers,
        "progress": True,
        "engine": engine,
    }
    data: dict[str, dict] = {}
    for backend, options in plan["backends"].items():
        folder = out / "matrix" / backend
        controllers = plan["baselines"] + learned_specs(runs, bool(options.get("online")))
        print(f"  {backend}: {len(controllers)} controllers x {len(plan['scenarios'])} scenarios")
        run_matrices(
            controllers=controllers, scenarios=plan["scenarios"], out=folder,
            backends=[backend], **common,
        )  # fmt: skip
        data[backend] = {"main": _read(folder / "matrix.json"), "oracles": {}}
        for scenario, spec in plan["oracles"].items():
            sub = folder / f"oracle_{_slug(scenario)}"
            run_matrices(
                controllers=[REFERENCE, spec], scenarios=[scenario], out=sub,
                backends=[backend], **common,
            )  # fmt: skip
            data[backend]["oracles"][scenario] = _read(sub / "matrix.json")
    return data


def _slug(scenario: str) -> str:
    """A folder name for a scenario: a preset's name, a JSON file's stem."""
    return Path(scenario).stem if scenario.endswith(".json") else scenario


def _read(path: Path) -> dict:
    return json.loads(path.read_text())


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    from mjpid.learning.train import Interrupted
    from mjpid.stopping import Stopped

    try:
        if args.status:
            from robustness_status import study_status

            print(study_status(args.out))
            return 0
        return _main(args, "python train/robustness.py " + " ".join(argv))
    except MjpidError as exc:
        print(f"train/robustness.py: error: {exc}", file=sys.stderr)
        return 2
    except Interrupted as exc:  # the run in training saved its checkpoint
        print(f"train/robustness.py: {exc}; run the same command to resume", file=sys.stderr)
        return exc.exit_code
    except Stopped as exc:  # outside training: the matrix keeps every episode it finished
        print(
            f"\ntrain/robustness.py: stopped by {exc}; run the same command to resume",
            file=sys.stderr,
        )
        return exc.exit_code
    except KeyboardInterrupt:
        print("train/robustness.py: interrupted; run the same command to resume", file=sys.stderr)
        return 130


def _main(args, command: str) -> int:
    from mjpid.learning.ray_engine import check_engine, session

    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    from mjpid.stopping import stop_signals_raise

    check_engine(args.engine, args.address)
    # Training overrides these handlers with its own (a flag read between episodes).
    with stop_signals_raise(), session(args.engine, args.address):
        return _study(args, command)


def _study(args, command: str) -> int:
    from mjpid.files import check_output_dir, one_writer

    plan = load_plan(
        args.config,
        quick=args.quick,
        seeds=args.seeds,
        episodes=args.episodes,
        variants=args.variants,
        algos=args.algos,
        baselines=args.baselines,
        backends=args.backends,
        online=not args.no_online,
    )
    missing = check_buildable(plan)
    if missing and not args.skip_missing:
        what = "; ".join(f"{k}: {v}" for k, v in missing.items())
        raise ConfigError(f"cannot build {what} (--skip-missing leaves them out)")
    plan = drop_missing(plan, missing)
    out = check_output_dir(args.out, "--out")
    with one_writer(out, "train/robustness.py"):
        resumed = claim_folder(out, plan, missing)
        if resumed:
            print(f"resuming the study in {out}", flush=True)
        return _stages(args, command, plan, missing, out)


def _stages(args, command: str, plan: dict, missing: dict, out: Path) -> int:
    from mjpid.files import write_json, write_text

    times = {"load_start": os.getloadavg()[0]}
    t0 = time.perf_counter()

    for source in args.runs_from or []:
        import_runs(plan, source, out, unfinished=args.no_train)
    if args.only_trained and not args.no_train:
        raise ConfigError("--only-trained goes with --no-train (it trains nothing)")
    runs, left_out = train_all(
        plan, out, args.engine, train=not args.no_train, only_trained=args.only_trained
    )
    times["train_s"] = time.perf_counter() - t0
    if args.train_only:
        took = times["train_s"]
        print(
            f"{len(runs)} runs trained in {out / 'runs'}; this session took {took:.0f} s (--train-only)"
        )
        return 0

    print("(ii) the matrix", flush=True)
    t1 = time.perf_counter()
    data = matrix_all(plan, runs, out, args.workers, args.engine)
    times["matrix_s"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    curves_data = fly_test_curves(plan, runs, out, args.workers, args.engine)
    times["curves_s"] = time.perf_counter() - t1

    print("(iii) the report", flush=True)
    t2 = time.perf_counter()
    table, matrix_md = robustness_tables(plan, runs, data)
    claims, claims_md = paper_claims(plan, runs, data, table)
    figure = gain_figure(plan, runs, data, out)
    curves = run_curves(plan, runs, curves_data)
    convergence = None
    if any(c["points"] for c in curves):
        convergence = {
            "figure": curves_figure(plan, curves, out / "curves.png"),
            "table": convergence_markdown(plan, curves),
            "levels": validation_level_times(plan, curves),
            "goals": goals_markdown(plan, runs, table, data),
        }
    times["report_s"] = time.perf_counter() - t2
    times["total_s"] = time.perf_counter() - t0
    summary = {
        "command": command.strip(),
        "plan": portable_plan(plan),
        "missing": missing,
        "runs": [{**r, "path": Path(os.path.relpath(r["path"], out)).as_posix()} for r in runs],
        "left_out": left_out,
        "matrix": table,
        "claims": claims,
        "curves": curves,
        "times_s": times,
    }
    write_json(out / "summary.json", summary)
    text = format_report(
        plan, runs, missing, matrix_md, claims_md, figure, times, command, convergence, left_out
    )
    write_text(out / "report.md", text)
    print(text)
    print(f"wrote {out / 'report.md'}, {out / 'summary.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
