"""The matrix flown in batches (`mjpid.apps.matrix.plan_units`, `_run_batch`: one batched
plant per controller x task, its scenarios x seeds the environments) gives the rows it
gives flown one episode per process (`_run_job`, the dm_control environment), frozen
checkpoints flown as one agent over the batch (`mjpid.learning.frozen.FrozenAgents`): every
metric of every row, event metrics, steady-state errors and gain traces included, to
<= 1e-12 (they are bit-identical here) on MuJoCo and on Eq. 1, under a gusty wind drawn
per seed and a payload picked up mid-episode under sensor noise."""

from __future__ import annotations

import json
import math

import pytest

from mjpid.apps.matrix import MAX_BATCH, batchable, plan_units, run_matrix

TOL = 1e-12
# A payload at 1 s (so that a short episode holds the event, its recovery window and a
# hold long enough for a steady-state error) under sensor noise drawn per seed.
EVENT = {
    "name": "payload_1s_noisy",
    "effects": [
        {"type": "payload", "mass_fraction": 0.5, "at": 1.0},
        {"type": "sensor_noise", "position_std": 0.01, "rate_std": 0.02, "latency_steps": 1},
    ],
}
SECONDS = 6.5
# Static gains with the z loop nearly off: the payload brings the vehicle down (a crash
# mid-batch, the others flying on); the gusts alone do not.
WEAK_Z = {
    "format": "mjpid-gains",
    "label": "weak_z",
    "multipliers": [[1, 1, 1], [1, 1, 1], [1, 1, 1], [0.02, 0, 0.02]],
}


def _differences(a, b, path="row"):
    """Every float that differs between two rows, as (|a - b|, path); non-floats must be
    equal (the same keys, crash flags, terminations, event kinds, list lengths)."""
    if isinstance(a, dict):
        assert set(a) == set(b), path
        return [d for k in a if k != "wall_s" for d in _differences(a[k], b[k], f"{path}.{k}")]
    if isinstance(a, list):
        assert len(a) == len(b), path
        pairs = enumerate(zip(a, b, strict=True))
        return [d for i, (x, y) in pairs for d in _differences(x, y, f"{path}[{i}]")]
    if isinstance(a, float) and isinstance(b, float):
        if math.isnan(a) and math.isnan(b):
            return []
        return [(abs(a - b), path)]
    assert a == b, (path, a, b)
    return []


def _runs(folder):
    return json.loads((folder / "matrix.json").read_text())["runs"]


@pytest.mark.parametrize(
    "backend, controllers",
    [
        ("mujoco", ["pid", "gains:WEAK_Z"]),
        # a frozen checkpoint: one agent over the batch (`FrozenAgents`; ~12 s, and
        # tests/test_frozen_batch.py checks the same agent step by step in the fast suite)
        pytest.param("mujoco", ["a2c16_return"], marks=pytest.mark.slow),
        # ~25 s each on a quiet machine (Eq. 1's numpy steps; the untrained identifier
        # feed-forward, a frozen agent too, beside the checkpoint)
        pytest.param("eq1", ["pid"], marks=pytest.mark.slow),
        pytest.param("mujoco", ["pid_dob4", "a2c16_return"], marks=pytest.mark.slow),
    ],
)
def test_batched_matrix_rows_equal_the_single_path(tmp_path, backend, controllers):
    event = tmp_path / "payload_1s_noisy.json"
    event.write_text(json.dumps(EVENT))
    weak = tmp_path / "weak_z.json"
    weak.write_text(json.dumps(WEAK_Z))
    controllers = [c.replace("WEAK_Z", str(weak)) for c in controllers]
    common = dict(
        controllers=controllers,
        scenarios=["wind_dryden", str(event)],
        tasks=["square"],
        seeds=2,
        backend=backend,
        seconds=SECONDS,
        workers=1,
    )
    run_matrix(out=tmp_path / "batched", batch=True, **common)
    run_matrix(out=tmp_path / "single", batch=False, **common)
    batched, single = _runs(tmp_path / "batched"), _runs(tmp_path / "single")
    assert len(batched) == len(single) == 4 * len(controllers)
    assert json.loads((tmp_path / "batched" / "matrix.json").read_text())["batched"] is True
    worst = max(d for a, b in zip(batched, single, strict=True) for d in _differences(a, b))
    assert worst[0] <= TOL, worst
    # What was compared is not empty: the event's metrics and traces, steady-state errors,
    # and per-seed draws (the two seeds of a scenario fly different episodes).
    with_event = [r for r in single if r["events"]]
    assert len(with_event) == 2 * len(controllers)
    assert all(r["events"][0]["kind"] == "payload_pickup" for r in with_event)
    assert any(r.get("traces") for r in with_event)
    assert all(r["steady_state_error_m"]["z"] is not None for r in single if not r["crashed"])
    by_seed = {(r["controller"], r["scenario"], r["seed"]): r["headline_cost_m"] for r in single}
    for c in controllers:
        assert by_seed[(c, "wind_dryden", 0)] != by_seed[(c, "wind_dryden", 1)]
    if str(weak) in controllers:
        crashed = [r for r in batched if r["crashed"]]
        assert {r["controller"] for r in crashed} == {str(weak)} and len(crashed) == 2
        assert all(r["seconds"] < SECONDS for r in crashed)


def _jobs(controllers, tasks=("square",), scenarios=("a", "b", "c"), seeds=2):
    return [
        {"controller": c, "task": t, "scenario": s, "seed": k}
        for t in tasks
        for s in scenarios
        for c in controllers
        for k in range(seeds)
    ]


def test_units_group_batchable_controllers_by_task_and_keep_the_rest_alone():
    jobs = _jobs(["pid", "se3", "online:some/run", "sb3:policy.zip"], tasks=("square", "hover"))
    units = plan_units(jobs, workers=2)
    flown = [j for u in units for j in u]
    assert sorted(map(repr, flown)) == sorted(map(repr, jobs))  # each job exactly once
    for u in units:
        assert len({(j["controller"], j["task"]) for j in u}) == 1
        if not batchable(u[0]["controller"]):
            assert len(u) == 1
    assert not batchable("online:some/run") and not batchable("sb3:policy.zip")
    assert batchable("pid") and batchable("gains:best.json") and batchable("runs/a2c")
    assert not batchable("my_pkg.control:make")  # a plug-in flies alone
    # pid and se3 on two tasks: four batches of its 6 scenario x seed episodes
    assert sorted(len(u) for u in units if len(u) > 1) == [6, 6, 6, 6]
    assert all(len(u) == 1 for u in plan_units(jobs, workers=2, batch=False))


def test_units_split_so_every_worker_has_one_and_stay_under_the_cap():
    jobs = _jobs(["pid"], scenarios=("a", "b"), seeds=3)  # one group of 6
    assert sorted(len(u) for u in plan_units(jobs, workers=1)) == [6]
    assert sorted(len(u) for u in plan_units(jobs, workers=2)) == [3, 3]
    assert sorted(len(u) for u in plan_units(jobs, workers=4)) == [2, 2, 2]
    big = _jobs(["pid"], scenarios=[str(i) for i in range(50)], seeds=3)  # 150
    sizes = [len(u) for u in plan_units(big, workers=1)]
    assert (
        sum(sizes) == 150 and max(sizes) <= MAX_BATCH and len(sizes) == math.ceil(150 / MAX_BATCH)
    )
