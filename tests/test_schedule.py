"""Gains files (controller "gains:FILE.json"): format, errors, switching, and the search
of train/best_fixed_gains.py."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from mjpid.apps.controllers import make_controller
from mjpid.control.schedule import GainsFile, ScheduledPID
from mjpid.errors import ConfigError
from mjpid.eval.metrics import episode_metrics
from mjpid.eval.rollout import run_episode
from mjpid.paths import DEFAULT_MODEL
from mjpid.sim.vehicle import load_model
from mjpid.tasks import load

from .test_pid import _obs


def _file(**over) -> dict:
    data = {
        "format": "mjpid-gains",
        "label": "t",
        "multipliers": [[1.0, 1.0, 1.0]] * 4,
        "schedule": [{"at": 0.05, "multipliers": [[2.0, 1.0, 1.0]] * 4}],
        "dob": False,
        "source": "test",
    }
    data.update(over)
    return data


def test_round_trip(tmp_path):
    g = GainsFile.from_dict(_file(multipliers=[[1.5, 0.5, 0.75]] * 3 + [[1.2, 1.0, 0.9]]))
    path = tmp_path / "g.json"
    g.save(path)
    back = GainsFile.load(path)
    np.testing.assert_array_equal(back.multipliers, g.multipliers)
    assert [a for a, _ in back.schedule] == [0.05]
    np.testing.assert_array_equal(back.schedule[0][1], g.schedule[0][1])
    assert back.to_dict() == g.to_dict() == json.loads(path.read_text())


@pytest.mark.parametrize(
    ("over", "message"),
    [
        ({"format": "x"}, "'format' must be"),
        ({"multipliers": [[1, 1, 1]] * 3}, "4 rows"),
        ({"multipliers": [[1, 1, "a"]] * 4}, "numbers"),
        ({"multipliers": [[1, 1, -1]] * 4}, ">= 0"),
        ({"schedule": [{"at": 0}]}, "exactly 'at' and 'multipliers'"),
        ({"schedule": [{"at": -1, "multipliers": [[1, 1, 1]] * 4}]}, "increasing"),
        ({"dob": "yes"}, "true or false"),
        ({"extra": 1}, "unknown key"),
    ],
)
def test_a_bad_file_is_one_line_error(tmp_path, over, message):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(_file(**over)))
    with pytest.raises(ConfigError, match=message) as info:
        make_controller(f"gains:{path}", _params(), 0.01)
    assert "\n" not in str(info.value) and str(path) in str(info.value)
    with pytest.raises(ConfigError, match="not found"):
        make_controller(f"gains:{tmp_path / 'none.json'}", _params(), 0.01)


def _params():
    return load_model(DEFAULT_MODEL)[1]


def test_schedule_switches_at_the_step_it_says(tmp_path):
    # dt 0.01 s, switch at 0.05 s: steps 0-4 (t = 0 ... 0.04 s) fly K^s, step 5 on
    # (t = 0.05 s) 2 Kp; reset starts over.
    path = tmp_path / "g.json"
    path.write_text(json.dumps(_file()))
    ctrl = make_controller(f"gains:{path}", _params(), 0.01)
    assert isinstance(ctrl, ScheduledPID) and ctrl.label == "t"
    k_s = ctrl.static_gains
    for _ in range(2):
        ctrl.reset()
        kp = [ctrl.act(_obs()).gains[0, 0] / k_s[0, 0] for _ in range(8)]
        assert kp == [1.0] * 5 + [2.0] * 3


def _search_module():
    path = Path(__file__).resolve().parents[1] / "train" / "best_fixed_gains.py"
    spec = importlib.util.spec_from_file_location("best_fixed_gains", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_tiny_search_picks_the_better_of_two_candidates(tmp_path):
    # Two z Kp multipliers, 0.25 and 1, on a 6 s hover carrying 60 % extra mass: the
    # soft altitude loop sags further. The search must keep the one whose cost, flown
    # here through "gains:FILE.json", is lower.
    bfg = _search_module()
    costs = {}
    for kp in (0.25, 1.0):
        path = tmp_path / f"z{kp}.json"
        GainsFile(bfg.multipliers(np.array([1, 1, 1, kp, 1, 1.0]))).save(path)
        env = load("hover", seed=0, scenario="payload_60", time_limit=6.0)
        ctrl = make_controller(f"gains:{path}", env.physics.params, env.control_timestep())
        m = episode_metrics(run_episode(env, ctrl), env.task.reference, 0.0)
        costs[kp] = m["headline_cost_m"]
    assert costs[0.25] > 1.5 * costs[1.0]  # they can be told apart

    def make(x):
        return GainsFile(bfg.multipliers(x)).to_dict()

    x, score, flown, start = bfg.search(
        make,
        (0.25, 1.0),
        task="hover",
        scenarios=["payload_60"],
        seeds=[0],
        seconds=6.0,
        points=2,
        passes=1,
        workers=1,
        coordinates=(3,),
        log=lambda line: None,
    )
    assert x[3] == 1.0 and flown == 3
    assert score == pytest.approx(costs[1.0], rel=1e-12) and start == score


def test_the_committed_gains_files_load_and_say_how_they_were_made():
    folder = Path(__file__).resolve().parents[1] / "mjpid" / "configs" / "gains"
    names = sorted(p.name for p in folder.glob("*.json"))
    assert names == [
        "best_fixed_pm50.json",
        "best_fixed_wide.json",
        "best_fixed_xy_pm50.json",
        "oracle_payload_60_step_pm50.json",
        "oracle_rotor_loss_60_pm50.json",
    ]
    for name in names:
        g = GainsFile.load(folder / name)
        assert "train/best_fixed_gains.py" in g.source, name
        lo, hi = (0.25, 3.0) if "wide" in name else (0.5, 1.5)
        for m in [g.multipliers, *(m for _, m in g.schedule)]:
            assert np.all((m >= lo - 1e-12) & (m <= hi + 1e-12)), name
            np.testing.assert_array_equal(m[2], 1.0)  # yaw is not searched
            np.testing.assert_array_equal(m[0], m[1])  # roll and pitch share
            if len(m) == 6:
                np.testing.assert_array_equal(m[4], m[5])  # x and y share
        assert [a for a, _ in g.schedule] == ([30.0] if name.startswith("oracle") else [])
