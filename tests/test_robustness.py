"""train/robustness.py: its plan, the aggregation over training seeds by hand, what it
leaves out, and a tiny study end to end."""

from __future__ import annotations

import importlib
import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mjpid.errors import ConfigError

SCRIPT = Path(__file__).resolve().parents[1] / "train" / "robustness.py"


def _load_script():
    spec = importlib.util.spec_from_file_location("robustness", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


rb = _load_script()
# The study's plan and report, beside the script (which put train/ on sys.path).
rp = importlib.import_module("robustness_plan")
rr = importlib.import_module("robustness_report")


def _plan(tmp_path, **changes) -> Path:
    plan = json.loads(rp.DEFAULT_CONFIG.read_text())
    plan.update(changes)
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(plan))
    return path


def test_the_committed_plan_and_quick():
    plan = rp.load_plan(rp.DEFAULT_CONFIG, quick=False, seeds=None, episodes=None)
    assert plan["seeds"] >= 3 and plan["algos"] == ["a3c", "a2c"]
    assert {"paper", "tracking", "return"} <= set(plan["variants"])
    assert plan["train"]["scenario"] == "randomized"
    assert set(plan["backends"]) == {"mujoco", "eq1"}
    # Files in the plan are made absolute against the repository root (if there).
    root = SCRIPT.parents[1]
    assert rp._rooted("gains:train/configs/a3c.json") == f"gains:{root}/train/configs/a3c.json"
    assert rp._rooted("train/configs/a3c.json") == f"{root}/train/configs/a3c.json"
    assert rp._rooted("gains:not/there.json") == "gains:not/there.json"
    assert rp._rooted("pid") == "pid"
    quick = rp.load_plan(rp.DEFAULT_CONFIG, quick=True, seeds=None, episodes=4)
    assert quick["seeds"] == 1 and quick["train"]["episodes"] == 4
    assert quick["train"]["scenario"] == "randomized"  # kept: only the listed knobs change
    assert set(quick["oracles"]) <= set(quick["scenarios"]) == {"nominal", "payload_60_step"}


XY_PLAN = SCRIPT.parents[0] / "configs" / "robustness_xy_horizon.json"


def test_the_six_agent_and_horizon_plan_is_apart_and_buildable():
    main = rp.load_plan(rp.DEFAULT_CONFIG, quick=False, seeds=None, episodes=None)
    xy = rp.load_plan(XY_PLAN, quick=False, seeds=None, episodes=None)
    assert not any(
        v.get("outer_agents") or v["objective"] == "horizon" for v in main["variants"].values()
    )
    assert {"return_xy", "return_xy_ff", "horizon", "horizon_xy", "horizon_nominal"} <= set(
        xy["variants"]
    )
    assert xy["variants"]["return"] == main["variants"]["return"]  # retrained alike, beside them
    assert any(b.endswith("best_fixed_xy_pm50.json") for b in xy["baselines"])
    assert rp.check_buildable(xy) == {}


