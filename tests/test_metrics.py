"""Metrics recomputed by hand on synthetic trajectories with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from mjpid.eval.metrics import episode_metrics, step_responses
from mjpid.eval.rollout import Episode, Trajectory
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


def _hold_reference_square():
    from mjpid.tasks.references import SquareWaypoints

    return SquareWaypoints(side=2.0, height=1.0, period=40.0)  # jumps every 10 s


def test_settled_rmse_leaves_out_three_seconds_after_each_jump():
    ref = _hold_reference_square()
    t = 0.01 * np.arange(2000)  # 20 s: one jump at 10 s
    reference = np.array([ref.position(x) for x in t])
    pos = reference.copy()
    # 1 m off during the 3 s after the jump (left out), 0.1 m in z elsewhere (kept).
    after = (t >= 10.0) & (t < 13.0)
    pos[after, 0] -= 1.0
    pos[~after, 2] -= 0.1
    traj = synthetic(pos, reference)
    ep = Episode(traj, "time_limit", wall_s=1.0, start_position=reference[0])
    m = episode_metrics(ep, ref, hover_thrust=1.0)
    assert m["settled_rmse_m"]["xyz"] == pytest.approx(0.1)
    assert m["settled_rmse_m"]["z"] == pytest.approx(0.1) and m["settled_rmse_m"]["x"] == 0.0
    assert m["headline_cost_m"] == m["settled_rmse_m"]["xyz"]
    # the whole-episode RMSE sees the jump: 15 % of the samples 1 m off, 85 % 0.1 m
    assert m["rmse_m"]["xyz"] == pytest.approx(np.sqrt(0.15 * 1.0 + 0.85 * 0.01))
    # Two holds of 10 s; each ends 0.1 m low: steady-state error +0.1 m in z.
    assert [(h["start_s"], h["end_s"]) for h in m["holds"]] == [(0.0, 10.0), (10.0, 20.0)]
    assert m["steady_state_error_m"]["z"] == pytest.approx(0.1)
    assert m["steady_state_error_m"]["x"] == 0.0
    # A smooth reference (no jumps) counts whole.
    smooth = episode_metrics(ep, Hold(point=(0.0, 0.0, 1.0)), hover_thrust=1.0)
    assert smooth["settled_rmse_m"]["xyz"] == pytest.approx(smooth["rmse_m"]["xyz"])


def test_event_peak_deviation_and_recovery_time_by_hand():
    n = 1000  # 10 s at a point; an event at 2 s knocks the vehicle 0.3 m off, decaying
    t = 0.01 * np.arange(n)
    reference = np.tile([0.0, 0.0, 1.0], (n, 1))
    pos = reference.copy()
    tau = 0.5
    dev = np.where(t >= 2.0, 0.3 * np.exp(-(t - 2.0) / tau), 0.0)
    pos[:, 2] -= dev
    traj = synthetic(pos, reference)
    ep = Episode(traj, "time_limit", wall_s=1.0, start_position=reference[0])
    m = episode_metrics(ep, Hold(point=(0.0, 0.0, 1.0)), 1.0, events=[(2.0, "payload_pickup")])
    (e,) = m["events"]
    assert e["kind"] == "payload_pickup" and e["window_s"] == pytest.approx(8.0)
    assert e["peak_deviation_m"] == pytest.approx(0.3)
    # Back within 5 cm for good once 0.3 e^{-s/tau} <= 0.05: s = tau ln 6 = 0.896 s.
    assert e["recovery_s"] == pytest.approx(tau * np.log(6), abs=0.011)
    # Never back: recovery None; never out: 0.
    pos2 = reference.copy()
    pos2[t >= 2.0, 2] -= 0.2
    ep2 = Episode(synthetic(pos2, reference), "time_limit", 1.0, reference[0])
    (e2,) = episode_metrics(ep2, Hold(point=(0, 0, 1.0)), 1.0, events=[(2.0, "rotor_fault")])[
        "events"
    ]
    assert e2["recovery_s"] is None and e2["peak_deviation_m"] == pytest.approx(0.2)
    ep3 = Episode(synthetic(reference, reference), "time_limit", 1.0, reference[0])
    (e3,) = episode_metrics(ep3, Hold(point=(0, 0, 1.0)), 1.0, events=[(2.0, "rotor_fault")])[
        "events"
    ]
    assert e3["recovery_s"] == 0.0 and e3["peak_deviation_m"] == 0.0


def test_terminated_crashed_and_max_tilt():
    n = 10
    traj = synthetic(np.zeros((n, 3)), np.zeros((n, 3)))
    traj.euler[:, 0] = np.radians(30.0)
    traj.euler[3, 1] = np.radians(40.0)
    m = episode_metrics(
        Episode(traj, "attitude_limit", 1.0, np.zeros(3)), Hold(point=(0, 0, 0)), 1.0
    )
    assert m["terminated"] is True and m["crashed"] is False
    # cos(tilt) = cos(roll) cos(pitch)
    expected = np.degrees(np.arccos(np.cos(np.radians(30)) * np.cos(np.radians(40))))
    assert m["max_tilt_deg"] == pytest.approx(expected)
    m = episode_metrics(Episode(traj, "crash", 1.0, np.zeros(3)), Hold(point=(0, 0, 0)), 1.0)
    assert m["terminated"] is True and m["crashed"] is True


def test_figure_eight_velocity_is_the_derivative_of_its_position():
    from mjpid.tasks.references import FigureEight

    ref = FigureEight()
    for t in (0.0, 1.3, 7.7, 15.0):
        h = 1e-6
        numeric = (ref.position(t + h) - ref.position(t - h)) / (2 * h)
        np.testing.assert_allclose(ref.velocity(t), numeric, atol=1e-8)
    np.testing.assert_allclose(ref.position(0.0), [0, 0, 1.0])
    np.testing.assert_allclose(ref.position(5.0), [1.5, 0.0, 1.0], atol=1e-12)
    assert ref.steps(40.0) == []
