"""Validation during training: the current weights, frozen, fly the validation set.

Every `TrainConfig.validate_every` control steps (checked when an episode ends) a
`Validator` copies the nets (A3C's workers keep updating the shared ones), flies each of
`TrainConfig.validation_scenarios` for `validation_seconds` s with those weights frozen
(the policy's mean, no learning), and returns metric keys for that episode's line of the
metrics log. The scenarios fly together, one environment each of one batched plant,
one frozen agent acting for all (`fly_batch`, `mjpid.learning.frozen`): each flight is
the one it is alone (`fly`), bit for bit (tests/test_frozen_batch.py).

- `validation/<scenario>/cost_m`: the headline cost (settled 3-D RMSE, m) of the flight;
- `validation/<scenario>/ratio`: that cost over the static PID's on the same flight (the
  run's own static design, same seed and initial state); a flight that ends early
  (crash, tilt limit) counts as CRASH_RATIO, or its ratio if that is larger;
- `validation/mean_ratio`: the mean of the ratios, what selection and the plateau rule
  use; `validation/mean_cost_m`, `validation/crashes`;
- `validation/steps` (control steps so far), `validation/wall_s` (what this validation
  took), `validation/total_wall_s` (all of the run's validations so far),
  `validation/best_mean_ratio`, `validation/best_steps`.

The static PID's costs are computed once per run and cached in DIR/validation_pid.json
(with the settings they hold for). The best-on-validation weights go to DIR/best.pt
(a checkpoint, written atomically, flown like any other: `--controller DIR/best.pt`);
its progress records `validation_mean_ratio` and `validation_steps`, so a resumed run
keeps it and keeps comparing against it. Every validation's weights are also kept, as
DIR/validated/steps_<N>.pt (same format, about 60 kB each), so that the held-out test
set can be flown along the run afterwards (test curves; `snapshot_paths`).

The validation guard (`guard_factor` > 0): a validation whose mean ratio is more than
`guard_tolerance` above the best so far sends the run back to best.pt's weights (in
place, under `RunState.exclusive`) and multiplies `Validator.guard_scale`, and so every
learning rate, by guard_factor; `validation/restored` records it (1, else 0) and a
resumed run counts those lines back into its scale. The validation's own weights are
still kept as its snapshot: the curves show what each stretch of learning measured, and
`held_steps` which weights the run went on from.

The plateau rule (`plateau_min_steps` > 0): at a validation at S >= plateau_min_steps
steps, with b(S) the best mean ratio of the validations up to S, the run stops when
(b((1 - plateau_fraction) S) - b(S)) / b((1 - plateau_fraction) S) < plateau_tolerance.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from mjpid.control import CascadeDesign, CascadePID
from mjpid.errors import CheckpointError
from mjpid.eval.metrics import disturbance_metrics
from mjpid.eval.rollout import run_batch, run_episode
from mjpid.files import to_jsonable, write_json
from mjpid.learning.checkpoint import load_checkpoint, nets_from_checkpoint, save_checkpoint
from mjpid.learning.config import AgentConfig, TrainConfig
from mjpid.learning.frozen import batch_of
from mjpid.learning.nets import AgentNets
from mjpid.paths import DEFAULT_SCENE
from mjpid.tasks import load
from mjpid.tasks.batched import BatchedTrackingEnv

#: The ratio a validation flight that ended early counts as (at least).
CRASH_RATIO = 10.0
BEST_NAME = "best.pt"
#: Every validation's frozen weights, DIR/validated/steps_<N>.pt: the study flies the
#: held-out test set on them for the test curves (nothing selects on those).
SNAPSHOT_DIR = "validated"
PID_CACHE_NAME = "validation_pid.json"


def _env(config: TrainConfig, scenario: str):
    return load(
        config.task,
        backend=config.backend,
        seed=config.validation_seed,
        model_path=config.model or DEFAULT_SCENE,
        scenario=scenario,
        random_init=True,
        time_limit=config.validation_seconds,
    )


def _flight(episode, reference, events) -> dict:
    """A validation flight's result: {"cost_m", "terminated"}."""
    m = disturbance_metrics(episode.trajectory, reference, episode.start_position, events)
    return {"cost_m": float(m["headline_cost_m"]), "terminated": bool(episode.terminated)}