def test_a_part_of_the_plan_is_chosen_by_name():
    plan = rp.load_plan(
        XY_PLAN,
        quick=False,
        seeds=2,
        episodes=None,
        variants=["return_xy", "return"],
        baselines=["pid", "gains:mjpid/configs/gains/best_fixed_pm50.json"],
        backends=["mujoco"],
        online=False,
    )
    assert list(plan["variants"]) == ["return", "return_xy"]  # the plan's order
    assert plan["variants"]["return_xy"]["outer_agents"] is True
    assert plan["baselines"][0] == "pid" and plan["baselines"][1].endswith("best_fixed_pm50.json")
    assert plan["backends"] == {"mujoco": {"online": False}} and plan["seeds"] == 2
    for key, names in (("variants", ["nope"]), ("baselines", ["pid", "x"]), ("backends", ["y"])):
        with pytest.raises(ConfigError, match=f"--{key}: not in the plan: {names[-1]} "):
            rp.load_plan(XY_PLAN, quick=False, seeds=None, episodes=None, **{key: names})
    with pytest.raises(ConfigError, match="baselines must include 'pid'"):
        rp.load_plan(
            rp.DEFAULT_CONFIG, quick=False, seeds=None, episodes=None, baselines=["pid_dob"]
        )
    args = rb.parse_args(["--out", "o", "--variants", "a,b", "--no-online"])
    assert args.variants == ["a", "b"] and args.no_online


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"colour": 1}, "unknown key(s) colour"),
        ({"baselines": ["pid_band"]}, "baselines must include 'pid'"),
        ({"oracles": {"wind_dryden": "pid"}, "scenarios": ["nominal"]}, "oracle scenario"),
        ({"seeds": 0}, "seeds must be a whole number >= 1"),
        ({"variants": {}}, "variants must be a non-empty object"),
    ],
)
def test_a_bad_plan_is_refused_in_one_line(tmp_path, changes, needle):
    with pytest.raises(ConfigError, match=None) as info:
        rp.load_plan(_plan(tmp_path, **changes), quick=False, seeds=None, episodes=None)
    assert needle in str(info.value) and "\n" not in str(info.value)


def test_what_cannot_be_built_is_listed_and_left_out(tmp_path):
    path = _plan(
        tmp_path,
        variants={"paper": {"objective": "paper"}, "bogus": {"objective": "bogus"}},
        baselines=["pid", "no_such_controller"],
        oracles={"nominal": "pid_band"},
        scenarios=["nominal"],
    )
    plan = rp.load_plan(path, quick=False, seeds=None, episodes=None)
    missing = rp.check_buildable(plan)
    assert set(missing) == {"variant bogus", "no_such_controller"}
    assert "objective must be one of" in missing["variant bogus"]
    kept = rp.drop_missing(plan, missing)
    assert list(kept["variants"]) == ["paper"] and kept["baselines"] == ["pid"]
    assert kept["oracles"] == {"nominal": "pid_band"}
    # The training config is the algorithm's file with the variant and the plan's run.
    config = rp.train_config(kept, "paper", "a3c", 2)
    assert (config.algo, config.workers, config.seed) == ("a3c", 2, 2)
    assert config.agent.objective == "paper" and config.scenario == "randomized"
    assert config.episode_seconds == plan["train"]["episode_seconds"]


def _flight(label, scenario, cost, *, terminated=False, peak=None, recovery=None):
    """One row of matrix.json's runs, with what `summarize` and the report read."""
    events = [] if peak is None else [{"peak_deviation_m": peak, "recovery_s": recovery}]
    return {
        "label": label, "task": "square", "scenario": scenario, "seed": 0,
        "headline_cost_m": cost, "terminated": terminated, "rmse_m": {"xyz": cost},
        "max_tilt_deg": 5.0, "control_effort": 1.0, "steady_state_error_m": {"z": None},
        "events": events,
    }  # fmt: skip


def _matrix(flights):
    from mjpid.apps.matrix_write import summarize

    labels = list(dict.fromkeys(f["label"] for f in flights))
    scenarios = list(dict.fromkeys(f["scenario"] for f in flights))
    return {"cells": summarize(flights, labels, ["square"], scenarios), "runs": flights}


