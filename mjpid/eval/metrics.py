"""Every tracking metric mjpid reports, from a recorded episode (`mjpid.eval.rollout`); one
module, one definition.

Definitions (T control steps, each recorded at the observation the action was computed
from):

- rmse_m.{x,y,z}: RMS of reference minus position per axis, m; xyz: RMS of the 3-D
  distance. max_err_m likewise with the maximum.
- rmse_rad.{roll,pitch}: RMS of the controller's own attitude setpoint (from the outer
  loop) minus the measured angle; yaw: reference yaw minus yaw (wrapped), rad.
- steps: for each waypoint jump (and the start, if the vehicle starts off the reference),
  per moving axis: overshoot % of the step, settling time to stay within 5% of the
  step, 10-90% rise time.
- control_effort: RMS over steps and rotors of thrust minus hover thrust, N.
- saturation_frac: fraction of steps where the mixer had to change the request.
- max_tilt_deg: largest angle between body z and world z, deg.
- termination: why the episode ended ("time_limit" if it did not end early);
  terminated: it ended early, for any reason; crashed: it hit the ground ("crash").
- settled_rmse_m.{x,y,z,xyz}: the RMSE with the first SETTLE_WINDOW_S = 3 s after each
  waypoint jump (and after the start, when the vehicle starts off the reference) left
  out: the part no causal controller can follow. Smooth references count whole.
  headline_cost_m = settled_rmse_m.xyz.
- holds: the episode cut at every waypoint jump and scenario event; per hold (at least
  5 s long) its settled RMSE (3-D, from 3 s after a jump) and its steady-state error, the
  signed mean of reference minus position per axis over its last STEADY_TAIL_S = 2 s;
  steady_state_error_m.{x,y,z} is the mean of those over the holds.
- events: per scenario event (payload pick-up or drop, rotor fault) at t_e, until the
  next jump or event: peak_deviation_m, the largest 3-D distance from the reference, and
  recovery_s, the time from t_e after which the distance stays within RECOVERY_BAND_M =
  5 cm (0 if it never left; None if it is not back by the window's end).
- wall_s, realtime_factor: wall-clock time and simulated seconds per wall second.
"""

from __future__ import annotations

import itertools

import numpy as np

from mjpid.eval.rollout import Episode, Trajectory
from mjpid.sim.state import wrap_angle
from mjpid.tasks.references import Reference

SETTLING_BAND = 0.05
POSITION_AXES = ("x", "y", "z")
SETTLE_WINDOW_S = 3.0
STEADY_TAIL_S = 2.0
RECOVERY_BAND_M = 0.05


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else float("nan")


def _horizon(t: np.ndarray) -> float:
    return float(t[-1] + (t[1] - t[0])) if len(t) > 1 else 0.0


def reference_jumps(
    traj: Trajectory, reference: Reference, start_position: np.ndarray
) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """Waypoint jumps flown (time s, before, after), with the start as one when the vehicle
    starts more than 1 cm off the reference."""
    horizon = _horizon(traj.time)
    jumps = []
    first = reference.position(0.0)
    if np.any(np.abs(first - start_position) > 0.01):
        jumps.append((0.0, np.asarray(start_position, float), first))
    return jumps + reference.steps(horizon)


def step_responses(
    traj: Trajectory, reference: Reference, start_position: np.ndarray, band: float = SETTLING_BAND
) -> list[dict]:
    """Overshoot, settling and rise time for each waypoint jump, per moving axis."""
    t = traj.time
    if len(t) < 2:
        return []
    horizon = _horizon(t)
    events = reference_jumps(traj, reference, start_position)
    out = []
    for i, (t_step, before, after) in enumerate(events):
        t_end = events[i + 1][0] if i + 1 < len(events) else horizon
        seg = (t >= t_step - 1e-9) & (t < t_end - 1e-9)
        if seg.sum() < 2:
            continue
        ts = t[seg] - t_step
        for axis in range(3):
            delta = after[axis] - before[axis]
            if abs(delta) < 1e-6:
                continue
            y = traj.position[seg, axis]
            sign = np.sign(delta)
            progress = (y - before[axis]) / delta  # 0 at start, 1 at target
            overshoot = max(0.0, float(np.max((y - after[axis]) * sign))) / abs(delta) * 100.0
            outside = np.abs(y - after[axis]) > band * abs(delta)
            settled = not outside[-1]
            settling = (
                float(ts[np.nonzero(outside)[0][-1] + 1])
                if outside.any() and settled
                else (0.0 if settled else None)
            )
            reach10 = np.nonzero(progress >= 0.1)[0]
            reach90 = np.nonzero(progress >= 0.9)[0]
            rise = float(ts[reach90[0]] - ts[reach10[0]]) if len(reach10) and len(reach90) else None
            out.append(
                {
                    "time_s": float(t_step),
                    "axis": POSITION_AXES[axis],
                    "step_m": float(delta),
                    "overshoot_pct": overshoot,
                    "settling_time_s": settling,
                    "rise_time_s": rise,
                }
            )
    return out