def fly(config: TrainConfig, scenario: str, make_controller) -> dict:
    """One validation flight alone (the single dm_control environment): {"cost_m",
    "terminated"}; make_controller(params, dt)."""
    env = _env(config, scenario)
    controller = make_controller(env.physics.params, env.control_timestep())
    episode = run_episode(env, controller)
    return _flight(episode, env.task.reference, env.task.episode_scenario.events)


def fly_batch(config: TrainConfig, make_controller) -> dict[str, dict]:
    """Every validation scenario's flight, flown together on one batched plant
    (`BatchedTrackingEnv`, one environment per scenario, each the flight `fly` flies):
    {scenario: {"cost_m", "terminated"}}; make_controller(params, dt) builds one
    environment's controller, `batch_of` makes the E of them one."""
    scenarios = list(config.validation_scenarios)
    env = BatchedTrackingEnv(
        config.task,
        len(scenarios),
        backend=config.backend,
        seeds=[config.validation_seed] * len(scenarios),
        scenarios=scenarios,
        model_path=config.model or DEFAULT_SCENE,
        nthread=0,  # a handful of vehicles: the rollout's threads would cost more than they give
        random_init=True,
        time_limit=config.validation_seconds,
    )
    try:
        params, dt = env.params, env.control_timestep
        controller = batch_of([make_controller(params, dt) for _ in scenarios], params, dt)
        episodes = run_batch(env, controller)
        return {
            s: _flight(episode, env.task.reference, env.episode_scenarios[i].events)
            for i, (s, episode) in enumerate(zip(scenarios, episodes, strict=True))
        }
    finally:
        env.close()


def _fly_all(config: TrainConfig, make_controller, batch: bool) -> dict[str, dict]:
    if batch and len(config.validation_scenarios) > 1:
        return fly_batch(config, make_controller)
    return {s: fly(config, s, make_controller) for s in config.validation_scenarios}


def pid_costs(
    config: TrainConfig, design: CascadeDesign, *, batch: bool = True
) -> dict[str, float]:
    """The static PID's validation cost per scenario, m. batch: the scenarios flown
    together (`fly_batch`), else one after another (`fly`); the same numbers."""
    flights = _fly_all(config, lambda params, dt: CascadePID(params, design, dt), batch)
    return {s: r["cost_m"] for s, r in flights.items()}


def frozen_costs(
    config: TrainConfig, design: CascadeDesign, nets: AgentNets, *, batch: bool = True
) -> dict[str, dict]:
    """The frozen learned controller's validation flights, per scenario (batch: as
    `pid_costs`; flown together, one agent acts for every scenario, `FrozenAgents`)."""
    from mjpid.learning.agent import AdaptivePID

    def build(params, dt):
        return AdaptivePID(params, nets, config.agent, dt, design=design, record=False)

    return _fly_all(config, build, batch)


def ratio(cost: float, pid_cost: float, terminated: bool) -> float:
    """A flight's cost relative to the static PID's (CRASH_RATIO at least if it ended early;
    CRASH_RATIO when the ratio is not a finite number)."""
    r = cost / pid_cost if pid_cost > 0 else math.inf
    if not math.isfinite(r):  # NaN: no settled part (it ended in the first 3 s); or inf
        return CRASH_RATIO
    return max(r, CRASH_RATIO) if terminated else r


def plateau(history: list[tuple[int, float]], fraction: float, tolerance: float) -> bool:
    """Whether the best of `history` ((steps, mean ratio) in order) improved by less than
    `tolerance` (relative) over the last `fraction` of its steps."""
    if len(history) < 2:
        return False
    steps = history[-1][0]
    earlier = [v for s, v in history if s <= (1.0 - fraction) * steps]
    if not earlier:
        return False
    before, now = min(earlier), min(v for _, v in history)
    return (before - now) / before < tolerance


