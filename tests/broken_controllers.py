"""Controllers that break the contract one way each, for tests/test_check_controller.py.
Each wraps the static PID (which keeps the contract) and spoils one thing."""

from __future__ import annotations

import dataclasses

import numpy as np

from mjpid.control import CascadePID


class _Spoiled:
    name = "spoiled"

    def __init__(self, params, dt):
        self.pid, self.params = CascadePID(params, dt=dt), params
        self.steps = 0
        self.rng = np.random.default_rng()  # unseeded on purpose (only `noisy` uses it)

    def reset(self):
        self.pid.reset()
        self.steps = 0

    def act(self, obs):
        self.steps += 1
        return self.spoil(self.pid.act(obs))

    def spoil(self, out):
        return out


def _with(out, **fields):
    return dataclasses.replace(out, **fields)


class NaNThrust(_Spoiled):
    def spoil(self, out):
        t = out.thrusts.copy()
        if self.steps > 50:
            t[2] = np.nan
        return _with(out, thrusts=t)


class OverLimit(_Spoiled):
    def spoil(self, out):
        return _with(out, thrusts=out.thrusts + self.params.thrust_max)


class WrongShape(_Spoiled):
    def spoil(self, out):
        return _with(out, gains=out.gains[:3])


class Raises(_Spoiled):
    def spoil(self, out):
        if self.steps == 10:
            raise ZeroDivisionError("my bug")
        return out


class NotAnOutput(_Spoiled):
    def spoil(self, out):
        return {"thrusts": out.thrusts}


class Falls(_Spoiled):
    def spoil(self, out):
        return _with(out, thrusts=0.2 * out.thrusts)


class Offset(_Spoiled):
    """Hovers steadily 0.3 m below the point: it never reads the reference's z right."""

    def act(self, obs):
        self.steps += 1
        obs = dict(obs)
        obs["reference_position"] = obs["reference_position"] - np.array([0.0, 0.0, 0.3])
        return self.pid.act(obs)


class Noisy(_Spoiled):
    def spoil(self, out):
        return _with(out, thrusts=np.clip(out.thrusts + self.rng.normal(0, 1e-3, 4), 0, None))


class KeepsState(_Spoiled):
    """reset() forgets the PID's state but not its own step count, which biases thrust."""

    def reset(self):
        self.pid.reset()

    def spoil(self, out):
        return _with(out, thrusts=out.thrusts + 1e-6 * min(self.steps, 10_000))


def make_bad_return(params, dt):
    return object()


def make_raises(params, dt):
    raise RuntimeError("no licence for this controller")
