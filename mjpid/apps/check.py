"""`check_controller`: does a controller keep the `Controller` contract (docs/controllers.md)?

Four checks, each failure one line:

- outputs: every `act` returns a `ControlOutput` whose arrays have the documented shapes
  and are finite, with rotor thrusts within the actuator limits (`thrust_min`,
  `thrust_max`, to `LIMIT_TOLERANCE_N`), flown on the hover task from a perturbed start;
- hover: that flight ends at the time limit, within `HOVER_TOLERANCE_M` of the hover
  point (3-D RMS over its last `HOVER_TAIL_S`);
- deterministic: two freshly built controllers fly the same episode to the same thrusts;
- reset: a controller that has flown another episode (the hover task under the
  `payload_30` scenario), then been reset, flies the episode exactly as a fresh one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from mjpid.control.base import ControlOutput

#: How far a thrust may lie outside the actuator range (rounding), N.
LIMIT_TOLERANCE_N = 1e-6
#: The hover check: 3-D RMS distance from the hover point over the flight's last
#: HOVER_TAIL_S must be below HOVER_TOLERANCE_M.
HOVER_TOLERANCE_M = 0.1
HOVER_TAIL_S = 2.0
#: Length of each checking flight, s (the hover task from a random initial state).
CHECK_SECONDS = 8.0

#: ControlOutput array -> its shape, per step ("N": one per actuator).
SHAPES = {
    "thrusts": ("N",),
    "inputs": (4,),
    "references": (4,),
    "measurements": (4,),
    "errors": (4, 3),
    "commands": (4,),
    "gains": (4, 3),
}


@dataclasses.dataclass(frozen=True)
class Check:
    """One check's outcome."""

    name: str
    ok: bool | None
    """True: passed; False: failed; None: not run (an earlier check failed)."""
    detail: str
    """One line: what was measured, or what went wrong."""

    def line(self) -> str:
        mark = {True: "ok  ", False: "FAIL", None: "skip"}[self.ok]
        return f"{mark}  {self.name}: {self.detail}"


class _Broken(Exception):
    """Raised inside the flight to stop it at the first broken output."""


class _Watched:
    """Passes the controller's outputs through, checking each one (`output_problem`)."""

    def __init__(self, ctrl, params, dt: float):
        self.ctrl, self.params, self.dt = ctrl, params, dt
        self.name = getattr(ctrl, "name", "controller")
        self.step = 0

    def reset(self) -> None:
        self.step = 0
        self.ctrl.reset()

    def act(self, observation):
        where = f"step {self.step} (t = {self.step * self.dt:.2f} s)"
        try:
            out = self.ctrl.act(observation)
        except Exception as exc:
            raise _Broken(f"act() raised {type(exc).__name__}: {exc} at {where}") from None
        problem = output_problem(out, self.params)
        if problem:
            raise _Broken(f"{problem} at {where}")
        self.step += 1
        return out


def output_problem(out, params) -> str | None:
    """What is wrong with one `act` result (one line), or None."""
    if not isinstance(out, ControlOutput):
        return f"act() returned a {type(out).__name__}, not a ControlOutput"
    n = params.n_rotors
    fields = {**SHAPES, "feedforward": (4,)}
    for field, shape in fields.items():
        value = getattr(out, field)
        if value is None and field == "feedforward":
            continue
        shape = tuple(n if d == "N" else d for d in shape)
        try:
            array = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            return f"ControlOutput.{field} is not numeric"
        if array.shape != shape:
            return f"ControlOutput.{field} has shape {array.shape}, expected {shape}"
        if not np.all(np.isfinite(array)):
            return f"ControlOutput.{field} is not finite: {np.array2string(array, precision=3)}"
    thrusts = np.asarray(out.thrusts, dtype=float)
    low = thrusts < params.thrust_min - LIMIT_TOLERANCE_N
    high = thrusts > params.thrust_max + LIMIT_TOLERANCE_N
    if low.any() or high.any():
        i = int(np.argmax(low | high))
        lo, hi = float(params.thrust_min[i]), float(params.thrust_max[i])
        return f"rotor {i + 1} thrust {thrusts[i]:.4g} N is outside its limits [{lo:g}, {hi:g}] N"
    return None


def _fly(build: Callable, *, seed: int, scenario: str, seconds: float, ctrl=None):
    """(episode, controller, params, dt) of one hover flight from a random start; `ctrl`:
    fly this already built (watched) controller instead of building one."""
    from mjpid.eval.rollout import run_episode
    from mjpid.paths import DEFAULT_SCENE
    from mjpid.tasks import load

    env = load(
        "hover",
        seed=seed,
        model_path=DEFAULT_SCENE,
        random_init=True,
        scenario=scenario,
        time_limit=seconds,
    )
    params, dt = env.physics.params, env.control_timestep()
    if ctrl is None:
        ctrl = _Watched(build(params, dt), params, dt)
    return run_episode(env, ctrl), ctrl, params, dt