def test_seeds_are_averaged_per_variant_and_compared_with_the_static_pid():
    plan = {
        "baselines": ["pid"],
        "variants": {"paper": {}},
        "algos": ["a3c"],
        "scenarios": ["nominal", "payload_60_step", "rotor_loss_60"],
        "oracles": {},
    }
    runs = [
        {"variant": "paper", "algo": "a3c", "seed": s, "path": f"/x/runs/a3c_paper_s{s}"}
        for s in range(3)
    ]
    s, lost = "payload_60_step", "rotor_loss_60"
    flights = [
        _flight("pid", "nominal", 0.010),
        _flight("pid", s, 0.020, peak=0.20, recovery=2.0),
        _flight("pid", lost, 0.500, terminated=True),
        _flight("a3c_paper_s0", "nominal", 0.010),
        _flight("a3c_paper_s1", "nominal", 0.012),
        _flight("a3c_paper_s2", "nominal", 0.014),
        _flight("a3c_paper_s0", s, 0.010, peak=0.10, recovery=1.0),
        _flight("a3c_paper_s1", s, 0.020, peak=0.20, recovery=None),
        _flight("a3c_paper_s2", s, 0.030, terminated=True),
        *(_flight(f"a3c_paper_s{k}", lost, 0.04 + 0.01 * k) for k in range(3)),
    ]
    data = {"mujoco": {"main": _matrix(flights), "oracles": {}}}
    table, text = rr.robustness_tables(plan, runs, data)
    a3c = table["mujoco"]["A3C paper"]
    # finished costs (0.010, 0.012, 0.014): 0.012 +- 0.002 (sample std); over pid's 0.010
    assert a3c["nominal"]["finished_cost_mean_m"] == pytest.approx(0.012)
    assert a3c["nominal"]["finished_cost_std_m"] == pytest.approx(0.002)
    assert a3c["nominal"]["ratio_mean"] == pytest.approx(1.2)
    assert a3c["nominal"]["ratio_std"] == pytest.approx(0.2)
    # the two that finished cost 0.015 +- 0.00707; ratios 0.5, 1.0 and the crash 10
    assert a3c[s]["finished_cost_mean_m"] == pytest.approx(0.015)
    assert a3c[s]["ratio_mean"] == pytest.approx((0.5 + 1.0 + 10.0) / 3)
    assert a3c[s]["terminated"] == 1 and a3c[s]["runs"] == 3
    assert a3c[s]["event_peak_m"][0] == pytest.approx(0.15)  # the two that finished
    assert a3c[s]["event_recovery_s"][0] == 1.0 and a3c[s]["event_unrecovered"] == 1
    # pid crashed on rotor_loss_60: nothing to compare with, and no held-out mean over it
    assert a3c[lost]["ratio_mean"] is None
    assert a3c[lost]["finished_cost_mean_m"] == pytest.approx(0.05)
    assert "A3C paper (online)" not in table["mujoco"]  # never flown: no column
    crashed = "**✗ 1/3 crashed**"
    assert (
        f"| A3C paper | 0.012 ± 0.002 (1.20×) | 0.015 ± 0.007 (3.83×) {crashed} | 0.050 ± 0.010 | 3.83× |"
        in text
    )
    assert "over the 1 held-out scenarios (not nominal) where pid flies" in text
    assert "| A3C paper | 0.150 / 1.00 (0.75× / 0.50×) (1 not back) **✗ 1/3 crashed** |" in text
    assert "| pid | 0.010 | 0.020 | – **✗ 1/1 crashed** | – |" in text
    # A seed that ended early has no event metrics; a scenario nobody flew has no cell.
    reference = rr.reference_flights(data["mujoco"]["main"])
    assert "event_peak_m" not in rr.aggregate(
        data["mujoco"]["main"], ["a3c_paper_s2"], s, reference
    )
    assert rr.aggregate(data["mujoco"]["main"], ["a3c_paper_s0"], "wind_dryden", reference) is None
    # A crash's score is its own, not its row's: another controller's costly flight of the
    # same scenario leaves the cell as it was (it once took the row's worst finished cost).
    plan["baselines"] = ["pid", "other"]
    other = [_flight("other", x, 0.9) for x in plan["scenarios"]]
    worse = {"mujoco": {"main": _matrix([*flights, *other]), "oracles": {}}}
    again = rr.robustness_tables(plan, runs, worse)[0]["mujoco"]["A3C paper"]
    assert again == a3c


