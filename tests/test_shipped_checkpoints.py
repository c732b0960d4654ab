"""The learned controllers shipped as package data (mjpid/checkpoints/NAME.pt) load by
name and fly without retraining (docs/convergence.md, "The shipped checkpoint")."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mjpid.apps.controllers import is_named, make_controller, shipped_checkpoints
from mjpid.apps.evaluate import evaluate
from mjpid.learning.agent import AdaptivePID
from mjpid.paths import CHECKPOINTS_DIR

#: A2C, 16 lockstep environments, the return objective: its best-on-validation weights
#: (issue 23; docs/robustness/diagnosis.md, "A stable learner?").
STABLE = "a2c16_return"


def test_the_stable_checkpoint_is_shipped_small_and_named():
    shipped = shipped_checkpoints()
    assert STABLE in shipped and shipped[STABLE] == CHECKPOINTS_DIR / f"{STABLE}.pt"
    assert shipped[STABLE].stat().st_size < 200_000  # tens of kB, not a run folder
    assert is_named(STABLE)


@pytest.mark.parametrize("name", sorted(shipped_checkpoints()))
def test_a_shipped_checkpoint_flies_by_name_as_by_path(name):
    """By name and by path it is the same frozen learned controller: the same flight,
    to the bit; it flies the nominal square without ending early, and its gains are its
    own (not the static PID's K^s at every step)."""
    by_name, episode = evaluate("square", name, seed=0, seconds=6.0)
    by_path, _ = evaluate("square", str(shipped_checkpoints()[name]), seed=0, seconds=6.0)
    pid, _ = evaluate("square", "pid", seed=0, seconds=6.0)
    assert not by_name["terminated"] and math.isfinite(by_name["headline_cost_m"])
    assert by_name["headline_cost_m"] == by_path["headline_cost_m"]
    assert by_name["headline_cost_m"] != pid["headline_cost_m"]
    ctrl = make_controller(name, *_params_dt())
    assert isinstance(ctrl, AdaptivePID) and not ctrl.record  # frozen: no learning
    gains = episode.trajectory.gains  # (T, 4, 3)
    static = ctrl.static_gains.numpy()
    assert np.abs(gains / static - 1.0).max() > 1e-3


def _params_dt():
    from mjpid.tasks import load

    env = load("square")
    return env.physics.params, env.control_timestep()
