"""`mjpid matrix`: the cell statistics by hand, bad input, and a small run end to end."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mjpid.apps.matrix_plan import controller_label, parse_controller
from mjpid.apps.matrix_write import markdown, summarize


def _row(label, cost, *, terminated=False, seed=0, events=()):
    return {
        "controller": label,
        "label": label,
        "task": "square",
        "scenario": "payload_60",
        "seed": seed,
        "headline_cost_m": cost,
        "rmse_m": {"xyz": cost + 0.3},
        "terminated": terminated,
        "max_tilt_deg": 25.0,
        "control_effort": 0.1,
        "steady_state_error_m": {"x": 0.0, "y": 0.0, "z": 0.5 * cost},
        "events": list(events),
    }


def test_a_cell_counts_an_early_end_and_costs_its_own_finished_runs():
    rows = [
        _row("pid", 0.02, seed=0, events=[{"peak_deviation_m": 0.2, "recovery_s": 2.0}]),
        _row("pid", 0.04, seed=1, events=[{"peak_deviation_m": 0.4, "recovery_s": None}]),
        _row("old", 0.10, seed=0),
        _row("old", 0.01, seed=1, terminated=True),  # crashed: counted, never averaged in
    ]
    cells = summarize(rows, ["pid", "old"], ["square"], ["payload_60"])
    pid, old = cells
    assert old["terminated"] == 1 and pid["terminated"] == 0
    assert pid["event_peak_mean_m"] == pytest.approx(0.3)
    assert pid["event_recovery_mean_s"] == 2.0 and pid["event_unrecovered"] == 1
    assert old["steady_state_z_mean_m"] == pytest.approx(0.05)  # the finished seed only
    # The cell's own finished runs only (old: seed 0's 0.10); pid: 0.03 +- 0.01
    assert old["finished"] == 1 and old["finished_cost_mean_m"] == pytest.approx(0.10)
    assert pid["finished"] == 2 and pid["finished_cost_mean_m"] == pytest.approx(0.03)
    assert pid["finished_cost_std_m"] == pytest.approx(0.01) and old["finished_cost_std_m"] == 0
    assert "cost_mean_m" not in old  # no crash scored with another run's cost
    table = markdown(cells, ["pid", "old"], ["square"], ["payload_60"], 2)
    # A crash reads as a crash: no ratio that could pass for a score, the mark in bold.
    assert (
        "| payload_60 | 0.030 ± 0.010 | 0.100 ± 0.000 **✗ 1/2 crashed** (cost of 1 finished) |"
        in table
    )
    assert "| square | payload_60 | 0.300 / 2.00 (1 not back) | – |" in table


def test_a_cell_whose_runs_all_crashed_shows_no_cost():
    rows = [
        _row("pid", 0.02, seed=0, events=[{"peak_deviation_m": 0.2, "recovery_s": 2.0}]),
        _row("pid", 0.04, seed=1, events=[{"peak_deviation_m": 0.4, "recovery_s": 1.0}]),
        _row("old", 0.50, seed=0, terminated=True),
        _row("old", 0.70, seed=1, terminated=True),
    ]
    cells = summarize(rows, ["pid", "old"], ["square"], ["payload_60"])
    _, old = cells
    assert old["finished"] == 0 and old["finished_cost_mean_m"] is None
    table = markdown(cells, ["pid", "old"], ["square"], ["payload_60"], 2)
    assert "| payload_60 | 0.030 ± 0.010 | **✗ 2/2 crashed** |" in table
    assert "| square | payload_60 | 0.300 / 1.50 | **✗ 2/2 crashed** |" in table
    assert "0.04" not in table.split("**square**")[1].split("Scenario events")[0]
    # Nor, beside a crashed reference, a ratio
    rows = [{**r, "terminated": r["label"] == "pid" and r["seed"] == 0} for r in rows]
    cells = summarize(rows, ["pid", "old"], ["square"], ["payload_60"])
    table = markdown(cells, ["pid", "old"], ["square"], ["payload_60"], 2)
    assert (
        "| payload_60 | 0.040 ± 0.000 **✗ 1/2 crashed** (cost of 1 finished) | 0.600 ± 0.100 |"
        in table
    )


def _mjpid(*args):
    return subprocess.run(
        [sys.executable, "-m", "mjpid.cli", *args], capture_output=True, text=True, timeout=300
    )


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("--scenarios", "windy"), "unknown scenario 'windy'"),
        (("--tasks", "loop"), "unknown task 'loop'"),
        (("--controllers", "lqr"), "unknown controller 'lqr'"),
        (("--seeds", "0"), "--seeds must be >= 1"),
        (("--controllers", "online:pid"), "--online applies to learned controllers"),
        (("--backend", "mujoco,warp"), "unknown backend 'warp'"),
        (("--backend", "eq1,eq1"), "names a backend twice"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, cli, args, needle):
    proc = cli("matrix", "--out", str(tmp_path / "m"), *args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
    assert not (tmp_path / "m").exists()


def test_a_small_matrix_end_to_end(tmp_path):
    out = tmp_path / "m"
    proc = _mjpid(
        "matrix",
        *("--controllers", "pid,pid_band", "--scenarios", "nominal,payload_60"),
        *("--tasks", "hover", "--seeds", "2", "--seconds", "2", "--workers", "2"),
        *("--out", str(out)),
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads((out / "matrix.json").read_text())
    assert len(data["runs"]) == 2 * 2 * 2
    assert {(r["label"], r["scenario"], r["seed"]) for r in data["runs"]} == {
        (c, s, k) for c in ("pid", "pid_band") for s in ("nominal", "payload_60") for k in (0, 1)
    }
    assert data["scenario_definitions"]["payload_60"]["effects"][0]["mass_fraction"] == 0.6
    table = (out / "matrix.md").read_text()
    assert "| nominal |" in table and "pid_band" in table
    assert (out / "matrix.png").stat().st_size > 10_000


def test_controller_specs_and_their_labels():
    assert parse_controller("online:runs/a3c_s0") == ("runs/a3c_s0", True)
    assert parse_controller("runs/a3c_s0") == ("runs/a3c_s0", False)
    assert controller_label("online:runs/a3c_s0") == "a3c_s0 (online)"
    assert controller_label("runs/a3c_s0/") == "a3c_s0"
    assert controller_label("gains:mjpid/configs/gains/best_fixed_pm50.json") == "best_fixed_pm50"
    assert controller_label("sb3:runs/sb3/ppo_gains.zip") == "ppo_gains.zip"
    assert controller_label("pid") == "pid"
    # a run's best-on-validation and validation weights are named by their run
    assert controller_label("out/runs/a2c_return_s1/best.pt") == "a2c_return_s1 (best)"
    snap = "out/runs/a3c_paper_s0/validated/steps_0000400000.pt"
    assert controller_label(snap) == "a3c_paper_s0 @400000"
    assert controller_label("runs/x/checkpoint.pt") == "checkpoint.pt"


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A checkpoint after one 2 s A2C episode (its gains already differ from K^s)."""
    from mjpid.learning.config import TrainConfig
    from mjpid.learning.train import train

    run = tmp_path_factory.mktemp("runs") / "a2c_tiny"
    config = TrainConfig.from_dict(
        {"algo": "a2c", "workers": 1, "episodes": 1, "episode_seconds": 2.0, "task": "hover"}
    )
    train(config, run, progress=False)
    return run