def test_a_flight_is_scored_against_pids_flight_of_the_same_episode():
    pid = _flight("pid", "nominal", 0.010)
    assert rr.run_ratio(_flight("x", "nominal", 0.015), pid) == pytest.approx(1.5)
    assert rr.run_ratio(_flight("x", "nominal", 0.015, terminated=True), pid) == 10.0
    assert rr.run_ratio(_flight("x", "nominal", 0.9, terminated=True), pid) == pytest.approx(90)
    assert rr.run_ratio(_flight("x", "nominal", None, terminated=True), pid) == 10.0
    # nothing to compare: no cost of its own although it finished, or no pid flight to match
    assert rr.run_ratio(_flight("x", "nominal", None), pid) is None
    assert rr.run_ratio(_flight("x", "nominal", 0.015), _flight("pid", "nominal", None)) is None
    assert rr.run_ratio(_flight("x", "nominal", 0.015), {**pid, "terminated": True}) is None
    assert rr.run_ratio(_flight("x", "nominal", 0.015), None) is None


def _events_scenario(tmp_path) -> str:
    path = tmp_path / "pickup.json"
    path.write_text(
        json.dumps(
            {"name": "pickup", "effects": [{"type": "payload", "mass_fraction": 0.4, "at": 1.0}]}
        )
    )
    return str(path)


