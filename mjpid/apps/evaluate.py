"""One episode of one controller on one task and backend, and its report."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from mjpid.apps.controllers import make_controller, vehicle_for
from mjpid.errors import ConfigError
from mjpid.eval.metrics import episode_metrics
from mjpid.eval.rollout import Episode, run_episode
from mjpid.files import format_table
from mjpid.paths import DEFAULT_SCENE
from mjpid.tasks import load


def evaluate(
    task: str = "square",
    controller="pid",
    backend: str = "mujoco",
    *,
    seed: int | None = 0,
    seconds: float | None = None,
    model_path: str | Path | None = None,
    random_init: bool = False,
    online: bool = False,
    scenario: str | None = None,
) -> tuple[dict, Episode]:
    """Fly one episode; return (metrics dict with the eval JSON keys, the episode).

    controller: a spec for `make_controller` ("pid" or a checkpoint path), or a callable
    (params, dt) -> controller for controllers built in code.
    scenario: plant, wind and sensor effects (`mjpid.tasks.scenarios`); default nominal.
    model_path: the MJCF; default the vehicle a checkpoint was trained on, else the
    bundled scene (`vehicle_for`).
    """
    if seconds is not None and not (math.isfinite(seconds) and seconds > 0):
        raise ConfigError(f"--seconds must be a finite positive number, got {seconds:g}")
    if model_path is None:
        model_path = DEFAULT_SCENE if callable(controller) else vehicle_for(controller)
    kwargs = {"random_init": random_init, "scenario": scenario}
    if seconds is not None:
        kwargs["time_limit"] = seconds
    env = load(task, backend=backend, seed=seed, model_path=model_path, **kwargs)
    params, dt = env.physics.params, env.control_timestep()
    if callable(controller):
        ctrl, spec = controller(params, dt), "python"
    else:
        ctrl, spec = (
            make_controller(controller, params, dt, online=online, seed=seed),
            str(controller),
        )
    episode = run_episode(env, ctrl)
    metrics = episode_metrics(
        episode, env.task.reference, params.hover_thrust, env.task.episode_scenario.events
    )
    result = {
        "task": task,
        "controller": getattr(ctrl, "label", ctrl.name),
        "controller_spec": spec,
        "backend": backend,
        "model": str(model_path),
        "seed": seed,
        "random_init": random_init,
        "scenario": env.task.episode_scenario.to_dict(),
        "learning": "online" if online else "frozen",
        **metrics,
    }
    return result, episode


def save_evaluation(folder: str | Path, name: str, result: dict, episode: Episode) -> Path:
    """Write FOLDER/eval/NAME.json (metrics) and NAME.npz (trajectory); returns the JSON path."""
    from mjpid.files import write_json

    base = Path(folder) / "eval"
    write_json(base / f"{name}.json", result)
    save_trajectory(base / f"{name}.npz", episode)
    return base / f"{name}.json"


def format_metrics(result: dict) -> str:
    """The eval result as a readable table."""
    r, a = result["rmse_m"], result["rmse_rad"]
    sr = result["step_response"]
    rows = [
        ["RMSE x / y / z", f"{r['x']:.4f} / {r['y']:.4f} / {r['z']:.4f}", "m"],
        ["RMSE 3-D distance", f"{r['xyz']:.4f}", "m"],
        ["RMSE roll / pitch / yaw", f"{a['roll']:.4f} / {a['pitch']:.4f} / {a['yaw']:.4f}", "rad"],
        [
            "mean / max overshoot",
            _opt(sr["mean_overshoot_pct"], "{:.1f}")
            + " / "
            + _opt(sr["max_overshoot_pct"], "{:.1f}"),
            "%",
        ],
        ["mean settling time (5% band)", _opt(sr["mean_settling_time_s"], "{:.2f}"), "s"],
        ["settled RMSE 3-D (headline cost)", f"{result['headline_cost_m']:.4f}", "m"],
        [
            "steady-state error x / y / z",
            " / ".join(_opt(result["steady_state_error_m"][a], "{:+.4f}") for a in "xyz"),
            "m",
        ],
        *[
            [
                f"{e['kind']} at {e['time_s']:g} s: peak / recovery",
                f"{e['peak_deviation_m']:.4f} / " + _opt(e["recovery_s"], "{:.2f}"),
                "m / s",
            ]
            for e in result["events"]
        ],
        ["max tilt", f"{result['max_tilt_deg']:.1f}", "deg"],
        ["control effort (RMS thrust - hover)", f"{result['control_effort']:.4f}", "N"],
        ["saturated steps", f"{100 * result['saturation_frac']:.2f}", "%"],
        ["termination", result["termination"], ""],
        ["simulated / wall time", f"{result['seconds']:.2f} / {result['wall_s']:.2f}", "s"],
        ["real-time factor", f"{result['realtime_factor']:.1f}", "x"],
    ]
    head = (
        f"{result['controller']} on '{result['task']}', backend {result['backend']}, "
        f"scenario {result['scenario']['name']}, seed {result['seed']}"
    )
    return head + "\n" + format_table(rows, ["metric", "value", "unit"])


def _opt(value, fmt: str) -> str:
    return "n/a" if value is None else fmt.format(value)


def save_trajectory(path: str | Path, episode: Episode) -> None:
    """Save an episode's trajectory arrays as .npz (keys: the Trajectory fields) at exactly
    `path`; `OutputError` if it cannot be written."""
    import io

    from mjpid.files import atomic_write_bytes, writing

    buf = io.BytesIO()
    fields = {
        f.name: getattr(episode.trajectory, f.name) for f in dataclasses.fields(episode.trajectory)
    }
    np.savez_compressed(buf, termination=np.array(episode.termination), **fields)
    with writing(path):
        atomic_write_bytes(path, buf.getvalue())