@pytest.mark.slow
def test_frozen_and_online_checkpoints_on_two_backends_keep_gain_traces(tmp_path, tiny_run):
    import numpy as np

    from mjpid.apps.evaluate import evaluate
    from mjpid.control import CascadePID
    from mjpid.paths import DEFAULT_SCENE
    from mjpid.sim.vehicle import load_model

    scenario = tmp_path / "events.json"
    scenario.write_text(
        json.dumps(
            {
                "name": "events",
                "effects": [
                    {"type": "payload", "mass_fraction": 0.3, "at": 1.0},
                    {"type": "rotor_fault", "rotors": [1], "efficiency": 0.8, "at": 2.0},
                ],
            }
        )
    )
    out = tmp_path / "m"
    proc = _mjpid(
        "matrix",
        *(
            "--controllers",
            f"pid,pid_dob,{tiny_run},online:{tiny_run}",
            "--scenarios",
            str(scenario),
        ),
        *("--tasks", "hover", "--seeds", "1", "--seconds", "3", "--workers", "2"),
        *("--backend", "mujoco,eq1", "--out", str(out)),
    )
    assert proc.returncode == 0, proc.stderr
    assert "## backend eq1" in proc.stdout
    for backend in ("mujoco", "eq1"):
        data = json.loads((out / backend / "matrix.json").read_text())
        assert data["backend"] == backend
        assert data["labels"] == ["pid", "pid_dob", "a2c_tiny", "a2c_tiny (online)"]
        runs = {r["label"]: r for r in data["runs"]}
        assert runs["a2c_tiny (online)"]["learning"] == "online"
        assert runs["a2c_tiny"]["learning"] == "frozen"
        assert (out / backend / "gain_traces.png").stat().st_size > 20_000
        for r in runs.values():
            assert [t["kind"] for t in r["traces"]] == ["payload_pickup", "rotor_fault"]
            for tr in r["traces"]:
                n = len(tr["time_s"])
                assert np.shape(tr["gain_multiplier"]) == (n, 4, 3)
                assert np.shape(tr["feedforward"]) == (n, 4)
        # The static PID flies K^s itself; the learned ones stay within K^s (1 +- 0.5).
        assert np.all(np.asarray(runs["pid"]["traces"][0]["gain_multiplier"]) == 1.0)
        # pid_dob's z feed-forward settles at the +30 % payload's deficit, 0.3 g (m/s^2 on
        # the nominal mass); after the front rotor drops to 80 % the vehicle is short of
        # ~5 % of its thrust, 0.05 x 1.3 g on the nominal mass, which z takes up too.
        # pid_dob feeds forward yaw and z only: its roll and pitch stay zero.
        pickup, fault = runs["pid_dob"]["traces"]
        t, ff = np.asarray(pickup["time_s"]), np.asarray(pickup["feedforward"])
        assert np.all(np.abs(ff[t < 0]) < 0.05)
        assert np.mean(ff[(t >= 0.5) & (t < 1.0), 3]) == pytest.approx(0.3 * 9.81, rel=0.03)
        t, ff = np.asarray(fault["time_s"]), np.asarray(fault["feedforward"])
        assert np.all(ff[:, :2] == 0.0)
        rise = np.mean(ff[t >= 0.5, 3]) - np.mean(ff[(t > -0.5) & (t < 0), 3])
        assert rise == pytest.approx(0.05 * 1.3 * 9.81, rel=0.5), rise
        for label in ("a2c_tiny", "a2c_tiny (online)"):
            m = np.asarray(runs[label]["traces"][0]["gain_multiplier"])
            assert np.all((m >= 0.5) & (m <= 1.5)) and np.any(np.abs(m - 1.0) > 1e-6)
    # The frozen trace is the episode's gains over the static PID's, every 5th step from
    # 2 s before the event to the next event (an independent fly of the same episode).
    _, episode = evaluate(
        "hover", str(tiny_run), "mujoco", seed=0, seconds=3.0, random_init=True,
        scenario=str(scenario),
    )  # fmt: skip
    traj = episode.trajectory
    ks = CascadePID(load_model(DEFAULT_SCENE)[1]).static_gains
    window = np.nonzero((traj.time >= 1.0 - 2.0) & (traj.time < 2.0))[0][::5]
    data = json.loads((out / "mujoco" / "matrix.json").read_text())
    frozen = next(r for r in data["runs"] if r["label"] == "a2c_tiny")
    np.testing.assert_allclose(frozen["traces"][0]["gain_multiplier"], traj.gains[window] / ks)


