"""train/neural_fly_table.py: the table from a matrix.json (costs, ratios, crash marks
checked by hand) and its one-line errors."""

from __future__ import annotations

import importlib.util
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "train" / "neural_fly_table.py"


def _module():
    spec = importlib.util.spec_from_file_location("neural_fly_table", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _cell(scenario, label, cost, terminated=0, runs=2, tilt=25.0):
    finished = runs - terminated
    return {
        "scenario": scenario,
        "label": label,
        "runs": runs,
        "terminated": terminated,
        "finished": finished,
        "finished_cost_mean_m": cost if finished else None,
        "max_tilt_deg": tilt,
    }


def test_the_table_gives_cm_ratios_and_crash_marks():
    m = _module()
    matrix = {
        "labels": ["pid", "se3"],
        "scenarios": ["nominal", "nf_wind_8p5"],
        "cells": [
            _cell("nominal", "pid", 0.20, tilt=40.0),
            _cell("nominal", "se3", 0.15, tilt=30.0),
            _cell("nf_wind_8p5", "pid", 0.40),
            _cell("nf_wind_8p5", "se3", 0.50, terminated=1),
        ],
    }
    rows = m.table(matrix).splitlines()
    assert rows[0] == "| controller | `nominal` | `nf_wind_8p5` |"
    assert rows[2] == "| pid | 20.0 (1.00×) | 40.0 (1.00×) |"
    # 0.15 / 0.20 = 0.75; a cell with a crash shows its finished runs' cost, no ratio.
    assert rows[3] == "| se3 | 15.0 (0.75×) | 50.0 **✗ 1/2 crashed** |"
    assert m.tilt_line(matrix).endswith("pid 25–40°, se3 25–30°")
    matrix["cells"][3] = _cell("nf_wind_8p5", "se3", None, terminated=2)
    assert m.table(matrix).splitlines()[3] == "| se3 | 15.0 (0.75×) | **✗ 2/2 crashed** |"


def test_the_default_set_is_the_reference_first_and_an_added_spec_flies_after_it():
    m = _module()
    assert m.CONTROLLERS[0] == "pid" and "pid_tilt" in m.CONTROLLERS
    assert set(m.SCENARIOS) >= {"nf_wind_12p1", "nf_scaled_8p5_sin", "nominal"}
    base = list(m.CONTROLLERS)
    assert m.controller_set(base, ["runs/best", "se3"]) == [*base, "runs/best"]
    assert m.controller_set(["se3", "pid"], []) == ["se3", "pid"]


def test_an_unreadable_matrix_is_one_line_and_exit_2(tmp_path, capsys):
    m = _module()
    bad = tmp_path / "matrix.json"
    bad.write_text("{not json")
    assert m.main(["--table", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: cannot read") and "\n" not in err
    assert m.main(["--table", str(tmp_path / "none.json")]) == 2