@pytest.mark.slow
def test_a_tiny_study_end_to_end(tmp_path):
    pickup = _events_scenario(tmp_path)
    plan = _plan(
        tmp_path,
        task="hover",
        seeds=1,
        train={"scenario": "randomized", "episode_seconds": 2.0, "episodes": 2},
        variants={"paper": {"objective": "paper"}, "tracking": {"objective": "tracking"}},
        baselines=["pid", "pid_band", "pid_missing"],
        oracles={pickup: "pid_band"},  # a stand-in schedule: flown on its scenario only
        scenarios=["nominal", pickup],
        backends={"mujoco": {"online": True}, "eq1": {"online": False}},
        eval_seconds=3.0,
    )
    out = tmp_path / "study"
    args = [sys.executable, str(SCRIPT), "--config", str(plan), "--out", str(out)]
    refused = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2 and "pid_missing" in refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1 and not out.exists()

    proc = subprocess.run(
        [*args, "--skip-missing", "--workers", "2"], capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert "pid_missing" in summary["missing"]
    assert sorted(r["name"] for r in summary["runs"]) == [
        "a2c_paper_s0", "a2c_tracking_s0", "a3c_paper_s0", "a3c_tracking_s0",
    ]  # fmt: skip
    for r in summary["runs"]:
        assert r["episodes"] == 2 and r["env_steps"] == 2 * 200
        assert (out / "runs" / r["name"] / "checkpoint.pt").exists()
    mujoco, eq1 = (
        json.loads((out / "matrix" / b / "matrix.json").read_text()) for b in ("mujoco", "eq1")
    )
    assert "a3c_paper_s0 (online)" in mujoco["labels"]
    assert not any("online" in x for x in eq1["labels"])  # eq1 flies frozen only
    oracle = json.loads((out / "matrix" / "mujoco" / "oracle_pickup" / "matrix.json").read_text())
    assert oracle["labels"] == ["pid", "pid_band"] and oracle["scenarios"] == [pickup]
    table = summary["matrix"]["mujoco"]
    assert table["oracle"]["nominal"] is None and table["oracle"][pickup]["members"] == 1
    assert set(table) >= {"pid", "pid_band", "A3C paper", "A2C tracking (online)", "oracle"}
    assert [c["variant"] for c in summary["claims"]] == ["paper", "tracking"]
    report = (out / "report.md").read_text()
    for heading in ("## Robustness matrix", "## Gains around the events", "## Training cost"):
        assert heading in report
    assert "pid_missing" in report
    assert (out / "gain_traces.png").stat().st_size > 20_000

    # --status reads the folder as it stands and writes nothing
    before = sorted((p, p.stat().st_mtime_ns) for p in out.rglob("*"))
    status = subprocess.run(
        [sys.executable, str(SCRIPT), "--status", "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert status.returncode == 0, status.stderr
    assert status.stdout.startswith(f"{out}: 4 runs (4 finished)\n")
    lines = dict(line.split(maxsplit=1) for line in status.stdout.splitlines()[1:5])
    assert lines["a3c_paper_s0"] == "finished, 2 episodes, 400 steps; its whole budget"
    assert sorted((p, p.stat().st_mtime_ns) for p in out.rglob("*")) == before
    # A run whose checkpoint is gone stopped before its end; held by a process, it is
    # training (that process's pid); a run never started is new.
    from mjpid.files import one_writer

    status_of = importlib.import_module("robustness_status").study_status
    (out / "runs" / "a2c_tracking_s0" / "checkpoint.pt").unlink()
    gone = out / "runs" / "a3c_tracking_s0"
    gone.rename(tmp_path / "elsewhere")
    text = status_of(out)
    assert text.startswith(f"{out}: 4 runs (2 finished, 1 unfinished, 1 new)")
    lines = dict(line.split(maxsplit=1) for line in text.splitlines()[1:5])
    assert lines["a3c_tracking_s0"] == "new"
    assert lines["a2c_tracking_s0"].startswith("stopped before its end, 2 episodes")
    with one_writer(out / "runs" / "a2c_tracking_s0", "test"):
        text = status_of(out)
    lines = dict(line.split(maxsplit=1) for line in text.splitlines()[1:5])
    assert lines["a2c_tracking_s0"].startswith(f"training (pid {os.getpid()}), 2 episodes")
    assert "(2 finished, 1 training, 1 new)" in text
    refused = subprocess.run(
        [sys.executable, str(SCRIPT), "--status", "--out", str(tmp_path / "elsewhere")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert refused.returncode == 2 and "holds no study (no plan.json)" in refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1


def test_the_first_difference_of_two_plans_is_named():
    a = {"seeds": 1, "train": {"episodes": 2, "scenario": "randomized"}, "scenarios": ["x", "y"]}
    assert rp.first_difference(a, json.loads(json.dumps(a))) is None
    assert rp.first_difference(a, {**a, "train": {**a["train"], "episodes": 3}}) == (
        "train.episodes", 2, 3,
    )  # fmt: skip
    assert rp.first_difference(a, {**a, "scenarios": ["x", "z"]}) == ("scenarios.1", "y", "z")
    assert rp.first_difference(a, {**a, "scenarios": ["x"]}) == ("scenarios", ["x", "y"], ["x"])
    assert rp.first_difference(a, {**a, "extra": 1}) == ("extra", None, 1)


def test_a_study_folder_is_claimed_once_and_refused_for_another_plan(tmp_path):
    plan = rp.load_plan(rp.DEFAULT_CONFIG, quick=True, seeds=None, episodes=None)
    out = tmp_path / "study"
    out.mkdir()
    assert rp.claim_folder(out, plan, {}) is False  # new: the plan recorded
    assert rp.claim_folder(out, plan, {}) is True  # the same plan: resume
    reworded = {**plan, "about": plan["about"] + " Reworded."}
    assert rp.claim_folder(out, reworded, {}) is True  # the description is not the plan
    # The plan's files are kept relative to the repository root, so that the folder
    # resumes from any checkout; one recorded with absolute paths (before) resumes too.
    assert any(str(rp.ROOT) in c for c in plan["baselines"])  # rooted where it runs
    saved = json.loads((out / "plan.json").read_text())
    assert str(rp.ROOT) not in json.dumps(saved)
    assert "gains:mjpid/configs/gains/best_fixed_pm50.json" in saved["plan"]["baselines"]
    (out / "plan.json").write_text(json.dumps({**saved, "plan": plan}))
    assert rp.claim_folder(out, plan, {}) is True
    other = {**plan, "eval_seeds": plan["eval_seeds"] + 1}
    with pytest.raises(ConfigError) as info:
        rp.claim_folder(out, other, {})
    text = str(info.value)
    assert "another plan: eval_seeds is 1 there, 2 now" in text and "\n" not in text
    with pytest.raises(ConfigError, match=r"missing\.pid_dob is"):
        rp.claim_folder(out, plan, {"pid_dob": "unknown controller"})
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="not empty and holds no study plan"):
        rp.claim_folder(foreign, plan, {})
    assert (foreign / "notes.txt").read_text() == "mine"


QUICK_PART = ("--quick", "--variants", "paper", "--baselines", "pid", "--backends", "mujoco",
              "--no-online", "--episodes", "4", "--workers", "1")  # fmt: skip


def _episodes_in(run: Path) -> list[int]:
    lines = (run / "metrics.jsonl").read_text().splitlines()
    return [json.loads(line)["episode"] for line in lines]


def _until(condition, proc, timeout: float = 600) -> None:
    import time

    deadline = time.monotonic() + timeout
    while not condition():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def _report_matrix(path: Path) -> list[str]:
    """report.md's robustness matrix and event tables, without the A3C rows (A3C is not
    reproducible) and without the command, the times and the training cost (wall times)."""
    lines = path.read_text().splitlines()
    lines = lines[lines.index("## Robustness matrix") : lines.index("## Training cost")]
    return [x for x in lines if "A3C" not in x]


def _assert_same_to_round_off(a, b, where: str = "") -> None:
    """a == b, but floats only to 1e-9 relative (1e-12 absolute): the same keys, lengths,
    strings and flags."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for key in a:
            _assert_same_to_round_off(a[key], b[key], f"{where}/{key}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same_to_round_off(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and not isinstance(b, bool) and isinstance(b, int | float):
        assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12), f"{where}: {a} != {b}"
    else:
        assert a == b and type(a) is type(b), f"{where}: {a!r} != {b!r}"


def test_same_to_round_off_tells_round_off_from_a_difference():
    _assert_same_to_round_off(
        {"c": [0.02627616706548588, "pid", 3]}, {"c": [0.02627616706548584, "pid", 3]}
    )
    for other in ({"c": [0.0262762, "pid", 3]}, {"c": [0.02627616706548588, "pd", 3]},
                  {"c": [0.02627616706548588, "pid"]}, {"d": [0.02627616706548588, "pid", 3]}):  # fmt: skip
        with pytest.raises(AssertionError):
            _assert_same_to_round_off({"c": [0.02627616706548588, "pid", 3]}, other)


@pytest.mark.slow
def test_a_study_killed_twice_resumes_each_run_trained_once_each_episode_flown_once(tmp_path):
    import os
    import signal

    def study(out, **kw):
        return subprocess.Popen(
            [sys.executable, str(SCRIPT), *QUICK_PART, "--out", str(out)], text=True,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True, **kw,
        )  # fmt: skip

    whole = tmp_path / "whole"  # uninterrupted, for comparison
    proc = study(whole)
    out, err = proc.communicate(timeout=900)
    assert proc.returncode == 0, err

    part = tmp_path / "part"
    a3c, a2c = part / "runs" / "a3c_paper_s0", part / "runs" / "a2c_paper_s0"
    # 1. Stopped (SIGTERM, as a scheduler does) in the first run after its first episode:
    # train saves a checkpoint there.
    proc = study(part)
    _until(lambda: (a3c / "metrics.jsonl").exists(), proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 143, err
    assert "run the same command to resume" in err
    stopped_at = len(_episodes_in(a3c))
    assert 1 <= stopped_at < 4 and not a2c.exists()

    # 2. Killed outright (SIGKILL, the matrix's workers too) after the matrix flew an episode.
    log = part / "matrix" / "mujoco" / "episodes.jsonl"
    proc = study(part)
    _until(lambda: log.exists() and log.read_text().count("\n") >= 1, proc)
    os.killpg(proc.pid, signal.SIGKILL)
    out, _ = proc.communicate(timeout=60)
    assert "resuming the study" in out
    flown_before = log.read_text().splitlines(keepends=True)
    flown_before = [line for line in flown_before if line.endswith("\n")]
    checkpoints = {r: (r / "checkpoint.pt").read_bytes() for r in (a3c, a2c)}

    # 3. Run to the end.
    proc = study(part)
    out, err = proc.communicate(timeout=900)
    assert proc.returncode == 0, err
    assert "(i) 2 runs: 2 finished, 0 to train" in out
    assert "a3c_paper_s0: 4 episodes, 1200 steps, trained earlier" in out
    assert "a2c_paper_s0: 4 episodes, 1200 steps, trained earlier" in out
    # Each run trained once: every episode logged once, the first run resumed from its
    # checkpoint (not started again), no run trained in the last session.
    for run in (a3c, a2c):
        assert _episodes_in(run) == [1, 2, 3, 4]
        assert (run / "checkpoint.pt").read_bytes() == checkpoints[run]
    config = json.loads((a3c / "config.json").read_text())
    assert config["resumed_from_episode"] == stopped_at
    # Each matrix episode flown once, the ones from before the kill kept as they were.
    lines = log.read_text().splitlines(keepends=True)
    assert lines[: len(flown_before)] == flown_before
    keys = [json.loads(line)["key"] for line in lines]
    assert len(keys) == len(set(keys)) == 3 * 2  # 3 controllers x 2 scenarios x 1 seed

    # The same results as the uninterrupted study where training is deterministic (A2C,
    # never interrupted here; the static PID). A3C is not reproducible even uninterrupted.
    # To round-off: the resumed matrix flies what is left in other batches than the whole
    # study did, which moves the last bits (seen: 1e-16 relative in pid's costs).
    def rows(folder, label):
        data = json.loads((folder / "matrix" / "mujoco" / "matrix.json").read_text())
        return [
            {k: v for k, v in r.items() if k not in ("wall_s", "controller")}
            for r in data["runs"]
            if r["label"] == label
        ]

    for label in ("pid", "a2c_paper_s0"):
        assert rows(whole, label) != []
        _assert_same_to_round_off(rows(part, label), rows(whole, label))
    a, b = (json.loads((f / "summary.json").read_text()) for f in (part, whole))
    for group in ("pid", "A2C paper", "oracle"):
        _assert_same_to_round_off(a["matrix"]["mujoco"][group], b["matrix"]["mujoco"][group])
    assert _report_matrix(part / "report.md") == _report_matrix(whole / "report.md")
    assert len(_report_matrix(whole / "report.md")) > 10

    # 4. Another plan on the folder: refused in one line, before anything is done.
    refused = subprocess.run(
        [sys.executable, str(SCRIPT), *QUICK_PART, "--episodes", "5", "--out", str(part)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1
    assert "another plan: train.episodes is 4 there, 5 now" in refused.stderr


def test_a_study_folder_in_use_is_refused_in_one_line(tmp_path):
    import os

    from mjpid.files import one_writer

    out = tmp_path / "study"
    with one_writer(out, "train/robustness.py"):  # what a running study holds
        proc = subprocess.run(
            [sys.executable, str(SCRIPT), *QUICK_PART, "--out", str(out)],
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert f"{out} is in use by another train/robustness.py (pid {os.getpid()})" in proc.stderr
    assert sorted(p.name for p in out.iterdir()) == [".lock"]  # nothing written


def test_the_training_table_gives_the_range_of_episodes_where_plateaus_differ():
    """Runs stopped at their plateaus ran different episode counts: the table says their
    range (it gave the first run's count as everyone's)."""
    plan = {"variants": {"v": {}, "never": {}}, "algos": ["a3c", "a2c"]}
    runs = [
        {"variant": "v", "algo": "a3c", "workers": 2, "episodes": e, "env_steps": 4000 * e,
         "train_wall_s": 10.0 * e}
        for e in (902, 451, 301)
    ] + [{"variant": "v", "algo": "a2c", "workers": 1, "episodes": 256, "env_steps": 1_024_000,
          "train_wall_s": 100.0}]  # fmt: skip
    rows = rr.training_table(plan, runs).splitlines()[2:]
    assert rows[0].startswith("| v | A3C (2 worker(s)) | 3 | 301–902 | 2,205,333 | 5513.3 ± ")
    assert rows[1].startswith("| v | A2C (1 worker(s)) | 1 | 256 | 1,024,000 | 100.0")
    assert len(rows) == 2  # the variant without runs is left out