def _first_difference(a: np.ndarray, b: np.ndarray, dt: float) -> str | None:
    """Where two thrust histories, shape=(T, N), first differ; None when identical."""
    if a.shape != b.shape:
        return f"they last {len(a)} and {len(b)} steps"
    diff = np.abs(a - b).max(axis=1) if len(a) else np.zeros(0)
    bad = np.nonzero(~(diff == 0.0))[0]
    if not len(bad):
        return None
    k = int(bad[0])
    return f"from step {k} (t = {k * dt:.2f} s), by up to {np.nanmax(diff):.3g} N"


def check_controller(spec, *, seconds: float = CHECK_SECONDS) -> list[Check]:
    """Check the controller `spec` (a `make_controller` spec, or a factory (params, dt) ->
    Controller) against the contract; one `Check` per check, in the order of the module
    docstring. A spec that cannot be built raises its one-line `MjpidError`."""
    from mjpid.apps.controllers import make_controller
    from mjpid.paths import DEFAULT_SCENE
    from mjpid.sim.vehicle import load_model
    from mjpid.tasks.quadrotor import DEFAULT_CONTROL_TIMESTEP

    def build(params, dt):
        return spec(params, dt) if callable(spec) else make_controller(spec, params, dt)

    build(load_model(DEFAULT_SCENE)[1], DEFAULT_CONTROL_TIMESTEP)  # a bad spec fails here

    checks: list[Check] = []
    try:
        episode, _, _, dt = _fly(build, seed=1, scenario="nominal", seconds=seconds)
    except _Broken as exc:
        checks.append(Check("outputs", False, str(exc)))
        rest = "not run: the outputs check failed"
        return checks + [Check(n, None, rest) for n in ("hover", "deterministic", "reset")]
    steps = len(episode.trajectory)
    checks.append(
        Check("outputs", True, f"{steps} steps finite, of the documented shapes, within limits")
    )

    traj = episode.trajectory
    tail = traj.time >= traj.time[-1] - HOVER_TAIL_S
    dist = np.linalg.norm(traj.reference_position[tail] - traj.position[tail], axis=1)
    rms = float(np.sqrt(np.mean(dist**2)))
    if episode.terminated:
        t_end = episode.seconds
        checks.append(
            Check(
                "hover",
                False,
                f"the hover flight ended early ({episode.termination}) at {t_end:.2f} s",
            )
        )
    elif not rms < HOVER_TOLERANCE_M:
        checks.append(
            Check(
                "hover",
                False,
                f"{rms:.3f} m from the hover point over the last {HOVER_TAIL_S:g} s "
                f"(needs < {HOVER_TOLERANCE_M:g} m)",
            )
        )
    else:
        checks.append(
            Check(
                "hover", True, f"{rms:.4f} m from the hover point over the last {HOVER_TAIL_S:g} s"
            )
        )

    try:
        again, _, _, _ = _fly(build, seed=1, scenario="nominal", seconds=seconds)
    except _Broken as exc:
        checks.append(Check("deterministic", False, f"the same episode again: {exc}"))
        return [*checks, Check("reset", None, "not run: the controller is not deterministic")]
    diff = _first_difference(traj.thrusts, again.trajectory.thrusts, dt)
    if diff:
        checks.append(
            Check(
                "deterministic",
                False,
                f"two fresh controllers flew one episode differently, {diff}",
            )
        )
        checks.append(Check("reset", None, "not run: the controller is not deterministic"))
        return checks
    checks.append(Check("deterministic", True, "two fresh controllers flew one episode alike"))

    try:
        _, used, _, _ = _fly(build, seed=2, scenario="payload_30", seconds=seconds)
        after, _, _, _ = _fly(build, seed=1, scenario="nominal", seconds=seconds, ctrl=used)
    except _Broken as exc:
        return [*checks, Check("reset", False, f"another episode, then reset(): {exc}")]
    diff = _first_difference(traj.thrusts, after.trajectory.thrusts, dt)
    if diff:
        checks.append(
            Check(
                "reset",
                False,
                f"after another episode and reset() it flew differently from a fresh one, {diff}",
            )
        )
    else:
        checks.append(
            Check("reset", True, "after another episode and reset() it flew as a fresh one")
        )
    return checks
