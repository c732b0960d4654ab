"""`mjpid bench --quick` runs end to end and writes the keys docs/json.md lists (no timing asserts)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from .docs_keys import documented_keys, missing_keys


@pytest.mark.slow  # > 10 s: make test-slow (CI runs it)
def test_quick_bench_writes_every_figure(tmp_path):
    out = tmp_path / "bench.json"
    proc = subprocess.run(
        [sys.executable, "-m", "mjpid.cli", "bench", "--quick", "--json", str(out)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    r = json.loads(out.read_text())
    assert missing_keys(r, documented_keys("bench")) == []
    keys = [
        ("physics_only", "steps_per_s"),
        ("physics_only", "realtime_factor"),
        ("env_static_pid", "realtime_factor"),
        ("env_static_pid", "ratio_to_physics"),
        ("train_a3c", "workers_1_realtime_factor"),
        ("train_a3c", "workers_2_realtime_factor"),
        ("train_a3c", "scaling_2"),
        ("train_a2c", "realtime_factor"),
    ]
    for a, b in keys:
        assert r[a][b] > 0, (a, b)
    assert set(r["batched_eq1"]) == {"1", "16", "256"}
    assert r["controller_per_step"]["adaptive_learning_us"] > 0
    assert "physics only" in proc.stdout