def _purple_pixels(path) -> int:
    import matplotlib.image
    import numpy as np
    from matplotlib.colors import to_rgb

    from mjpid.apps.matrix_write import CRASH_COLOUR

    img = matplotlib.image.imread(path)[..., :3]
    return int((np.abs(img - np.array(to_rgb(CRASH_COLOUR))).max(axis=-1) < 0.02).sum())


def test_a_crashed_cell_has_its_own_colour_in_the_figure(tmp_path):
    from mjpid.apps.matrix_write import plot_matrix

    labels, tasks, scenarios = ["pid", "old"], ["square"], ["payload_60"]
    fine = [_row("pid", 0.02), _row("old", 0.02)]  # parity: 1.00x, the scale's middle
    crashed = [_row("pid", 0.02), _row("old", 0.02, terminated=True)]
    for name, rows in (("fine", fine), ("crashed", crashed)):
        cells = summarize(rows, labels, tasks, scenarios)
        plot_matrix(cells, rows, labels, tasks, scenarios, tmp_path / f"{name}.png")
    # The crashed cell, once read as parity, is now a block of the crash colour
    assert _purple_pixels(tmp_path / "fine.png") == 0
    assert _purple_pixels(tmp_path / "crashed.png") > 1000


def test_many_controllers_are_drawn_down_the_heat_map(tmp_path):
    """More controllers than (task, scenario) rows: one heat-map row per controller, so
    the figure grows in height, not into a strip (a study's 68 controllers were 67 in
    wide)."""
    import matplotlib.image

    from mjpid.apps.matrix_write import plot_matrix

    tasks, scenarios = ["square"], ["nominal", "payload_60"]
    sizes = {}
    for n in (2, 20):
        labels = ["pid"] + [f"c{k}" for k in range(n - 1)]
        rows = [{**_row(lb, 0.02), "scenario": s} for lb in labels for s in scenarios]
        cells = summarize(rows, labels, tasks, scenarios)
        plot_matrix(cells, rows, labels, tasks, scenarios, tmp_path / f"{n}.png")
        sizes[n] = matplotlib.image.imread(tmp_path / f"{n}.png").shape[:2]
    (h2, w2), (h20, w20) = sizes[2], sizes[20]
    assert h20 > 2.5 * h2 and w20 < 1.2 * w2, sizes  # across, 20 were 3x as wide
