"""The benchmark: the protocol's version guard, the scoring recomputed by hand, the crash
marks, the committed scorecards and leaderboard kept current, one writer per folder, and
the template benchmarked and ranked through the CLI alone."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from mjpid import cli
from mjpid.apps import benchmark as bm
from mjpid.apps import benchmark_protocol as bp
from mjpid.apps import leaderboard as lb
from mjpid.apps import scorecard as sc
from mjpid.errors import ConfigError
from mjpid.files import one_writer

from .docs_keys import documented_keys, missing_keys

REPO = Path(__file__).resolve().parents[1]
SCORECARDS = sorted((REPO / "docs" / "scorecards").glob("*.json"))


def test_the_protocol_file_is_the_version_it_says():
    # Changing protocol.json without a new number (and its fingerprint) fails here.
    data = json.loads(bp.PROTOCOL_FILE.read_text())
    assert bp.fingerprint(data) == bp.FINGERPRINTS[data["protocol"]]
    p = bp.load_protocol()
    assert p.version == data["protocol"] == max(bp.FINGERPRINTS)
    assert not set(p.tuning) & set(p.held_out) and p.held_out
    from mjpid.tasks import task_names
    from mjpid.tasks.scenarios import EVALUATION_PRESETS, get_scenario

    assert set(p.scenarios) <= set(EVALUATION_PRESETS) and set(p.tasks) <= set(task_names())
    # every event lies inside the episode, with time to recover
    assert all(t + 5.0 <= p.seconds for s in p.scenarios for t, _ in get_scenario(s).events)
    # the prose is not part of the fingerprint; anything else is
    assert bp.fingerprint({**data, "about": "reworded"}) == bp.fingerprint(data)
    assert bp.fingerprint({**data, "seeds": data["seeds"] + 1}) != bp.fingerprint(data)


def test_a_changed_protocol_with_the_old_number_is_refused(tmp_path, monkeypatch):
    data = json.loads(bp.PROTOCOL_FILE.read_text())
    data["crash_penalty"] = 2.0
    changed = tmp_path / "protocol.json"
    changed.write_text(json.dumps(data))
    monkeypatch.setattr(bp, "PROTOCOL_FILE", changed.resolve())
    with pytest.raises(ConfigError, match="changed without a new protocol number"):
        bp.load_protocol()


def _run(label, scenario, cost, *, task="square", seed=0, terminated=False, events=()):
    return {
        "label": label,
        "task": task,
        "scenario": scenario,
        "seed": seed,
        "headline_cost_m": cost,
        "terminated": terminated,
        "termination": "crash" if terminated else "time_limit",
        "rmse_m": {"xyz": 2 * cost},
        "waypoint_overshoot_pct": 10.0,
        "events": list(events),
    }


def _protocol(**kw):
    base = dict(
        version=1, fingerprint="x", reference="pid", backend="mujoco", tasks=("square", "figure_eight"),
        seconds=40.0, seeds=1, tuning=("nominal",), held_out=("payload_60_step", "wind_dryden"),
        crash_penalty=10.0,
    )  # fmt: skip
    return bp.Protocol(**(base | kw))


def test_the_score_recomputed_by_hand():
    p = _protocol()
    ev = [{"peak_deviation_m": 0.2, "recovery_s": 1.5}]
    runs = [
        _run("pid", "nominal", 0.02), _run("me", "nominal", 0.04),
        _run("pid", "nominal", 0.03, task="figure_eight"), _run("me", "nominal", 0.03, task="figure_eight"),
        _run("pid", "payload_60_step", 0.05, events=ev), _run("me", "payload_60_step", 0.9, terminated=True),
        _run("pid", "payload_60_step", 0.04, task="figure_eight"),
        _run("me", "payload_60_step", 0.02, task="figure_eight", events=ev),
        _run("pid", "wind_dryden", 0.1, terminated=True), _run("me", "wind_dryden", 0.05),
        _run("pid", "wind_dryden", 0.1, task="figure_eight", terminated=True),
        _run("me", "wind_dryden", 0.1, task="figure_eight", terminated=True),
    ]  # fmt: skip
    card = sc.scorecard(runs, "me", "pid", p)
    by = {s["scenario"]: s for s in card["scenarios"]}
    # nominal: ratios 2 and 1 -> sqrt(2)
    assert by["nominal"]["relative_cost"] == pytest.approx(math.sqrt(2))
    # payload: crashed alone -> 10; 0.02 / 0.04 = 0.5 -> sqrt(5)
    assert by["payload_60_step"]["relative_cost"] == pytest.approx(math.sqrt(5))
    assert by["payload_60_step"]["crashed"] == 1 and by["payload_60_step"]["finished"] == 1
    assert by["payload_60_step"]["cost_m"] == pytest.approx(0.02)  # its own finished run only
    assert by["payload_60_step"]["event_peak_m"] == pytest.approx(0.2)
    # wind: only pid ended early -> 1/10; both -> 1
    assert by["wind_dryden"]["relative_cost"] == pytest.approx(math.sqrt(0.1))
    # the score: the geometric mean of the four held-out ratios (10, 0.5, 0.1, 1)
    assert card["score"] == pytest.approx((10 * 0.5 * 0.1 * 1) ** 0.25)
    assert card["tuning_score"] == pytest.approx(math.sqrt(2))
    assert card["crashed"] == {"held_out": 2, "tuning": 0, "runs": 6}
    # the reference against itself scores 1, crashes or not
    assert sc.scorecard(runs, "pid", "pid", p)["score"] == pytest.approx(1.0)


def _card(runs, label="me"):
    card = sc.scorecard(runs, label, "pid", _protocol(tasks=("square",)))
    card["controller"] = {
        "spec": label,
        "label": label,
        "name": label,
        "class": "x.Y",
        "metadata": {},
    }
    card["run"] = {
        "wall_s": 1.0,
        "workers": 1,
        "date": "d",
        "mjpid_version": "0",
        "git_commit": None,
    }
    return card


def test_a_crash_reads_as_a_crash_in_the_scorecard():
    runs = [
        _run("pid", "nominal", 0.02), _run("me", "nominal", 0.04),
        _run("pid", "payload_60_step", 0.05), _run("me", "payload_60_step", 0.9, terminated=True),
        _run("pid", "wind_dryden", 0.1), _run("me", "wind_dryden", 0.1),
    ]  # fmt: skip
    text = sc.scorecard_markdown(_card(runs))
    row = next(line for line in text.splitlines() if line.startswith("| payload_60_step"))
    # its own cost (0.9, of the crashed flight) nowhere, the penalty said, the mark shown
    assert (
        row
        == "| payload_60_step | held-out | 10.000 (✗ at 10×) | ✗ 1/1 crashed | – | – | – | – | – |"
    )
    nominal = next(line for line in text.splitlines() if line.startswith("| nominal"))
    assert nominal.startswith("| nominal | tuning | 2.000 | 0 | 0.040 | 0.080 | 10.0 |")


def test_the_leaderboard_ranks_and_marks_crashes(tmp_path):
    runs = [_run("pid", s, 0.02) for s in ("nominal", "payload_60_step", "wind_dryden")]
    good = [_run("good", s, 0.01) for s in ("nominal", "payload_60_step", "wind_dryden")]
    bad = [_run("bad", "nominal", 0.01), _run("bad", "payload_60_step", 0.01, terminated=True),
           _run("bad", "wind_dryden", 0.01)]  # fmt: skip
    cards = [("bad.json", _card(runs + bad, "bad")), ("good.json", _card(runs + good, "good"))]
    text = lb.leaderboard_markdown(cards, _protocol())
    rows = [line for line in text.splitlines() if line.startswith("| ") and line[2].isdigit()]
    assert rows[0].startswith("| 1 | [good](good.json) | 0.500 | 0 |")
    # bad: held-out ratios 10 and 0.5 -> sqrt(5) = 2.236
    assert rows[1].startswith("| 2 | [bad](bad.json) | 2.236 | ✗ 1/2 crashed |")


def test_committed_scorecards_are_of_the_current_protocol():
    # A scorecard of an older protocol (or of a changed protocol file) fails here:
    # regenerate with `make scorecard SPEC=...` (docs/benchmark.md).
    assert SCORECARDS, "no scorecards committed in docs/scorecards/"
    protocol = bp.load_protocol()
    for path in SCORECARDS:
        card = lb.load_scorecard(path, protocol)
        assert card["protocol"] == protocol.version and not card["quick"]
        assert card["run"]["git_commit"], path  # each says which code earned it


def test_a_stale_scorecard_is_refused_in_one_line(tmp_path):
    card = json.loads(SCORECARDS[0].read_text())
    stale = tmp_path / "stale.json"
    stale.write_text(json.dumps({**card, "protocol": 0}))
    with pytest.raises(ConfigError, match=r"is stale: protocol 0, now 1"):
        lb.load_scorecard(stale)
    stale.write_text(json.dumps({**card, "protocol_fingerprint": "0" * 64}))
    with pytest.raises(ConfigError, match="same number, changed file"):
        lb.load_scorecard(stale)


def test_the_committed_leaderboard_is_regenerated_from_the_scorecards(tmp_path):
    out = tmp_path / "docs" / "leaderboard.md"
    copies = tmp_path / "docs" / "scorecards"
    copies.mkdir(parents=True)
    for p in SCORECARDS:
        shutil.copy(p, copies / p.name)
    text = lb.write_leaderboard(sorted(copies.glob("*.json")), out)
    assert (REPO / "docs" / "leaderboard.md").read_text() == text
    labels = {json.loads(p.read_text())["controller"]["label"] for p in SCORECARDS}
    assert {"pid", "pid_band", "pid_dob", "pid_dob4", "best_fixed_pm50"} <= labels


def test_one_writer_per_folder(tmp_path):
    busy = pytest.raises(ConfigError, match=r"in use by another benchmark")
    with one_writer(tmp_path, "benchmark"), busy, one_writer(tmp_path, "benchmark"):
        pass
    with one_writer(tmp_path, "benchmark"):  # released after the block
        pass


def test_a_held_folder_is_refused_before_any_flight(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(bm, "run_benchmark", lambda *a, **k: pytest.fail("flew"))
    holder = subprocess.Popen(
        [sys.executable, "-c",
         "import sys, time; from pathlib import Path; from mjpid.files import one_writer\n"
         f"with one_writer(Path({str(tmp_path)!r}), 'test'):\n"
         "    print('held', flush=True); time.sleep(60)"],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        assert cli.main(["benchmark", "pid", "--out", str(tmp_path), "--quick"]) == 2
    finally:
        holder.kill()
        holder.wait()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is in use by another" in err[0]


def _mjpid(*args):
    return subprocess.run(
        [sys.executable, "-m", "mjpid.cli", *args],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=REPO,
    )


def test_the_template_is_benchmarked_and_ranked_through_the_cli(tmp_path, cli):
    spec = "examples/my_controller.py:make"
    out = tmp_path / "bench"
    proc = _mjpid("benchmark", spec, "--out", str(out), "--quick", "--workers", "2")
    assert proc.returncode == 0, proc.stderr
    card = json.loads((out / "scorecard.json").read_text())
    assert (
        card["quick"]
        and card["protocol"] == 1
        and card["controller"]["label"] == "my_controller:make"
    )
    assert card["controller"]["class"] == "examples/my_controller.py:MyController"
    assert card["run"]["mjpid_version"] and "git_commit" in card["run"]
    assert {s["scenario"] for s in card["scenarios"]} == {"nominal", "payload_60_step"}
    assert missing_keys(card, documented_keys("scorecard")) == []  # docs/json.md holds
    # The scorecard agrees with the matrix it flew, recomputed from matrix.json
    runs = json.loads((out / "matrix" / "matrix.json").read_text())["runs"]
    cost = {r["label"]: r["headline_cost_m"] for r in runs if r["scenario"] == "payload_60_step"}
    held = next(s for s in card["scenarios"] if s["scenario"] == "payload_60_step")
    if not held["crashed"]:
        assert held["relative_cost"] == pytest.approx(cost["my_controller:make"] / cost["pid"])
    assert (out / "scorecard.md").read_text().startswith("# Scorecard: my_controller:make")
    board = tmp_path / "board.md"
    ranked = cli("leaderboard", "--quick", str(out / "scorecard.json"), "--out", str(board))
    assert ranked.returncode == 0, ranked.stderr
    assert "| 1 | [my_controller:make](bench/scorecard.json) |" in board.read_text()
    # A --quick scorecard is no protocol result: the real leaderboard refuses it
    refused = cli("leaderboard", str(out / "scorecard.json"), "--out", str(board))
    assert refused.returncode == 2 and "is a --quick one" in refused.stderr


@pytest.mark.slow
def test_the_template_on_the_full_protocol_joins_the_committed_leaderboard(tmp_path):
    out = tmp_path / "bench"
    proc = _mjpid(
        "benchmark", "examples/my_controller.py:make", "--out", str(out), "--workers", "2"
    )
    assert proc.returncode == 0, proc.stderr
    board = tmp_path / "board.md"
    cards = [str(p) for p in SCORECARDS] + [str(out / "scorecard.json")]
    ranked = _mjpid("leaderboard", *cards, "--out", str(board))
    assert ranked.returncode == 0, ranked.stderr
    text = board.read_text()
    assert "my_controller:make" in text and "[pid]" in text
