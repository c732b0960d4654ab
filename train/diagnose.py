"""Why does more experience make the learned PID worse? Measurements behind
docs/robustness/diagnosis.md.

    python train/diagnose.py curve --out curve.json CKPT...   # validation + drift per checkpoint
    python train/diagnose.py snr --out snr.json --batches 120 CKPT...  # policy-gradient SNR
    python train/diagnose.py feedforward --out ff.json [--washout 0] CKPT...  # standing bias
    python train/diagnose.py value-inputs --out vi.json CONFIG.json  # what the value net sees
    python train/diagnose.py value --out v.json [--every 64000] RUN...  # value EV as it trained
    python train/diagnose.py table RUN...  # the runs' validations as a markdown table
    python train/diagnose.py figure --out fig.png --curves C.json --runs RUN...  # the figure

`curve`: each checkpoint (a file or a run folder), frozen, flies the validation set
(`mjpid.learning.validation`, the run's own validation settings); beside it the
checkpoint's control steps, the mean log-std, and the drift of the tuner's weights from
the first checkpoint given (L2 norm of the difference).

`snr`: with the checkpoint's weights held fixed, fly its training distribution (the
policy sampling, as in training) for `--batches` rollouts of L steps and compute, per
rollout, the gradient of the return objective's tuner loss with respect to the policy
mean net's weights (what one A2C update follows). Reported: the norm of the mean
gradient over the norm one rollout's gradient has (`signal_fraction`: 1 for a noiseless
gradient, about 1/sqrt(batches) for pure noise: `noise_floor`), the fraction of weights
whose mean gradient is two standard errors from zero (`significant_frac`, 4.6 % by
chance), and the value net's explained variance of the returns.

`feedforward`: the frozen checkpoint's feed-forward on the nominal square, mean per
axis (issue 23 item 5), with the config's washout or `--washout S` (0: none).

`figure`: validation mean ratio against control steps, from `curve` JSONs and from the
`validation/*` keys of run folders' metrics logs.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
import torch


def _load(path):
    from mjpid.learning.checkpoint import checkpoint_path, load_checkpoint, nets_from_checkpoint

    payload = load_checkpoint(path)
    return payload, nets_from_checkpoint(payload, checkpoint_path(path))


def curve(paths: list[str]) -> list[dict]:
    from mjpid.learning.validation import frozen_costs, pid_costs, ratio
    from mjpid.tasks.quadrotor import DEFAULT_CONTROL_TIMESTEP

    rows, first, pid = [], None, None
    for p in paths:
        payload, nets = _load(p)
        config, design = payload["config"], payload["design"]
        if pid is None:
            pid = pid_costs(config, design)
        tuner = torch.cat([w.detach().flatten() for w in nets.tuner.parameters()])
        first = tuner if first is None else first
        flights = frozen_costs(config, design, nets)
        ratios = {s: ratio(r["cost_m"], pid[s], r["terminated"]) for s, r in flights.items()}
        rows.append(
            {
                "checkpoint": str(p),
                "steps": round(payload["progress"]["sim_seconds"] / DEFAULT_CONTROL_TIMESTEP),
                "updates": payload["progress"]["updates"],
                "mean_ratio": float(np.mean(list(ratios.values()))),
                "ratios": ratios,
                "crashes": sum(r["terminated"] for r in flights.values()),
                "log_std_mean": float(nets.log_std.detach().mean())
                if nets.log_std is not None
                else None,
                "tuner_drift_l2": float((tuner - first).norm()),
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    return rows


def snr(path: str, batches: int, seed: int, normalize: bool | None = None) -> dict:
    import dataclasses

    from mjpid.learning.agent import AdaptivePID
    from mjpid.learning.run_folder import make_env

    torch.set_num_threads(1)
    payload, nets = _load(path)
    config = payload["config"]
    if normalize is not None:  # the same weights, the other advantage
        agent = dataclasses.replace(config.agent, normalize_advantages=normalize)
        config = dataclasses.replace(config, agent=agent)
    env = make_env(config, seed=seed)
    agent = AdaptivePID(
        env.physics.params,
        nets,
        config.agent,
        env.control_timestep(),
        design=payload["design"],
        seed=seed,
    )
    nets.eval()  # fixed weights: value_normalization's statistics are not merged either
    params = list(nets.tuner.mlp.parameters())
    grads, diags = [], []
    ts = env.reset()
    agent.reset()
    while len(grads) < batches:
        out = agent.act(ts.observation)  # no optimiser: the weights stay fixed
        ts = env.step(out.thrusts)
        if ts.last():
            agent.finish_episode(0, ts.observation, env.task.termination is not None)
            agent.take_batch(flush=True)  # drop the episode's tail: keep full rollouts only
            ts = env.reset()
            agent.reset()
            continue
        if agent.ready():
            terms = agent.next_losses()
            g = torch.autograd.grad(terms.tuner_total, params)
            grads.append(torch.cat([x.flatten() for x in g]).numpy())
            diags.append({k: v.numpy() for k, v in terms.diag.items()})
    g = np.stack(grads)  # (N, P)
    mean = g.mean(axis=0)
    se = g.std(axis=0, ddof=1) / math.sqrt(len(g))
    one = float(np.mean(np.linalg.norm(g, axis=1)))
    return {
        "checkpoint": str(path),
        "steps": round(payload["progress"]["sim_seconds"] / 0.01),
        "batches": len(g),
        "normalize_advantages": config.agent.normalize_advantages,
        "signal_fraction": float(np.linalg.norm(mean)) / one,
        "noise_floor": 1.0 / math.sqrt(len(g)),
        "significant_frac": float(np.mean(np.abs(mean) > 2 * se)),
        "value_explained_var": np.mean([d["value_explained_var"] for d in diags], axis=0).tolist(),
        "adv_std": np.mean([d["adv_std"] for d in diags], axis=0).tolist(),
        "adv_mean": np.mean([d["adv_mean"] for d in diags], axis=0).tolist(),
        "policy_mean_abs_f": np.mean([d["policy_mean_abs_f"] for d in diags], axis=0).tolist(),
    }


def feedforward(path: str, seconds: float, washout: float | None, order: int | None = None) -> dict:
    """The frozen checkpoint's feed-forward on the nominal square (seed 0, nominal start):
    its mean per axis over the flight (rad/s^2 roll, pitch, yaw; m/s^2 z) and the
    headline cost beside the static PID's; washout: override the config's washout time
    constant (0 shows the same weights' bias without it)."""
    import dataclasses

    from mjpid.apps.evaluate import evaluate
    from mjpid.learning.agent import AdaptivePID

    payload, nets = _load(path)
    agent = payload["config"].agent
    if washout is not None:
        agent = dataclasses.replace(agent, feedforward_washout_tau=washout)
    if order is not None:
        agent = dataclasses.replace(agent, feedforward_washout_order=order)

    def build(params, dt):
        return AdaptivePID(params, nets, agent, dt, design=payload["design"], record=False)

    result, episode = evaluate("square", build, "mujoco", seed=0, seconds=seconds)
    pid, _ = evaluate("square", "pid", "mujoco", seed=0, seconds=seconds)
    ff = episode.trajectory.feedforward
    return {
        "checkpoint": str(path),
        "washout_tau_s": agent.feedforward_washout_tau,
        "washout_order": agent.feedforward_washout_order,
        "mean_feedforward": dict(
            zip(("roll", "pitch", "yaw", "z"), ff.mean(axis=0).tolist(), strict=True)
        ),
        "headline_cost_m": result["headline_cost_m"],
        "pid_headline_cost_m": pid["headline_cost_m"],
        "terminated": result["terminated"],
    }


def value_inputs(config_path: str, batches: int, seed: int) -> dict:
    """What the return objective's value net sees and does, fresh weights: fly the
    config's training distribution for `batches` rollouts of L steps (policy sampling, no
    update) and report per axis the std of each value input (as the net gets them: after
    the config scales, and the running standardisation when value_normalization), the
    std over the pooled transitions of every hidden layer's pre-activation and the share
    of its sigmoid units beyond 0.02 / 0.98 (saturated), and the within-rollout std of V
    and of the GAE returns G it must explain."""
    from mjpid.learning.agent import AdaptivePID
    from mjpid.learning.config import TrainConfig
    from mjpid.learning.nets import AgentNets
    from mjpid.learning.objectives import gae_advantages, return_reward
    from mjpid.learning.run_folder import make_env

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    config = TrainConfig.load(config_path)
    env = make_env(config, seed=seed)
    nets = AgentNets.for_config(config.agent)
    agent = AdaptivePID(env.physics.params, nets, config.agent, env.control_timestep(), seed=seed)
    ts = env.reset()
    agent.reset()
    taken = []
    while len(taken) < batches:
        ts = env.step(agent.act(ts.observation).thrusts)
        if ts.last():
            ts = env.reset()
            agent.reset()
        elif agent.ready():
            taken.append(agent.take_batch())
    x = torch.cat([b.value_input for b in taken], 1)
    if nets.value_norm is not None:  # the statistics an update would have merged
        nets.value_norm.update_inputs(x)
        x = nets.value_norm.inputs(x)
    layers = nets.value.layers(detach=True)
    hidden = []
    h = x
    for w, b in layers[:-1]:
        pre = torch.baddbmm(b, h, w)
        h = torch.sigmoid(pre)
        hidden.append(
            {
                "preactivation_std": pre.std(dim=1).mean(-1).tolist(),
                "saturated": ((h < 0.02) | (h > 0.98)).double().mean(dim=(1, 2)).tolist(),
            }
        )
    v_std, g_std = [], []
    a = config.agent
    with torch.no_grad():
        for b in taken:
            r = return_reward(b.errors_next, b.u, b.u_prev, agent.scales, a.kappa, a.kappa_du)
            v, v_next = nets.value_of(b.value_input), nets.value_of(b.value_input_next)
            _, g = gae_advantages(r, v, v_next, b.bootstrap, b.segments, a.gamma, a.gae_lambda)
            v_std.append(v.std(dim=1).numpy())
            g_std.append(g.std(dim=1).numpy())
    return {
        "config": config_path,
        "batches": batches,
        "axes": list(a.axes),
        "input_std": x.std(dim=1).tolist(),
        "hidden": hidden,
        "value_std_in_rollout": np.mean(v_std, axis=0).tolist(),
        "return_std_in_rollout": np.mean(g_std, axis=0).tolist(),
    }


def value(runs: list[str], every: int) -> list[dict]:
    """The value net's explained variance as the runs trained: the means of the
    `diag/value_explained_var/<axis>` keys (one per episode, itself a mean over the
    episode's updates) over each `every` control steps of each run's metrics log."""
    from mjpid.learning.run_folder import read_metrics_log

    rows = []
    for run in runs:
        lines = [
            x
            for x in read_metrics_log(Path(run) / "metrics.jsonl")
            if "diag/value_explained_var/z" in x
        ]
        bins: dict[int, list[dict]] = {}
        for x in lines:
            bins.setdefault((x["charts/env_steps_total"] - 1) // every, []).append(x)
        for k, xs in sorted(bins.items()):
            axes = [
                a
                for a in ("roll", "pitch", "yaw", "z", "x", "y")
                if f"diag/value_explained_var/{a}" in xs[0]
            ]
            rows.append(
                {
                    "run": str(run),
                    "steps": [k * every, (k + 1) * every],
                    "episodes": len(xs),
                    "value_explained_var": {
                        a: float(np.mean([x[f"diag/value_explained_var/{a}"] for x in xs]))
                        for a in axes
                    },
                }
            )
            print(json.dumps(rows[-1]), flush=True)
    return rows


def table(runs: list[str]) -> str:
    """A markdown table of the runs' validations (their `validation/*` keys): steps, the
    mean and the median of the scenario ratios, and each scenario's ratio."""
    from mjpid.learning.run_folder import read_metrics_log

    out, header = [], None
    for run in runs:
        for x in read_metrics_log(Path(run) / "metrics.jsonl"):
            if "validation/mean_ratio" not in x:
                continue
            names = sorted(
                k.split("/")[1] for k in x if k.endswith("/ratio") and k != "validation/mean_ratio"
            )
            if header is None:
                header = names
                out.append("| run | steps | mean | median | " + " | ".join(names) + " |")
                out.append("|---" * (4 + len(names)) + "|")
            ratios = [x[f"validation/{n}/ratio"] for n in header]
            cells = [Path(run).name, f"{x['validation/steps']:,}"]
            cells += [f"{np.mean(ratios):.3f}", f"{np.median(ratios):.3f}"]
            cells += [f"{r:.2f}" for r in ratios]
            out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def figure(out: Path, curves: list[Path], runs: list[Path]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mjpid.learning.run_folder import read_metrics_log

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4))
    for c in curves:
        rows = json.loads(Path(c).read_text())
        steps = [r["steps"] for r in rows]
        ax.plot(steps, [r["mean_ratio"] for r in rows], "o-", label=Path(c).stem)
        bx.plot(steps, [r["tuner_drift_l2"] for r in rows], "o-", label=Path(c).stem)
    for run in runs:
        lines = [x for x in read_metrics_log(Path(run) / "metrics.jsonl")]
        val = [x for x in lines if "validation/mean_ratio" in x]
        ax.plot(
            [x["validation/steps"] for x in val],
            [x["validation/mean_ratio"] for x in val],
            "s--",
            label=Path(run).name,
        )
        with_diag = [x for x in lines if "diag/policy_mean_abs_f/roll" in x]
        bx.plot(
            [x["charts/env_steps_total"] for x in with_diag],
            [x["diag/policy_mean_abs_f/roll"] for x in with_diag],
            ".",
            alpha=0.5,
            label=f"{Path(run).name}: |f| roll",
        )
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_yscale("log")
    ax.set_xlabel("control steps")
    ax.set_ylabel("validation mean cost / static pid's")
    ax.legend(fontsize=7)
    bx.set_xlabel("control steps")
    bx.set_ylabel("tuner weight drift (L2) / policy mean |f|")
    bx.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="what", required=True)
    c = sub.add_parser("curve")
    c.add_argument("--out", type=Path, required=True)
    c.add_argument("checkpoints", nargs="+")
    s = sub.add_parser("snr")
    s.add_argument("--out", type=Path, required=True)
    s.add_argument("--batches", type=int, default=120)
    s.add_argument("--seed", type=int, default=100)
    s.add_argument(
        "--normalize",
        choices=["config", "yes", "no"],
        default="config",
        help="advantages as the checkpoint's config says, or normalised, or raw",
    )
    s.add_argument("checkpoints", nargs="+")
    w = sub.add_parser("feedforward")
    w.add_argument("--out", type=Path, required=True)
    w.add_argument("--seconds", type=float, default=40.0)
    w.add_argument("--washout", type=float, help="override the washout time constant, s")
    w.add_argument("--order", type=int, choices=[1, 2], help="override the washout's order")
    w.add_argument("checkpoints", nargs="+")
    i = sub.add_parser("value-inputs")
    i.add_argument("--out", type=Path, required=True)
    i.add_argument("--batches", type=int, default=40)
    i.add_argument("--seed", type=int, default=3)
    i.add_argument("config", help="a TrainConfig JSON (return objective)")
    v = sub.add_parser("value")
    v.add_argument("--out", type=Path, required=True)
    v.add_argument("--every", type=int, default=64000, help="control steps per row")
    v.add_argument("runs", nargs="+")
    t = sub.add_parser("table")
    t.add_argument("runs", nargs="+")
    f = sub.add_parser("figure")
    f.add_argument("--out", type=Path, required=True)
    f.add_argument("--curves", type=Path, nargs="*", default=[])
    f.add_argument("--runs", type=Path, nargs="*", default=[])
    args = p.parse_args(argv)
    from mjpid.errors import MjpidError

    try:
        if args.what == "curve":
            args.out.write_text(json.dumps(curve(args.checkpoints), indent=1))
        elif args.what == "snr":
            if args.batches < 2:
                raise SystemExit("train/diagnose.py: error: --batches must be >= 2")
            rows = []
            for ck in args.checkpoints:
                norm = {"config": None, "yes": True, "no": False}[args.normalize]
                rows.append(snr(ck, args.batches, args.seed, norm))
                print(json.dumps(rows[-1]), flush=True)
            args.out.write_text(json.dumps(rows, indent=1))
        elif args.what == "feedforward":
            rows = [
                feedforward(ck, args.seconds, args.washout, args.order) for ck in args.checkpoints
            ]
            print(json.dumps(rows, indent=1))
            args.out.write_text(json.dumps(rows, indent=1))
        elif args.what == "value-inputs":
            row = value_inputs(args.config, args.batches, args.seed)
            print(json.dumps(row))
            args.out.write_text(json.dumps(row, indent=1))
        elif args.what == "table":
            print(table(args.runs))
        elif args.what == "value":
            if args.every < 1:
                raise SystemExit("train/diagnose.py: error: --every must be >= 1")
            args.out.write_text(json.dumps(value(args.runs, args.every), indent=1))
        else:
            figure(args.out, args.curves, args.runs)
    except MjpidError as exc:
        print(f"train/diagnose.py: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