def disturbance_metrics(
    traj: Trajectory,
    reference: Reference,
    start_position: np.ndarray,
    events: list[tuple[float, str]] = (),
) -> dict:
    """settled_rmse_m, headline_cost_m, steady_state_error_m, holds and events (module
    docstring) of one trajectory; `events` are the scenario's (time s, what)."""
    t = traj.time
    err = traj.reference_position - traj.position
    dist = np.linalg.norm(err, axis=1)
    horizon = _horizon(t)
    jumps = [j[0] for j in reference_jumps(traj, reference, start_position)]
    settled = np.ones(len(t), dtype=bool)
    for tj in jumps:
        settled &= ~((t >= tj - 1e-9) & (t < tj + SETTLE_WINDOW_S - 1e-9))
    settled_rmse = {
        **{a: _rms(err[settled, i]) for i, a in enumerate(POSITION_AXES)},
        "xyz": _rms(dist[settled]),
    }
    event_times = [te for te, _ in events if te < horizon]
    cuts = sorted({0.0, *jumps, *event_times, horizon})
    holds = []
    for a, b in itertools.pairwise(cuts):
        if b - a < SETTLE_WINDOW_S + STEADY_TAIL_S - 1e-9:
            continue
        start = a + (SETTLE_WINDOW_S if any(abs(a - tj) < 1e-9 for tj in jumps) else 0.0)
        body = (t >= start - 1e-9) & (t < b - 1e-9)
        tail = (t >= b - STEADY_TAIL_S - 1e-9) & (t < b - 1e-9)
        holds.append(
            {
                "start_s": float(a),
                "end_s": float(b),
                "settled_rmse_m": _rms(dist[body]),
                "steady_state_error_m": {
                    ax: float(np.mean(err[tail, i])) for i, ax in enumerate(POSITION_AXES)
                },
            }
        )
    steady = {
        ax: float(np.mean([h["steady_state_error_m"][ax] for h in holds])) if holds else None
        for ax in POSITION_AXES
    }
    out_events = []
    for te, kind in events:
        if te >= horizon:
            continue
        end = min([c for c in cuts if c > te + 1e-9], default=horizon)
        window = (t >= te - 1e-9) & (t < end - 1e-9)
        d, tw = dist[window], t[window]
        outside = np.nonzero(d > RECOVERY_BAND_M)[0]
        if len(outside) == 0:
            recovery = 0.0
        elif outside[-1] == len(d) - 1:
            recovery = None
        else:
            recovery = float(tw[outside[-1] + 1] - te)
        out_events.append(
            {
                "time_s": float(te),
                "kind": kind,
                "window_s": float(end - te),
                "peak_deviation_m": float(d.max()) if len(d) else None,
                "recovery_s": recovery,
            }
        )
    return {
        "settled_rmse_m": settled_rmse,
        "headline_cost_m": settled_rmse["xyz"],
        "steady_state_error_m": steady,
        "holds": holds,
        "events": out_events,
    }


def episode_metrics(
    episode: Episode,
    reference: Reference,
    hover_thrust: float,
    events: list[tuple[float, str]] = (),
) -> dict:
    """The metrics dict of one episode (keys listed in docs/json.md); `events`: the scenario's
    mid-episode changes (time s, what), e.g. `Scenario.events`."""
    traj = episode.trajectory
    err = traj.reference_position - traj.position
    att_err = traj.attitude_setpoint - traj.euler
    att_err[:, 2] = wrap_angle(traj.reference_yaw - traj.euler[:, 2])
    steps = step_responses(traj, reference, episode.start_position)
    overshoots = [s["overshoot_pct"] for s in steps]
    settles = [s["settling_time_s"] for s in steps]
    seconds = episode.seconds
    cos_tilt = np.cos(traj.euler[:, 0]) * np.cos(traj.euler[:, 1])
    return {
        "seconds": seconds,
        "steps": len(traj),
        "terminated": episode.terminated,
        "crashed": episode.crashed,
        "termination": episode.termination,
        "rmse_m": {
            "x": _rms(err[:, 0]),
            "y": _rms(err[:, 1]),
            "z": _rms(err[:, 2]),
            "xyz": _rms(np.linalg.norm(err, axis=1)),
        },
        "max_err_m": {
            "x": float(np.max(np.abs(err[:, 0]))),
            "y": float(np.max(np.abs(err[:, 1]))),
            "z": float(np.max(np.abs(err[:, 2]))),
            "xyz": float(np.max(np.linalg.norm(err, axis=1))),
        },
        "rmse_rad": {
            "roll": _rms(att_err[:, 0]),
            "pitch": _rms(att_err[:, 1]),
            "yaw": _rms(att_err[:, 2]),
        },
        "step_response": {
            "band_pct": SETTLING_BAND * 100,
            "mean_overshoot_pct": float(np.mean(overshoots)) if overshoots else None,
            "max_overshoot_pct": float(np.max(overshoots)) if overshoots else None,
            "mean_settling_time_s": float(np.mean(settles))
            if settles and None not in settles
            else None,
            "unsettled": sum(s is None for s in settles),
            "steps": steps,
        },
        **disturbance_metrics(traj, reference, episode.start_position, list(events)),
        "control_effort": _rms(traj.thrusts - hover_thrust),
        "max_tilt_deg": float(np.degrees(np.max(np.arccos(np.clip(cos_tilt, -1.0, 1.0)))))
        if len(traj)
        else 0.0,
        "saturation_frac": float(np.mean(traj.saturated)) if len(traj) else 0.0,
        "mean_reward": float(np.mean(traj.reward)) if len(traj) else 0.0,
        "wall_s": episode.wall_s,
        "realtime_factor": seconds / episode.wall_s if episode.wall_s > 0 else float("inf"),
    }