def snapshot_path(folder: str | Path, steps: int) -> Path:
    """Where the validation at `steps` control steps keeps its frozen weights."""
    return Path(folder) / SNAPSHOT_DIR / f"steps_{steps:010d}.pt"


def snapshot_paths(folder: str | Path) -> list[tuple[int, Path]]:
    """A run's kept validation weights as (control steps, path), in step order."""
    found = sorted((Path(folder) / SNAPSHOT_DIR).glob("steps_*.pt"))
    return [(int(p.stem.removeprefix("steps_")), p) for p in found]


def snapshot(nets: AgentNets, agent: AgentConfig) -> AgentNets:
    """A frozen copy of `nets` (their current weights)."""
    with torch.random.fork_rng():  # leave the run's global generator as it was
        copy = AgentNets.for_config(agent)
    with torch.no_grad():
        copy.load_state_dict({k: v.detach().clone() for k, v in nets.state_dict().items()})
    return copy


class Validator:
    """Validation of one run (module docstring); `step` is called once per logged episode."""

    def __init__(self, folder: str | Path, config: TrainConfig, design: CascadeDesign):
        self.folder = Path(folder)
        self.config = config
        self.design = design
        self.best_path = self.folder / BEST_NAME
        self.best = math.inf
        self.best_steps = 0
        self.total_wall_s = 0.0
        self.history: list[tuple[int, float]] = []
        self.stop_reason: str | None = None
        self.next_at = config.validate_every
        self.restores = 0
        self._pid: dict[str, float] | None = None

    @property
    def guard_scale(self) -> float:
        """The guard's learning-rate factor: guard_factor ** restores (1 without a guard)."""
        return self.config.guard_factor**self.restores if self.config.guard_factor else 1.0

    def resume(self, lines: list[dict]) -> None:
        """Pick up from a resumed run's kept metrics lines and its best.pt; the validation
        weights of lines the log no longer holds (after its checkpoint) are removed."""
        for line in lines:
            if "validation/mean_ratio" in line:
                self.history.append((int(line["validation/steps"]), line["validation/mean_ratio"]))
                self.total_wall_s = float(line.get("validation/total_wall_s", self.total_wall_s))
                self.restores += int(line.get("validation/restored") or 0)
        kept = {steps for steps, _ in self.history}
        for steps, path in snapshot_paths(self.folder):  # of validations the log dropped
            if steps not in kept:
                path.unlink()
        if self.history:
            last = self.history[-1][0]
            self.next_at = (last // self.config.validate_every + 1) * self.config.validate_every
        if self.best_path.exists():
            try:
                progress = load_checkpoint(self.best_path)["progress"]
            except CheckpointError:
                return  # a broken best.pt is replaced by the next validation
            self.best = float(progress.get("validation_mean_ratio", math.inf))
            self.best_steps = int(progress.get("validation_steps", 0))

    def pid(self) -> dict[str, float]:
        """The static PID's costs, from the run's cache or flown once (and cached)."""
        if self._pid is not None:
            return self._pid
        c = self.config
        key = {
            "scenarios": list(c.validation_scenarios),
            "seconds": c.validation_seconds,
            "seed": c.validation_seed,
            "task": c.task,
            "backend": c.backend,
            "model": c.model,
            "static_pid": self.design.to_dict(),
        }
        path = self.folder / PID_CACHE_NAME
        try:
            cached = json.loads(path.read_text())
            if cached.get("key") == json.loads(json.dumps(to_jsonable(key))):
                self._pid = {s: float(cached["cost_m"][s]) for s in c.validation_scenarios}
                return self._pid
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            pass
        self._pid = pid_costs(c, self.design)
        write_json(path, {"key": key, "cost_m": self._pid})
        return self._pid

    def step(self, state, steps: int) -> dict:
        """Validate if `steps` (control steps so far) reached the next validation; the
        metric keys for this episode's line ({} when not due)."""
        if not self.config.validate_every or steps < self.next_at:
            return {}
        self.next_at = (steps // self.config.validate_every + 1) * self.config.validate_every
        t0 = time.perf_counter()
        nets = snapshot(state.nets, self.config.agent)
        pid = self.pid()
        flights = frozen_costs(self.config, self.design, nets)
        out: dict = {}
        ratios = []
        for s, r in flights.items():
            ratios.append(ratio(r["cost_m"], pid[s], r["terminated"]))
            out[f"validation/{s}/cost_m"] = r["cost_m"] if math.isfinite(r["cost_m"]) else None
            out[f"validation/{s}/ratio"] = ratios[-1]
        mean = float(np.mean(ratios))
        out["validation/mean_ratio"] = mean
        finite = [r["cost_m"] for r in flights.values() if math.isfinite(r["cost_m"])]
        # over the flights with a cost (a flight that ended in its first 3 s has none)
        out["validation/mean_cost_m"] = float(np.mean(finite)) if finite else None
        out["validation/crashes"] = sum(r["terminated"] for r in flights.values())
        out["validation/steps"] = steps
        frozen = {
            "config": state.config,
            "design": state.design,
            "nets": nets,
            "optimizer_state": None,
            "progress": {
                "episodes": state.episodes,
                "updates": state.updates,
                "wall_s": state.wall_s,
                "sim_seconds": state.sim_seconds,
                "validation_mean_ratio": mean,
                "validation_steps": steps,
            },
        }
        kept = snapshot_path(self.folder, steps)
        kept.parent.mkdir(exist_ok=True)
        save_checkpoint(kept, **frozen)
        c = self.config
        if c.guard_factor:
            worse = self.best_path.exists() and mean > self.best * (1.0 + c.guard_tolerance)
            if worse:
                self._go_back(state)
            out["validation/restored"] = int(worse)
        if mean < self.best:
            self.best, self.best_steps = mean, steps
            save_checkpoint(self.best_path, **frozen)
        self.history.append((steps, mean))
        wall = time.perf_counter() - t0
        self.total_wall_s += wall
        out["validation/wall_s"] = wall
        out["validation/total_wall_s"] = self.total_wall_s
        out["validation/best_mean_ratio"] = self.best
        out["validation/best_steps"] = self.best_steps
        if (
            c.plateau_min_steps
            and steps >= c.plateau_min_steps
            and plateau(self.history, c.plateau_fraction, c.plateau_tolerance)
        ):
            self.stop_reason = (
                f"plateau: the best validation mean ratio improved by less than "
                f"{c.plateau_tolerance:.0%} over the last {c.plateau_fraction:.0%} of "
                f"{steps} steps (best {self.best:.3f} at {self.best_steps} steps)"
            )
            out["charts/stop_reason"] = self.stop_reason
        return out

    def _go_back(self, state) -> None:
        """The guard: the run's nets take best.pt's weights (and value statistics) in
        place; its learning rates' scale drops by guard_factor."""
        payload = load_checkpoint(self.best_path)
        with torch.random.fork_rng():  # building the nets draws initial weights
            best = nets_from_checkpoint(payload, self.best_path)
        with state.exclusive(), torch.no_grad():
            state.nets.load_state_dict(best.state_dict())
        self.restores += 1


def held_steps(history: list[tuple[int, float, bool]]) -> list[int]:
    """For each validation of a run ((steps, mean ratio, restored) in order), the steps
    of the validation whose weights the run went on from: its own, or, where the guard
    sent it back, the best one before it (what best.pt then held)."""
    held, best = [], None
    for steps, mean, restored in history:
        if restored and best is not None:
            held.append(best[0])
            continue
        held.append(steps)
        if best is None or mean < best[1]:
            best = (steps, mean)
    return held
