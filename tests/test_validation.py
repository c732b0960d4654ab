"""Three scenario sets kept apart, validation during training (best.pt, the static PID's
cached costs, resume), the plateau rule, the learning-rate schedule, and the return
objective's normalised advantages and diagnostics recomputed by hand."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from mjpid.errors import ConfigError
from mjpid.learning import validation
from mjpid.learning.checkpoint import load_checkpoint
from mjpid.learning.config import VALIDATION_SET, AgentConfig, TrainConfig
from mjpid.learning.lr_schedule import lr_factor, set_learning_rates
from mjpid.learning.objectives import normalized_advantages, return_diagnostics
from mjpid.learning.train import train
from mjpid.tasks import scenarios as sc

STUDY_TEST_SET = [
    "nominal", "payload_60", "payload_60_step", "rotor_loss_60", "inertia_200",
    "wind_dryden", "sensor_noise", "motor_lag", "battery_sag",
]  # fmt: skip


# ------------------------------------------------------------------------------------
# The three sets
def test_the_default_sets_are_disjoint_and_the_config_names_the_presets():
    assert VALIDATION_SET == sc.VALIDATION_PRESETS
    assert not set(sc.VALIDATION_PRESETS) & set(sc.EVALUATION_PRESETS)
    assert "randomized" not in sc.EVALUATION_PRESETS
    sc.check_disjoint(["randomized"], sc.VALIDATION_PRESETS, STUDY_TEST_SET)  # no error


@pytest.mark.parametrize(
    ("training", "val", "test", "words"),
    [
        (["randomized"], ["val_rotor_70", "payload_60"], STUDY_TEST_SET, "validation scenario 'payload_60'"),
        (["randomized"], ["val_rotor_70"], ["val_rotor_70+wind_dryden"], "'val_rotor_70+wind_dryden'"),
        (["randomized"], ["randomized"], [], "training scenario 'randomized'"),
        (["motor_lag"], [], STUDY_TEST_SET, "training scenario 'motor_lag'"),
    ],
)  # fmt: skip
def test_overlapping_sets_are_refused_in_one_line(training, val, test, words):
    with pytest.raises(ConfigError) as err:
        sc.check_disjoint(training, val, test)
    assert words in str(err.value) and "\n" not in str(err.value)


def test_the_same_effects_under_another_name_overlap(tmp_path):
    copy = tmp_path / "my_lag.json"
    copy.write_text(json.dumps(sc.PRESETS["motor_lag"].to_dict() | {"name": "my_lag"}))
    with pytest.raises(ConfigError, match="overlap"):
        sc.check_disjoint(["randomized"], [str(copy)], ["motor_lag"])


def test_a_run_refuses_to_validate_on_its_training_scenario():
    with pytest.raises(ConfigError, match="overlap"):
        TrainConfig(scenario="val_inertia_170", validate_every=100)
    TrainConfig(scenario="val_inertia_170")  # without validation: fine


# ------------------------------------------------------------------------------------
# Hand computations
def test_ratio_counts_an_early_end_as_at_least_crash_ratio():
    assert validation.ratio(0.02, 0.01, False) == pytest.approx(2.0)
    assert validation.ratio(0.02, 0.01, True) == validation.CRASH_RATIO
    assert validation.ratio(0.5, 0.01, True) == pytest.approx(50.0)
    # a flight that ended in its first 3 s has no settled part: its cost is NaN (the paper
    # run of the converged study crashed a validation flight so, at 1.4M steps)
    assert validation.ratio(math.nan, 0.01, True) == validation.CRASH_RATIO
    assert validation.ratio(math.inf, 0.01, False) == validation.CRASH_RATIO


def test_a_metrics_line_with_nan_is_written_with_nulls_and_says_which_keys(tmp_path):
    from mjpid.learning.run_folder import RunFolder

    run = RunFolder(tmp_path / "run")
    run.path.mkdir()
    run.append_metrics({"episode": 1, "charts/x": 1.5, "validation/a/cost_m": math.nan,
                        "trace/t": [1.0, math.inf]})  # fmt: skip
    run.append_metrics({"episode": 2, "charts/x": 2.5})
    first, second = (json.loads(x) for x in run.metrics_path.read_text().splitlines())
    assert first == {"episode": 1, "charts/x": 1.5, "validation/a/cost_m": None,
                     "trace/t": [1.0, None],
                     "charts/nonfinite_keys": ["trace/t", "validation/a/cost_m"]}  # fmt: skip
    assert second == {"episode": 2, "charts/x": 2.5}


def test_plateau_rule_by_hand():
    # best before 75 % of 100 steps: 1.0 (at 50); best now 0.99: 1 % < 2 % -> plateau
    assert validation.plateau([(25, 1.2), (50, 1.0), (100, 0.99)], 0.25, 0.02)
    # best now 0.97: 3 % -> still improving
    assert not validation.plateau([(25, 1.2), (50, 1.0), (100, 0.97)], 0.25, 0.02)
    # a worse last point keeps the best: (1.0 - 1.0) / 1.0 = 0 -> plateau
    assert validation.plateau([(50, 1.0), (100, 1.5)], 0.25, 0.02)
    assert not validation.plateau([(100, 1.0)], 0.25, 0.02)  # nothing before the window


def test_lr_schedule_by_hand():
    agent = AgentConfig(lr_decay_steps=1000, lr_final_fraction=0.1, lr_tuner=2e-3, lr_sysid=1e-3)
    assert lr_factor(agent, 0) == 1.0
    assert lr_factor(agent, 250) == pytest.approx(0.75)
    assert lr_factor(agent, 950) == pytest.approx(0.1)  # the floor
    assert lr_factor(AgentConfig(), 10**9) == 1.0
    p = [torch.nn.Parameter(torch.zeros(1)), torch.nn.Parameter(torch.zeros(1))]
    opt = torch.optim.Adam([{"params": [p[0]], "lr": 1.0}, {"params": [p[1]], "lr": 1.0}])
    set_learning_rates(opt, agent, 500)
    assert [g["lr"] for g in opt.param_groups] == pytest.approx([1e-3, 5e-4])


def test_normalized_advantages_by_hand():
    adv = torch.tensor([[1.0, 2.0, 3.0, 6.0], [0.1, -0.1, 0.1, -0.1]], dtype=torch.float64)
    got = normalized_advantages(adv).numpy()
    for row, x in zip(got, adv.numpy(), strict=True):
        mean = sum(x) / len(x)
        std = math.sqrt(sum((v - mean) ** 2 for v in x) / len(x))
        assert row == pytest.approx([(v - mean) / (std + 1e-8) for v in x])


def test_return_diagnostics_by_hand():
    rng = np.random.default_rng(0)
    adv, g, v = (torch.from_numpy(rng.normal(size=(2, 5))) for _ in range(3))
    mean = torch.from_numpy(rng.normal(scale=2.0, size=(2, 5, 3)))
    log_std = torch.tensor([[[-1.0, -2.0, -3.0]], [[0.0, 0.0, 0.0]]], dtype=torch.float64)
    d = return_diagnostics(adv, g, v, mean, log_std)
    a, gn, vn, m = adv.numpy(), g.numpy(), v.numpy(), mean.numpy()
    for i in range(2):
        assert d["adv_std"][i] == pytest.approx(np.std(a[i]))
        assert d["value_explained_var"][i] == pytest.approx(
            1 - np.var(gn[i] - vn[i]) / np.var(gn[i])
        )
        assert d["policy_mean_abs_f"][i] == pytest.approx(np.abs(m[i]).mean())
        assert d["saturated"][i] == pytest.approx(np.mean(np.abs(np.tanh(m[i])) > 0.95))
    assert d["log_std"].tolist() == pytest.approx([-2.0, 0.0])


def test_normalized_advantages_and_anchor_in_the_return_loss_by_hand():
    """The policy term with normalize_advantages and anchor_weight, recomputed step by
    step with numpy (the return tests' batch and by-hand GAE)."""
    from mjpid.learning import objectives as obj
    from mjpid.learning.nets import AgentNets
    from tests.test_objectives_return import STATIC, _gae_by_hand, _return_batch

    scales = obj.Scales.from_config(AgentConfig(), dt=0.01)
    torch.manual_seed(2)
    config = AgentConfig(objective="return", normalize_advantages=True, anchor_weight=0.3)
    nets = AgentNets.for_config(config)
    with torch.no_grad():
        nets.tuner.mlp.out.weight.normal_(0, 0.3)
    batch = _return_batch(n=6, segments=(3, 3))
    terms = obj.compute_losses(nets, batch, config, scales, STATIC)
    with torch.no_grad():
        reward = obj.return_reward(
            batch.errors_next, batch.u, batch.u_prev, scales, config.kappa, config.kappa_du
        ).numpy()
        v = nets.value(batch.value_input)[..., 0].numpy()
        v_next = nets.value(batch.value_input_next)[..., 0].numpy()
        mean = nets.tuner.mlp(batch.tuner_input).numpy()
        std = np.exp(nets.log_std.numpy())
    f = batch.action.numpy()
    logp = (-0.5 * ((f - mean) / std) ** 2 - np.log(std) - 0.5 * math.log(2 * math.pi)).sum(-1)
    entropy = (0.5 * math.log(2 * math.pi * math.e) + np.log(std)).sum(-1)
    boot = batch.bootstrap.numpy()[0]
    adv = np.stack(
        [
            _gae_by_hand(reward[a].tolist(), v[a], v_next[a], boot, (3, 3), config.gamma, 0.95)
            for a in range(4)
        ]
    )
    norm = (adv - adv.mean(1, keepdims=True)) / (adv.std(1, keepdims=True) + 1e-8)
    policy = -logp * norm - config.entropy_weight * entropy + 0.3 * (mean**2).sum(-1)
    value = config.value_coef * (v - (adv + v)) ** 2  # the returns use the raw advantages
    np.testing.assert_allclose(terms.tuner.numpy(), (policy + value).mean(1), rtol=1e-10)
    np.testing.assert_allclose(terms.diag["adv_std"].numpy(), adv.std(1), rtol=1e-10)


# ------------------------------------------------------------------------------------
# Validation during training, end to end
def tiny(**kw) -> TrainConfig:
    base = {
        "algo": "a2c",
        "workers": 1,
        "episodes": 3,
        "episode_seconds": 1.0,
        "scenario": "randomized",
        "seed": 1,
        "validate_every": 100,
        "validation_scenarios": ("val_inertia_170", "val_lag_sag"),
        "validation_seconds": 3.5,
        "agent": AgentConfig(objective="return"),
    }
    base.update(kw)
    return TrainConfig(**base)


def lines(run) -> list[dict]:
    return [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]


@pytest.mark.slow
def test_validation_logs_costs_keeps_the_best_and_caches_the_pid(tmp_path, monkeypatch):
    calls = []
    real = validation.pid_costs
    monkeypatch.setattr(validation, "pid_costs", lambda *a: calls.append(1) or real(*a))
    run = tmp_path / "run"
    train(tiny(), run, progress=False)
    logged = lines(run)
    assert all("validation/mean_ratio" in line for line in logged)  # 100 steps per episode
    for line in logged:
        ratios = [line[f"validation/{s}/ratio"] for s in ("val_inertia_170", "val_lag_sag")]
        assert line["validation/mean_ratio"] == pytest.approx(np.mean(ratios))
        assert line["validation/steps"] == line["charts/env_steps_total"]
    assert len(calls) == 1  # the static PID flew once
    pid = json.loads((run / validation.PID_CACHE_NAME).read_text())["cost_m"]
    first = logged[0]
    assert first["validation/val_lag_sag/ratio"] == pytest.approx(
        first["validation/val_lag_sag/cost_m"] / pid["val_lag_sag"]
    )
    best = min(line["validation/mean_ratio"] for line in logged)
    progress = load_checkpoint(run / validation.BEST_NAME)["progress"]
    assert progress["validation_mean_ratio"] == pytest.approx(best)
    assert logged[-1]["validation/best_mean_ratio"] == pytest.approx(best)
    assert json.loads((run / "stopped.json").read_text())["reason"].startswith("budget")
    # every validation's weights are kept, with that validation's numbers
    kept = validation.snapshot_paths(run)
    assert [s for s, _ in kept] == [line["validation/steps"] for line in logged]
    for (steps, path), line in zip(kept, logged, strict=True):
        p = load_checkpoint(path)["progress"]
        assert p["validation_steps"] == steps
        assert p["validation_mean_ratio"] == line["validation/mean_ratio"]
    best_at = logged[-1]["validation/best_steps"]
    best_nets = load_checkpoint(run / validation.BEST_NAME)["nets"]
    kept_nets = load_checkpoint(validation.snapshot_path(run, best_at))["nets"]
    assert all(torch.equal(best_nets[k], kept_nets[k]) for k in best_nets)

    # resume: the cached pid costs are used, best.pt and its value are kept; validation
    # weights of no kept line (a validation after the checkpoint) are removed
    stray = validation.snapshot_path(run, 999_999)
    stray.write_bytes(b"weights of a line the log dropped")
    before = (run / validation.BEST_NAME).read_bytes()
    train(tiny(episodes=4), run, resume=True, progress=False)
    assert len(calls) == 1
    logged = lines(run)
    assert len(logged) == 4
    new_best = min(line["validation/mean_ratio"] for line in logged)
    if new_best == best:
        assert (run / validation.BEST_NAME).read_bytes() == before
    assert logged[-1]["validation/best_mean_ratio"] == pytest.approx(new_best)
    assert not stray.exists()
    assert [s for s, _ in validation.snapshot_paths(run)] == [x["validation/steps"] for x in logged]


@pytest.mark.slow
def test_plateau_stops_the_run_and_says_why(tmp_path):
    run = tmp_path / "run"
    config = tiny(episodes=10, plateau_min_steps=200, plateau_tolerance=10.0)  # any change
    state = train(config, run, progress=False)
    assert state.episodes == 2  # the rule first applies at 200 steps: episode 2
    stopped = json.loads((run / "stopped.json").read_text())
    assert stopped["reason"].startswith("plateau") and stopped["episodes"] == 2
    assert lines(run)[-1]["charts/stop_reason"] == stopped["reason"]
    assert load_checkpoint(run)["progress"]["episodes"] == 2
    # a plateau is a normal end: a study run again takes the run as finished
    from mjpid.learning.run_folder import RunFolder

    assert RunFolder(run).status(config) == "finished"
    (run / "stopped.json").write_text(json.dumps({**stopped, "episodes": 1}))
    assert RunFolder(run).status(config) == "unfinished"  # not this checkpoint's stop


def test_plateau_needs_validation_and_flights_need_a_settled_part():
    with pytest.raises(ConfigError, match="validate_every"):
        TrainConfig(plateau_min_steps=100)
    with pytest.raises(ConfigError, match="settling window"):
        TrainConfig(validate_every=100, validation_seconds=2.0)


def test_the_robustness_study_refuses_overlapping_sets(tmp_path):
    import importlib.util

    script = Path(__file__).resolve().parents[1] / "train" / "robustness_plan.py"
    spec = importlib.util.spec_from_file_location("robustness_sets", script)
    robustness = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(robustness)

    plan = json.loads((robustness.DEFAULT_CONFIG).read_text())
    robustness.check_scenario_sets(plan)  # the committed plan is clean
    plan["scenarios"] = [*plan["scenarios"], "val_wind_2"]
    bad = tmp_path / "plan.json"
    bad.write_text(json.dumps(plan))
    with pytest.raises(ConfigError, match="overlap"):
        robustness.load_plan(bad, quick=False, seeds=None, episodes=None)
    plan["scenarios"], plan["oracles"] = ["nominal", "randomized"], {}
    bad.write_text(json.dumps(plan))
    with pytest.raises(ConfigError, match="training scenario 'randomized'"):
        robustness.load_plan(bad, quick=False, seeds=None, episodes=None)


def test_feedforward_washout_drops_a_standing_bias_by_hand():
    """A constant residual on z (an identifier biased by B m/s^2) feeds forward -B without
    a washout; with one, -(d_hat - d_slow), both first-order lags computed by hand, which
    tends to 0; a step in the residual is fed forward at once."""
    from mjpid.learning.disturbance import ResidualFilter

    dt, tau_f, tau_w, bias = 0.01, 0.2, 2.0, 0.5
    scale = [30.0, 30.0, 10.0, 5.0]
    plain = ResidualFilter(scale, dt, 0.1, tau_f, 10.0)
    washed = ResidualFilter(scale, dt, 0.1, tau_f, 10.0, washout_tau=tau_w)
    a_f, a_w = 1 - math.exp(-dt / tau_f), 1 - math.exp(-dt / tau_w)

    def step(f, b):
        f.predict(np.zeros(4))
        f.observe(np.array([0.0, 0.0, 0.0, b * dt * dt]))  # measured minus predicted

    d = slow = 0.0
    for f in (plain, washed):
        f.predict(np.zeros(4))  # the first observation has no prediction to compare
    for _ in range(3000):  # 30 s
        for f in (plain, washed):
            f.observe(np.array([0.0, 0.0, 0.0, bias * dt * dt]))
            f.predict(np.zeros(4))
        d += a_f * (bias - d)
        slow += a_w * (d - slow)
    assert plain.feedforward()[3] == pytest.approx(-bias, rel=1e-9)
    assert washed.feedforward()[3] == pytest.approx(-(d - slow), rel=1e-9, abs=1e-15)
    assert abs(washed.feedforward()[3]) < 1e-4 * bias
    assert washed.feedforward()[:3].tolist() == [0.0, 0.0, 0.0]
    for _ in range(50):  # a new 1 m/s^2 deficit: 0.5 s later most of it is fed forward
        step(washed, bias + 1.0)
    assert -washed.feedforward()[3] == pytest.approx(1.0, abs=0.3)


def _robustness():
    import importlib.util

    script = Path(__file__).resolve().parents[1] / "train" / "robustness.py"
    spec = importlib.util.spec_from_file_location("robustness_converged", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_converged_study_plan_loads_and_every_run_validates():
    import importlib

    robustness = _robustness()
    study = importlib.import_module("robustness_plan")  # beside the script, on its sys.path
    plan = study.load_plan(
        study.HERE / "configs" / "converged.json", quick=False, seeds=None, episodes=None
    )
    assert study.check_buildable(plan) == {}
    for variant in plan["variants"]:
        for algo in plan["algos"]:
            config = study.train_config(plan, variant, algo, 0)
            assert config.validate_every == 200_000 and config.plateau_min_steps == 1_000_000
            assert config.envs == 16  # batched: 2 workers x 16 (A3C), 16 lockstep (A2C)
            assert config.episodes * config.episode_seconds * 100 == 10_000_000
    assert robustness.learned_specs([{"path": "/nowhere/run"}], False) == ["/nowhere/run"]


def test_a_study_without_training_refuses_or_leaves_out_runs_never_trained(tmp_path, capsys):
    robustness = _robustness()
    plan = robustness.load_plan(
        robustness.DEFAULT_CONFIG.parent / "converged.json", quick=True,
        seeds=2, episodes=None, variants=["return"], algos=["a2c"],
    )  # fmt: skip
    with pytest.raises(ConfigError, match=r"has no training yet.*--only-trained"):
        robustness.train_all(plan, tmp_path, train=False)
    capsys.readouterr()
    runs, left_out = robustness.train_all(plan, tmp_path, train=False, only_trained=True)
    assert runs == [] and left_out == ["a2c_return_s0", "a2c_return_s1"]
    said = capsys.readouterr().out
    assert "(i) 2 runs: 0 finished, 0 unfinished (taken as they stand, --no-train), 2 never" in said


@pytest.mark.slow
def test_the_converged_study_runs_quick(tmp_path):
    import subprocess
    import sys

    script = Path(__file__).resolve().parents[1] / "train" / "robustness.py"
    common = [sys.executable, str(script), "--config",
              str(script.parent / "configs" / "converged.json"), "--quick", "--variants",
              "return_ff", "--baselines", "pid", "--workers", "1"]  # fmt: skip
    # A3C's run trained alone (--algos, --train-only), then taken in by the whole study
    side = tmp_path / "a3c_only"
    done = subprocess.run(
        [*common, "--algos", "a3c", "--train-only", "--out", str(side)],
        capture_output=True, text=True, timeout=1200,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert sorted(p.name for p in (side / "runs").iterdir()) == ["a3c_return_ff_s0"]
    assert not (side / "report.md").exists()
    out = tmp_path / "c"
    done = subprocess.run(
        [*common, "--runs-from", str(side), "--out", str(out)],
        capture_output=True, text=True, timeout=1200,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert "took 1 finished run(s) from" in done.stdout
    assert "a3c_return_ff_s0: 2 episodes" in done.stdout and "trained earlier" in done.stdout
    taken, source = out / "runs" / "a3c_return_ff_s0", side / "runs" / "a3c_return_ff_s0"
    assert (taken / "metrics.jsonl").read_bytes() == (source / "metrics.jsonl").read_bytes()
    # --no-train on a finished study: nothing trained or flown again, the same numbers
    first = json.loads((out / "summary.json").read_text())
    again = subprocess.run(
        [*common, "--no-train", "--out", str(out)], capture_output=True, text=True, timeout=1200
    )
    assert again.returncode == 0, again.stderr[-2000:]
    assert again.stdout.count("trained earlier") == 2
    assert json.loads((out / "summary.json").read_text())["matrix"] == first["matrix"]
    summary = json.loads((out / "summary.json").read_text())
    assert {r["variant"] for r in summary["runs"]} == {"return_ff"}
    assert (out / "report.md").exists()
    # --quick validates at every episode: each run's best.pt is what flies, by its run's name
    for run in summary["runs"]:
        assert not Path(run["path"]).is_absolute()  # relative to the study folder
        assert (out / run["path"] / "best.pt").exists()
    labels = set(json.loads((out / "matrix" / "mujoco" / "matrix.json").read_text())["labels"])
    assert {f"{r['name']} (best)" for r in summary["runs"]} <= labels
    for algo in ("A3C", "A2C"):
        cells = summary["matrix"]["mujoco"][f"{algo} return_ff"]
        assert all(cell is not None and cell["members"] == 1 for cell in cells.values())
    # the test curves: every validation's weights flown on the held-out set
    for curve in summary["curves"]:
        assert curve["points"] and all(p["test"] is not None for p in curve["points"])
    assert (out / "curves.png").exists() and "## Learning curves" in (out / "report.md").read_text()
    # a plan with a variant never trained, flown with --only-trained: its runs are left out
    # and the report is written without them (the claims and the figures skip it)
    partial = tmp_path / "partial"
    left = subprocess.run(
        [*common[:-5], "return_ff,return", *common[-4:], "--no-train", "--only-trained",
         "--runs-from", str(out), "--out", str(partial)],
        capture_output=True, text=True, timeout=1200,
    )  # fmt: skip
    assert left.returncode == 0, left.stderr[-2000:]
    summary = json.loads((partial / "summary.json").read_text())
    assert {r["variant"] for r in summary["runs"]} == {"return_ff"}
    assert sorted(summary["left_out"]) == ["a2c_return_s0", "a3c_return_s0"]
    assert [c["variant"] for c in summary["claims"]] == ["return_ff"]
    report = (partial / "report.md").read_text()
    assert "Left out, without runs of both algorithms: return." in report
