"""Gains files (controller "gains:FILE.json"): format, errors, switching, and the search
of train/best_fixed_gains.py."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mjpid.control.schedule import GainsFile, ScheduledPID
from mjpid.controllers import make_controller
from mjpid.errors import ConfigError
from mjpid.params import load_model
from mjpid.paths import DEFAULT_MODEL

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
