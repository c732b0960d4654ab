"""Metrics recomputed by hand on synthetic trajectories with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from mjpid.metrics import Episode, Trajectory, episode_metrics, step_responses
from mjpid.tasks.references import Hold, Step


def synthetic(position, reference, *, thrusts=None, saturated=None, dt=0.01):
    n = len(position)
    return Trajectory(
        time=dt * np.arange(n),
        position=np.asarray(position, float),
        velocity=np.zeros((n, 3)),
        euler=np.zeros((n, 3)),
        reference_position=np.asarray(reference, float),
        reference_yaw=np.zeros(n),
        attitude_setpoint=np.zeros((n, 3)),
        thrusts=np.ones((n, 4)) if thrusts is None else thrusts,
        saturated=np.zeros(n, bool) if saturated is None else saturated,
        gains=np.zeros((n, 4, 3)),
        reward=np.ones(n),
    )


def test_rmse_max_effort_and_saturation_by_hand():
    pos = np.zeros((4, 3))
    ref = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 2.0, 0], [0, 0, 0]])
    thrusts = np.array([[1.0, 1, 1, 1], [2.0, 1, 1, 1], [1.0, 1, 1, 1], [1.0, 1, 1, 0]])
    traj = synthetic(pos, ref, thrusts=thrusts, saturated=np.array([0, 1, 1, 0], bool))
    ep = Episode(traj, "time_limit", wall_s=0.02, start_position=np.zeros(3))
    m = episode_metrics(ep, Hold(point=(0.0, 0.0, 0.0)), hover_thrust=1.0)
    assert m["rmse_m"]["x"] == pytest.approx(np.sqrt(2 / 4))
    assert m["rmse_m"]["y"] == pytest.approx(np.sqrt(4 / 4))
    assert m["rmse_m"]["z"] == 0.0
    assert m["rmse_m"]["xyz"] == pytest.approx(np.sqrt((1 + 1 + 4) / 4))
    assert m["max_err_m"]["y"] == 2.0
    assert m["control_effort"] == pytest.approx(np.sqrt(2 / 16))  # (1 + 1) N^2 over 16 samples
    assert m["saturation_frac"] == 0.5
    assert m["seconds"] == pytest.approx(0.04)
    assert m["realtime_factor"] == pytest.approx(2.0)
    assert m["crashed"] is False and m["termination"] == "time_limit"


def test_second_order_step_overshoot_and_settling_match_the_analytic_response():
    zeta, wn, dt = 0.5, 4.0, 0.001
    t = np.arange(0, 10, dt)
    wd = wn * np.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * t))
    pos = np.zeros((len(t), 3))
    pos[:, 0] = y
    ref = np.zeros_like(pos)
    ref[:, 0] = 1.0
    traj = synthetic(pos, ref, dt=dt)
    steps = step_responses(traj, Step(start=(0, 0, 0), end=(1, 0, 0), at=0.0), np.zeros(3))
    assert len(steps) == 1 and steps[0]["axis"] == "x"
    expected_overshoot = 100 * np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2))  # 16.3%
    assert steps[0]["overshoot_pct"] == pytest.approx(expected_overshoot, rel=1e-3)
    # 5% settling: the last time the envelope-bounded oscillation leaves the band.
    outside = np.abs(y - 1) > 0.05
    assert steps[0]["settling_time_s"] == pytest.approx(t[np.nonzero(outside)[0][-1] + 1])
    assert 0.8 * 3 / (zeta * wn) < steps[0]["settling_time_s"] < 1.2 * 3 / (zeta * wn)


def test_a_step_that_never_settles_is_reported_as_such():
    n = 200
    pos = np.zeros((n, 3))
    pos[:, 2] = np.linspace(0, 0.5, n)
    traj = synthetic(pos, np.tile([0, 0, 1.0], (n, 1)))
    ep = Episode(traj, "crash", wall_s=1.0, start_position=np.zeros(3))
    m = episode_metrics(ep, Hold(point=(0.0, 0.0, 1.0)), hover_thrust=1.0)
    (s,) = m["step_response"]["steps"]
    assert s["axis"] == "z" and s["settling_time_s"] is None and s["overshoot_pct"] == 0.0
    assert m["step_response"]["unsettled"] == 1
    assert m["crashed"] is True
