"""The adaptive PID controller (paper Section III): the static cascade with its four inner
loops' gains set each step by the self-tuning nets, plus the bookkeeping that turns
control steps into training transitions.

With `AgentConfig.outer_agents` there are six SISO agents: x and y (after roll, pitch,
yaw, z) tune the outer loop's position gains, from the same kind of delayed inputs
(their u is the world-frame acceleration command, m/s^2, s the position, m). The tuner
runs before the outer loop (its inputs are from t-1), so both loops fly the gains of the
same step. The `ControlOutput` stays the inner four axes' (its gains (4, 3)); the
outer loop's gains of the last step are `last_outer_gains`.

With `AgentConfig.feedforward_gain = "learned"` the tuner's fourth output per axis sets
the feed-forward's gain, rate-limited (`_gain_of`); the gain flown is `ff_gain`, and
`ControlOutput.feedforward` is the scaled feed-forward that was added.

One `AdaptivePID` drives E environments at once (E = 1: a plain `Controller`; E = W x E
for A2C's lockstep environments, E per A3C worker): every step is array arithmetic over
the environments, axes first, (A, E, ...): one numpy forward of the tuner net and one
of the identifier for all E, the cascade PID over E (`mjpid.control.batched`: the
batched 2-DOF PID, or the scalar one at E = 1 and for the band design), the residual
filter, the delayed inputs and the step records as (A, E, ...) arrays. Environment i of
E gets the numbers it gets alone (tests/test_batched_agent.py). Rollouts run without
autograd; an update recomputes the gains with gradients on the stored inputs
(`objectives.compute_losses`). About 540 lines, one idea: the controller's acting step
and the bootstrap step share every array they record (the records' layout is
`records.py`, the optimiser `optim.py`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np
import torch

from mjpid.control import CascadeDesign, ControlOutput
from mjpid.control.batched import BatchControlOutput, RowObservations, batched_cascade
from mjpid.errors import TrainingError
from mjpid.learning.bounds import gain_multiplier, unit_gain
from mjpid.learning.config import AgentConfig
from mjpid.learning.disturbance import ResidualFilter, identifier_mean
from mjpid.learning.nets import (
    DTYPE,
    VALUE_INPUTS,
    AgentNets,
    mlp_apply_numpy,
    numpy_layers,
    tuner_input_size,
    value_input_size,
)
from mjpid.learning.objectives import Batch, LossTerms, Scales, compute_losses
from mjpid.learning.optim import apply_update
from mjpid.learning.records import StepRecords, record_fields
from mjpid.sim.vehicle import QuadrotorParams

#: Observation keys the agent and its cascade read.
_OBS_KEYS = (
    "position",
    "velocity",
    "euler",
    "euler_rates",
    "reference_position",
    "reference_velocity",
    "reference_yaw",
)


class AdaptivePID:
    """Self-tuning cascaded PID over E environments, with optional online learning."""

    name = "adaptive_pid"

    def __init__(
        self,
        params: QuadrotorParams,
        nets: AgentNets,
        config: AgentConfig,
        dt: float = 0.01,
        *,
        n_envs: int = 1,
        design: CascadeDesign | None = None,
        record: bool = True,
        optimizer: torch.optim.Optimizer | None = None,
        seed: int | None = None,
        label: str = "adaptive_pid",
    ):
        """Args:
        params: the vehicle.
        nets: the axes' networks (shared with a trainer, or loaded from a checkpoint).
        config: objective, scales, gain range, rollout length.
        dt: control period, s.
        n_envs: environments driven at once.
        design: static cascade design (K^s and limits); default the committed one.
        record: keep transitions for learning (False for frozen evaluation).
        optimizer: if given, `act` runs an update every rollout_length steps (online
          learning, E = 1); trainers leave it None and update themselves.
        seed: seed of the sysid sample noise.
        """
        self.params = params
        self.nets = nets
        self.config = config
        self.dt = dt
        self.label = label
        self.axes = config.n_axes
        self.n_envs = n_envs
        if getattr(nets, "axes", self.axes) != self.axes:
            raise TrainingError(
                f"nets for {nets.axes} axes, but the config asks for {self.axes} agents "
                "(outer_agents); build them with AgentNets.for_config"
            )
        self._outer = config.outer_agents
        self.pid = batched_cascade(params, n_envs, design, dt)
        """The cascade over the E environments (`mjpid.control.batched`)."""
        self.design = self.pid.design
        static = self.pid.static_gains
        self.static_gains = torch.tensor(static, dtype=DTYPE)
        """K^s of the four inner loops, shape=(4, 3) (what `ControlOutput.gains` scales;
        the x/y agents' are the cascade's `static_xy_gains`)."""
        if self._outer:  # x, y after the inner four
            static = np.concatenate([static, self.pid.static_xy_gains])
        self._static_torch = torch.tensor(static, dtype=DTYPE)  # every agent's, (A, 3)
        self.scales = Scales.from_config(config, dt)
        self._static_np = static[:, None, :]  # (A, 1, 3)
        self.last_outer_gains: np.ndarray | None = None
        """outer_agents: (Kp, Ki, Kd) of x and y flown in the last step (by the last of
        the environments acted on), shape=(2, 3)."""
        command, state = (
            np.array(config.axis_scales("command")),
            np.array(config.axis_scales("state")),
        )
        integral, rate = (
            np.array(config.axis_scales("integral")),
            np.array(config.axis_scales("rate")),
        )
        self._input_scale = np.stack(
            [command, command, state, state, state, integral, rate], axis=1
        )[:, None, :]  # (A, 1, 7)
        self.record = record or optimizer is not None
        self.optimizer = optimizer
        self.generator = torch.Generator().manual_seed(0 if seed is None else seed)
        self._tuner_layers = numpy_layers(nets.tuner.mlp.layers())  # views of the live weights
        self._policy = config.objective == "return"
        self._n_value = value_input_size(config.value_inputs)
        self._fields = record_fields(
            tuner_input_size(config.tuner_inputs),
            self._policy,
            self._n_value,
            config.tuner_outputs,
        )
        # The return objective's rollouts sample f ~ N(net(x), exp(log_std)^2); frozen
        # evaluation (record=False) flies the mean.
        self._sample = self.record and config.objective == "return"
        # Frozen over E (the matrix's and validation's batches): each environment's
        # forwards as its own one-row product, so it flies what it flies alone bit for
        # bit (training keeps the block product, its runs' numbers unchanged).
        self._by_row = not self.record and n_envs > 1
        if config.objective == "return" and nets.log_std is None:
            raise TrainingError("the return objective needs nets with a policy log-std")
        self._log_std = None if nets.log_std is None else nets.log_std.detach().numpy()
        self._rng = np.random.default_rng(0 if seed is None else seed)
        self._value_scale = np.stack([state, integral, rate, rate, rate, command], axis=1)[
            :, None, :
        ]  # (A, 1, 6): e_p, e_i, e_d, rate, reference rate, u(t-1)
        # The identifier's residual is tracked when the tuner sees it or it drives the
        # feed-forward (`mjpid.learning.disturbance`).
        self._plant = config.tuner_inputs == "plant"
        self._feedforward = config.feedforward == "identifier"
        self._scheduled = config.feedforward_gain == "learned"
        self._gain_step = config.feedforward_gain_rate * dt  # largest change per step
        self._sysid_layers = numpy_layers(nets.actor.mlp.layers())
        self._nominal = config.identifier_prior == "nominal"
        self._sysid_scales = {
            "command": command[:, None],
            "state": state[:, None],
            "rate": rate[:, None],
        }
        self._command = command[:, None]
        self._z_xy = slice(2, 3) if not self._outer else [2, 0, 1]  # z[, x, y] of a vector
        self._start_state()

    def _start_state(self) -> None:
        """Every environment before its first step: no history, no records."""
        e, a = self.n_envs, self.axes
        self._hist = np.zeros((a, e, 7))
        """The tuner's delayed inputs, raw units, shape=(A, E, 7): u(t-1), u(t-2), s(t-1),
        s(t-2), e_p(t-1), e_i(t-1), e_d(t-1)."""
        self._started = np.zeros(e, dtype=bool)
        self._all_started = False
        self._ref_prev = np.zeros((a, e))  # the axis references of the step before
        self._has_ref_prev = np.zeros(e, dtype=bool)
        self._all_ref_prev = False
        self.residual = None
        """The identifier's residual filter over E (plant inputs, feed-forward), or None."""
        if self._plant or self._feedforward:
            c = self.config
            self.residual = ResidualFilter(
                c.axis_scales("command"),
                self.dt,
                c.residual_tau,
                c.feedforward_tau,
                c.feedforward_limit,
                c.feedforward_washout_tau,
                c.feedforward_washout_order,
                num_envs=e,
            )
        self.ff_gain: np.ndarray | None = None
        """feedforward_gain "learned": the feed-forward gain applied in each environment's
        last step, shape=(A, E) (x and y, which get no feed-forward, have one too)."""
        if self._scheduled:
            self.ff_gain = np.zeros((a, e))
            self._gain_started = np.zeros(e, dtype=bool)
        self._records = StepRecords(self.config.rollout_length + 2, self._fields, e, self.axes)

    # --------------------------------------------------------------------------------
    def reset(self) -> None:
        self.pid.reset()
        self._start_state()

    def act(self, observation: Mapping[str, np.ndarray]) -> ControlOutput:
        """One control step for a single environment (the `Controller` interface)."""
        if self.n_envs != 1:
            raise TrainingError(f"act flies one environment; this agent has {self.n_envs}")
        out = self._step(RowObservations(observation), None).row(0)
        if self.optimizer is not None and self.ready():
            self.update_online()
        return out

    def act_batch(self, observation: Mapping[str, np.ndarray], active=None) -> BatchControlOutput:
        """One control step of the E environments: observation named (E, k) arrays;
        active (E,) bool masks environments that ended (their rows of the result are
        zeros, their state untouched)."""
        if active is None or active.all():
            return self._step({key: observation[key] for key in _OBS_KEYS}, None)
        rows = np.nonzero(active)[0]
        out = self._step({key: observation[key][rows] for key in _OBS_KEYS}, rows)
        full = {}
        for f in dataclasses.fields(BatchControlOutput):
            value = getattr(out, f.name)
            if isinstance(value, np.ndarray):
                whole = np.zeros((self.n_envs, *value.shape[1:]), dtype=value.dtype)
                whole[rows] = value
                full[f.name] = whole
        return BatchControlOutput(**full)

    def _step(self, obs, rows) -> BatchControlOutput:
        """One control step of environments `rows` (None: all); obs: their (R, k) arrays."""
        x, meas = self._observe(obs, rows)
        f = mlp_apply_numpy(self._tuner_layers, x, by_row=self._by_row)  # (A, R, 3|4) pre-squash
        if self._sample:
            f = f + np.exp(self._log_std) * self._rng.standard_normal(f.shape)
        gains = self._static_np * gain_multiplier(np.tanh(f[..., :3]), self.config.gain_bounds)
        hist = self._hist if rows is None else self._hist[:, rows]
        u_prev = hist[:, :, 0].copy() if self._policy else None
        ff = self._feedforward_of(rows, f, commit=True)
        refs, errors, rate, value_input, outer_u = self._errors(obs, rows, gains, hist, ff)
        # errors[:, :4] is a view: a bumpless rescale of e_i shows in errors
        out = self.pid.apply_gains(
            obs,
            gains[:4].swapaxes(0, 1),
            refs[:4].swapaxes(0, 1),
            meas[:4].swapaxes(0, 1),
            errors[:4].swapaxes(0, 1),
            feedforward=None if ff is None else ff[:4].swapaxes(0, 1),
            rows=rows,
        )
        u = out.commands.T
        if outer_u is not None:
            u = np.concatenate([u, outer_u])
        if self.residual is not None:  # predict s(t+1) from the applied u(t)
            self.residual.predict(
                identifier_mean(
                    self._sysid_layers,
                    u,
                    meas,
                    hist[:, :, 2],
                    self._sysid_scales,
                    self.dt,
                    self._nominal,
                    by_row=self._by_row,
                ),
                rows,
            )
        if self.record:
            values = _step_values(x, errors, u, meas, hist, rate, refs)
            if self._policy:
                values.update({"u_prev": u_prev, "action": f, "value_input": value_input})
            self._records.append(rows, values)
        _shift_history(hist, u, meas, errors)
        if rows is None:
            self._ref_prev = refs
        else:
            self._hist[:, rows] = hist
            self._ref_prev[:, rows] = refs
        return out

    def _observe(self, obs, rows) -> tuple[np.ndarray, np.ndarray]:
        """The tuner's (delayed) input (A, R, n) at t for environments `rows` and the
        measured s(t) (A, R); steps the residual filter. Needs nothing of this step's
        outer loop."""
        pos = obs["position"].T
        meas = np.concatenate((obs["euler"].T, pos[self._z_xy]))  # roll, pitch, yaw, z[, x, y]
        started = self._started if rows is None else self._started[rows]
        if not self._all_started and not started.all():
            # first step: no past commands or errors, past states = now
            new = np.nonzero(~started)[0]
            idx = new if rows is None else rows[new]
            self._hist[:, idx] = 0.0
            self._hist[:, idx, 2] = self._hist[:, idx, 3] = meas[:, new]
            self._started[idx] = True
            self._all_started = bool(self._started.all())
        hist = self._hist if rows is None else self._hist[:, rows]
        x = hist / self._input_scale
        if self.residual is not None:
            self.residual.observe(meas, rows)
        if self._plant:
            ff = self._feedforward_of(rows)
            if ff is None:
                ff = np.zeros(meas.shape)
            residual = self.residual.residual if rows is None else self.residual.residual[:, rows]
            plant = np.stack([residual, ff / self._command], 2)
            x = np.concatenate([x, plant], axis=2)
        return x, meas

    def _feedforward_of(self, rows, f=None, commit: bool = False) -> np.ndarray | None:
        """The feed-forward per axis (A, R), or None without one. x and y get none: their
        nominal model (the commanded world acceleration) leaves out the attitude loop's
        lag, and an untrained nominal identifier's x/y feed-forward crashed the nominal
        square at 37.7 s (measured); their residual is still tracked (plant inputs).

        f: the tuner's outputs (A, R, 4) of this step, with feedforward_gain "learned":
        the feed-forward is then scaled by the applied gain `_gain_of` (commit: this step
        is flown, the gain's state moves; without f, the unscaled estimate, what the
        plant tuner inputs see)."""
        if not self._feedforward:
            return None
        ff = self.residual.feedforward(rows)
        if self._outer:
            ff[4:] = 0.0
        if self._scheduled and f is not None:
            ff = ff * self._gain_of(f[..., 3], rows, commit)
        return ff

    def _gain_of(self, f_gain: np.ndarray, rows, commit: bool) -> np.ndarray:
        """The feed-forward gain applied at this step, shape=(A, R): the tuner's target
        g = unit_gain(f_gain) in (0, 1), followed from the last applied gain by at most
        feedforward_gain_rate dt (bumpless: the command's step due to the gain change,
        (g(t) - g(t-1)) ff(t), is within that times |ff(t)|; a rate limit rather than
        a velocity form g(t) (ff(t) - ff(t-1)) summed, which would keep, as a standing
        bias, whatever an on-off gain history left behind). An environment's first
        step takes the target: there is no command before it to bump."""
        target = unit_gain(f_gain, self.config.feedforward_gain_init)
        started = self._gain_started if rows is None else self._gain_started[rows]
        last = self.ff_gain if rows is None else self.ff_gain[:, rows]
        step = self._gain_step
        gain = np.where(started, last + np.clip(target - last, -step, step), target)
        if commit:
            if rows is None:
                self.ff_gain[:] = gain
                self._gain_started[:] = True
            else:
                self.ff_gain[:, rows] = gain
                self._gain_started[rows] = True
        return gain

    def _errors(self, obs, rows, gains: np.ndarray, hist: np.ndarray, ff: np.ndarray | None):
        """Run the outer loop of environments `rows` (with the x/y agents' gains and
        feed-forward when there are outer agents) -> per-axis references (A, R), errors
        (A, R, 3), rates (A, R), the value net's input (A, R, 6) or None, and the x/y
        commands (2, R) or None."""
        if self._outer:
            self.last_outer_gains = gains[4:, -1]
            refs, _, errors = self.pid.axis_errors(
                obs,
                gains[4:].swapaxes(0, 1),
                None if ff is None else ff[4:].T,
                rows=rows,
            )
            outer_errors, outer_u = self.pid.last_outer
            ref_pos = obs["reference_position"]
            refs = np.concatenate([refs.T, ref_pos[:, :2].T])
            errors = np.concatenate([errors.swapaxes(0, 1), outer_errors.swapaxes(0, 1)])
            outer_u = outer_u.T
        else:
            refs, _, errors = self.pid.axis_errors(obs, rows=rows)
            refs, errors = refs.T, errors.swapaxes(0, 1)  # a view: rescales show in both
            outer_u = None
        has_prev = self._has_ref_prev if rows is None else self._has_ref_prev[rows]
        if not self._all_ref_prev and not has_prev.all():
            new = np.nonzero(~has_prev)[0]
            idx = new if rows is None else rows[new]
            self._ref_prev[:, idx] = refs[:, new]
            self._has_ref_prev[idx] = True
            self._all_ref_prev = bool(self._has_ref_prev.all())
        rate = np.concatenate((obs["euler_rates"].T, obs["velocity"].T[self._z_xy]))
        value_input = None
        if self._policy:
            ref_prev = self._ref_prev if rows is None else self._ref_prev[:, rows]
            value_input = np.empty((*rate.shape, self._n_value))
            value_input[..., :3] = errors  # copied: a bumpless gain change rescales e_i in place
            value_input[..., 3] = rate
            ref_step = refs - ref_prev
            ref_step[2] = (ref_step[2] + math.pi) % (2.0 * math.pi) - math.pi  # yaw: wrapped
            value_input[..., 4] = ref_step / self.dt
            value_input[..., 5] = hist[:, :, 0]
            value_input[..., :VALUE_INPUTS] /= self._value_scale
            if self._n_value > VALUE_INPUTS:  # value_inputs "tracking": m, m/s, every axis
                value_input[..., VALUE_INPUTS : VALUE_INPUTS + 3] = obs["position_error"]
                value_input[..., VALUE_INPUTS + 3 :] = obs["reference_velocity"] - obs["velocity"]
        return refs, errors, rate, value_input, outer_u

    def finish_episode(self, i: int, observation: Mapping[str, np.ndarray], terminal: bool) -> None:
        """Record the episode's last observation (not acted on) so its transition counts.

        terminal: the episode ended by a failure (no bootstrap from the last state).
        """
        obs = {key: observation[key][None] for key in _OBS_KEYS}
        self.finish_episodes(obs, np.array([i]), np.array([terminal]))

    def finish_episodes(self, observation: Mapping[str, np.ndarray], rows, terminal) -> None:
        """`finish_episode` of environments `rows` (indices (R,)); observation: their
        (R, k) arrays; terminal (R,) bool."""
        if not self.record:
            return
        rows = np.asarray(rows, dtype=int)
        recorded = self._records.n[rows] > 0
        if not recorded.any():
            return
        obs = {key: observation[key] for key in _OBS_KEYS}
        if not recorded.all():
            rows, terminal = rows[recorded], np.asarray(terminal)[recorded]
            obs = {key: value[recorded] for key, value in obs.items()}
        x, meas = self._observe(obs, rows)
        f = mlp_apply_numpy(self._tuner_layers, x)  # the mean: nothing is applied
        gains = self._static_np * gain_multiplier(np.tanh(f[..., :3]), self.config.gain_bounds)
        hist = self._hist[:, rows]
        ff = self._feedforward_of(rows, f)
        refs, errors, rate, value_input, _ = self._errors(obs, rows, gains, hist, ff)
        u = (gains * errors).sum(axis=2)  # the critic's input at the last state (not applied)
        if ff is not None:
            u = u + ff
        values = _step_values(x, errors, u, meas, hist, rate, refs)
        if self._policy:  # the action is not applied: only the state (the bootstrap) is used
            values.update(
                {
                    "u_prev": hist[:, :, 0],
                    "action": np.zeros((self.axes, len(rows), self.config.tuner_outputs)),
                    "value_input": value_input,
                }
            )
        self._records.append(rows, values)
        self._records.terminal[rows] = terminal

    # learning --------------------------------------------------------------------------
    def ready(self) -> bool:
        """Whether some environment holds a full rollout (rollout_length transitions)."""
        return self._records.largest >= self.config.rollout_length + 1

    def pending(self) -> bool:
        """Whether any transition is waiting (e.g. the tail of an episode)."""
        return self._records.largest >= 2

    def take_batch(self, flush: bool = False) -> Batch | None:
        """Pop complete transitions into a `Batch`: full rollouts, or everything if flush."""
        taken = self._records.take(self.config.rollout_length, flush)
        if taken is None:
            return None
        now, nxt, boot = taken

        def tensor(v):
            return torch.from_numpy(v)

        n = sum(len(b) for b in boot)
        policy = {}
        if self._policy:
            policy = {
                "action": tensor(now["action"]),
                "value_input": tensor(now["value_input"]),
                "value_input_next": tensor(nxt["value_input"]),
                "u_prev": tensor(now["u_prev"]),
            }
        return Batch(
            tuner_input=tensor(now["tuner_input"]),
            errors=tensor(now["errors"]),
            u=tensor(now["u"]),
            s=tensor(now["s"]),
            s_prev=tensor(now["s_prev"]),
            s_next=tensor(nxt["s"]),
            rate_next=tensor(nxt["rate"]),
            errors_next=tensor(nxt["errors"]),
            reference_next=tensor(nxt["reference"]),
            u_next=tensor(nxt["u"]),
            bootstrap=torch.from_numpy(np.concatenate(boot)).reshape(1, n),
            noise=torch.randn((self.axes, n), generator=self.generator, dtype=DTYPE),
            segments=tuple(len(b) for b in boot),
            **policy,
        )

    def losses(self, batch: Batch) -> LossTerms:
        """The update's losses on this agent's nets."""
        return compute_losses(self.nets, batch, self.config, self.scales, self._static_torch)

    def next_losses(self, flush: bool = False) -> LossTerms | None:
        """Losses on the pending transitions (`take_batch`), or None if there are none.

        Raises `TrainingError` if the loss is not finite.
        """
        batch = self.take_batch(flush=flush)
        if batch is None:
            return None
        terms = self.losses(batch)
        if not torch.isfinite(terms.total):
            raise TrainingError("non-finite training loss (NaN or inf); lower the learning rates")
        return terms

    def update_online(self, flush: bool = False) -> LossTerms | None:
        """One optimiser step on the pending transitions (online learning)."""
        terms = self.next_losses(flush)
        if terms is None:
            return None
        apply_update(self.nets, self.optimizer, terms.total, self.config.grad_clip)
        return terms


def _step_values(x, errors, u, meas, hist, rate, refs) -> dict[str, np.ndarray]:
    """One step's record fields common to every objective, (A, R, ...) each: the tuner's
    input, the PID errors, the command u, the measured s and s(t-1), the rate, the
    reference."""
    return {
        "tuner_input": x,
        "errors": errors,
        "u": u,
        "s": meas,
        "s_prev": hist[:, :, 2],
        "rate": rate,
        "reference": refs,
    }


def _shift_history(hist: np.ndarray, u: np.ndarray, s: np.ndarray, errors: np.ndarray) -> None:
    """Advance the tuner's delayed inputs (A, R, 7) by one step, in place."""
    hist[:, :, 1] = hist[:, :, 0]
    hist[:, :, 0] = u
    hist[:, :, 3] = hist[:, :, 2]
    hist[:, :, 2] = s
    hist[:, :, 4:] = errors
