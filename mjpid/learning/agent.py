"""The adaptive PID controller (paper Section III): the static cascade with its four inner
loops' gains set each step by the self-tuning nets, plus the bookkeeping that turns
control steps into training transitions.

With `AgentConfig.outer_agents` there are six SISO agents: x and y (after roll, pitch,
yaw, z) tune the outer loop's position gains, from the same kind of delayed inputs
(their u is the world-frame acceleration command, m/s^2, s the position, m). The tuner
runs before the outer loop (its inputs are from t-1), so both loops fly the gains of the
same step. The `ControlOutput` stays the inner four axes' (its gains (4, 3)); the
outer loop's gains of the last step are `last_outer_gains`.

One `AdaptivePID` drives E environments at once (E = 1: a plain `Controller`; E = W for
A2C's lockstep environments), with one batched forward pass of the tuner nets per
step. Rollouts run without autograd; an update recomputes the gains with gradients on
the stored inputs (`objectives.compute_losses`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import torch

from mjpid.control import CascadeDesign, CascadePID, ControlOutput
from mjpid.errors import TrainingError
from mjpid.learning.bounds import gain_multiplier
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
from mjpid.sim.vehicle import QuadrotorParams


def _fields(
    tuner_inputs: int, policy: bool, value_inputs: int = VALUE_INPUTS
) -> dict[str, tuple[int, ...]]:
    """Per-step record fields and their shapes per axis (policy: the return objective's)."""
    fields = {
        "tuner_input": (tuner_inputs,),
        "errors": (3,),
        "u": (),
        "s": (),
        "s_prev": (),
        "rate": (),
        "reference": (),
    }
    if policy:
        fields.update({"u_prev": (), "action": (3,), "value_input": (value_inputs,)})
    return fields


#: Fields of step t+1 that complete transition t (value_input: when recorded).
_NEXT = ("s", "rate", "errors", "reference", "u", "value_input")


class _Slot:
    """One environment's delayed inputs for the tuner, and its pending step records.

    hist (A, 7), raw units: u(t-1), u(t-2), s(t-1), s(t-2), e_p(t-1), e_i(t-1), e_d(t-1).
    ref_prev (A,): the axis references of the step before (the value net's reference rate).
    Records live in preallocated arrays (steps first), grown if a trainer lags.
    """

    def __init__(
        self,
        capacity: int,
        fields: dict[str, tuple[int, ...]],
        residual: ResidualFilter | None,
        axes: int,
    ):
        self.hist: np.ndarray | None = None
        self.ref_prev: np.ndarray | None = None
        self.residual = residual  # the identifier's residual (plant inputs, feed-forward)
        self.n = 0
        self.terminal = False
        self.buf = {k: np.empty((capacity, axes, *shape)) for k, shape in fields.items()}

    def append(self, **values) -> None:
        if self.n == len(self.buf["u"]):
            self.buf = {k: np.concatenate([v, np.empty_like(v)]) for k, v in self.buf.items()}
        for k, v in values.items():
            self.buf[k][self.n] = v
        self.n += 1

    def drop_front(self, count: int) -> None:
        """Forget the first `count` records (keep the rest at the front)."""
        keep = self.n - count
        for v in self.buf.values():
            v[:keep] = v[count : self.n]
        self.n = keep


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
        if getattr(nets, "axes", self.axes) != self.axes:
            raise TrainingError(
                f"nets for {nets.axes} axes, but the config asks for {self.axes} agents "
                "(outer_agents); build them with AgentNets.for_config"
            )
        self._outer = config.outer_agents
        self.cascades = [CascadePID(params, design, dt) for _ in range(n_envs)]
        self.design = self.cascades[0].design
        static = self.cascades[0].static_gains
        self.static_gains = torch.tensor(static, dtype=DTYPE)
        """K^s of the four inner loops, shape=(4, 3) (what `ControlOutput.gains` scales;
        the x/y agents' are the cascade's `static_xy_gains`)."""
        if self._outer:  # x, y after the inner four
            static = np.concatenate([static, self.cascades[0].static_xy_gains])
        self._static_torch = torch.tensor(static, dtype=DTYPE)  # every agent's, (A, 3)
        self.scales = Scales.from_config(config, dt)
        self._static_np = static
        self.last_outer_gains: np.ndarray | None = None
        """outer_agents: (Kp, Ki, Kd) of x and y flown in the last step, shape=(2, 3)."""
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
        )  # (A, 7)
        self.record = record or optimizer is not None
        self.optimizer = optimizer
        self.generator = torch.Generator().manual_seed(0 if seed is None else seed)
        self._tuner_layers = numpy_layers(nets.tuner.mlp.layers())  # views of the live weights
        self._policy = config.objective == "return"
        self._n_value = value_input_size(config.value_inputs)
        self._fields = _fields(tuner_input_size(config.tuner_inputs), self._policy, self._n_value)
        # The return objective's rollouts sample f ~ N(net(x), exp(log_std)^2); frozen
        # evaluation (record=False) flies the mean.
        self._sample = self.record and config.objective == "return"
        if config.objective == "return" and nets.log_std is None:
            raise TrainingError("the return objective needs nets with a policy log-std")
        self._log_std = None if nets.log_std is None else nets.log_std.detach().numpy()
        self._rng = np.random.default_rng(0 if seed is None else seed)
        self._value_scale = np.stack(
            [state, integral, rate, rate, rate, command], axis=1
        )  # (A, 6): e_p, e_i, e_d, rate, reference rate, u(t-1)
        # The identifier's residual is tracked when the tuner sees it or it drives the
        # feed-forward (`mjpid.learning.disturbance`).
        self._plant = config.tuner_inputs == "plant"
        self._feedforward = config.feedforward == "identifier"
        self._sysid_layers = numpy_layers(nets.actor.mlp.layers())
        self._nominal = config.identifier_prior == "nominal"
        self._sysid_scales = {"command": command, "state": state, "rate": rate}
        self.slots = [self._new_slot() for _ in range(n_envs)]

    def _new_slot(self) -> _Slot:
        residual = None
        if self._plant or self._feedforward:
            c = self.config
            residual = ResidualFilter(
                c.axis_scales("command"),
                self.dt,
                c.residual_tau,
                c.feedforward_tau,
                c.feedforward_limit,
                c.feedforward_washout_tau,
                c.feedforward_washout_order,
            )
        return _Slot(self.config.rollout_length + 2, self._fields, residual, self.axes)

    # --------------------------------------------------------------------------------
    def reset(self) -> None:
        for cascade in self.cascades:
            cascade.reset()
        self.slots = [self._new_slot() for _ in self.cascades]

    def act(self, observation: Mapping[str, np.ndarray]) -> ControlOutput:
        """One control step for a single environment (the `Controller` interface)."""
        out = self.act_batch([observation])[0]
        if self.optimizer is not None and self.ready():
            self.update_online()
        return out

    def act_batch(
        self, observations: Sequence[Mapping[str, np.ndarray] | None], active=None
    ) -> list:
        """One control step for each environment; `active` masks environments that ended."""
        idx = [i for i in range(len(observations)) if active is None or active[i]]
        observed = [self._observe(i, observations[i]) for i in idx]
        if len(observed) == 1:
            x = observed[0][0][:, None, :]
        else:
            x = np.stack([p[0] for p in observed], axis=1)  # (A, E, 7)
        f = mlp_apply_numpy(self._tuner_layers, x)  # (A, E, 3) pre-tanh
        if self._sample:
            f = f + np.exp(self._log_std) * self._rng.standard_normal(f.shape)
        adjust = np.tanh(f)
        outputs: list[ControlOutput | None] = [None] * len(observations)
        for j, i in enumerate(idx):
            x_i, meas = observed[j]
            gains = self._static_np * gain_multiplier(adjust[:, j, :], self.config.gain_bounds)
            slot = self.slots[i]
            u_prev = slot.hist[:, 0].copy() if self._policy else None
            ff = self._feedforward_of(slot)
            refs, errors, rate, value_input, outer_u = self._errors(i, observations[i], gains, ff)
            # errors[:4] is a view: a bumpless rescale of e_i shows in errors
            out = self.cascades[i].apply_gains(
                observations[i],
                gains[:4],
                refs[:4],
                meas[:4],
                errors[:4],
                feedforward=None if ff is None else ff[:4],
            )
            outputs[i] = out
            u = out.commands if outer_u is None else np.concatenate([out.commands, outer_u])
            if slot.residual is not None:  # predict s(t+1) from the applied u(t)
                slot.residual.predict(
                    identifier_mean(
                        self._sysid_layers,
                        u,
                        meas,
                        slot.hist[:, 2],
                        self._sysid_scales,
                        self.dt,
                        self._nominal,
                    )
                )
            if self.record:
                policy = {}
                if self._policy:
                    policy = {"u_prev": u_prev, "action": f[:, j, :], "value_input": value_input}
                slot.append(
                    tuner_input=x_i,
                    errors=errors,
                    u=u,
                    s=meas,
                    s_prev=slot.hist[:, 2],
                    rate=rate,
                    reference=refs,
                    **policy,
                )
            _shift_history(slot.hist, u, meas, errors)
            slot.ref_prev = refs
        return outputs

    def _tuner(self, x: np.ndarray) -> np.ndarray:
        """f_st's mean on normalised inputs (A, E, n) -> tanh outputs (A, E, 3), no autograd."""
        return np.tanh(mlp_apply_numpy(self._tuner_layers, x))

    def _observe(self, i: int, obs) -> tuple[np.ndarray, np.ndarray]:
        """The tuner's (delayed) input (A, n) at t for env i and the measured s(t) (A,);
        steps the residual filter. Needs nothing of this step's outer loop."""
        slot = self.slots[i]
        euler, pos = obs["euler"], obs["position"]
        axes = [euler[0], euler[1], float(euler[2]), pos[2]]
        if self._outer:
            axes += [pos[0], pos[1]]
        meas = np.array(axes)
        if slot.hist is None:  # first step: no past commands or errors, past states = now
            slot.hist = np.zeros((self.axes, 7))
            slot.hist[:, 2] = slot.hist[:, 3] = meas
        x = slot.hist / self._input_scale
        if slot.residual is not None:
            slot.residual.observe(meas)
        if self._plant:
            ff = self._feedforward_of(slot)
            if ff is None:
                ff = np.zeros(self.axes)
            plant = np.stack([slot.residual.residual, ff / self._sysid_scales["command"]], 1)
            x = np.concatenate([x, plant], axis=1)
        return x, meas

    def _feedforward_of(self, slot: _Slot) -> np.ndarray | None:
        """The feed-forward per axis (A,), or None without one. x and y get none: their
        nominal model (the commanded world acceleration) leaves out the attitude loop's
        lag, and an untrained nominal identifier's x/y feed-forward crashed the nominal
        square at 37.7 s (measured); their residual is still tracked (plant inputs)."""
        if not self._feedforward:
            return None
        ff = slot.residual.feedforward()
        if self._outer:
            ff[4:] = 0.0
        return ff

    def _errors(self, i: int, obs, gains: np.ndarray, ff: np.ndarray | None):
        """Run env i's outer loop (with the x/y agents' gains and feed-forward when there
        are outer agents) -> per-axis references (A,), errors (A, 3), rates (A,), the value
        net's input (A, 6) or None, and the x/y commands (2,) or None."""
        slot = self.slots[i]
        cascade = self.cascades[i]
        if self._outer:
            self.last_outer_gains = gains[4:]
            refs, _, errors = cascade.axis_errors(obs, gains[4:], None if ff is None else ff[4:])
            outer_errors, outer_u = cascade.last_outer
            ref_pos = obs["reference_position"]
            refs = np.concatenate([refs, [ref_pos[0], ref_pos[1]]])
            errors = np.concatenate([errors, outer_errors])
        else:
            refs, _, errors = cascade.axis_errors(obs)
            outer_u = None
        if slot.ref_prev is None:
            slot.ref_prev = refs
        rates, vel = obs["euler_rates"], obs["velocity"]
        axes = [rates[0], rates[1], rates[2], vel[2]]
        if self._outer:
            axes += [vel[0], vel[1]]
        rate = np.array(axes)
        value_input = None
        if self._policy:
            value_input = np.empty((self.axes, self._n_value))
            value_input[:, :3] = errors  # copied: a bumpless gain change rescales e_i in place
            value_input[:, 3] = rate
            ref_step = refs - slot.ref_prev
            ref_step[2] = (ref_step[2] + math.pi) % (2.0 * math.pi) - math.pi  # yaw: wrapped
            value_input[:, 4] = ref_step / self.dt
            value_input[:, 5] = slot.hist[:, 0]
            value_input[:, :VALUE_INPUTS] /= self._value_scale
            if self._n_value > VALUE_INPUTS:  # value_inputs "tracking": m, m/s, every axis
                value_input[:, VALUE_INPUTS : VALUE_INPUTS + 3] = obs["position_error"]
                value_input[:, VALUE_INPUTS + 3 :] = obs["reference_velocity"] - obs["velocity"]
        return refs, errors, rate, value_input, outer_u

    def finish_episode(self, i: int, observation: Mapping[str, np.ndarray], terminal: bool) -> None:
        """Record the episode's last observation (not acted on) so its transition counts.

        terminal: the episode ended by a failure (no bootstrap from the last state).
        """
        slot = self.slots[i]
        if not self.record or slot.n == 0:
            return
        x, meas = self._observe(i, observation)
        gains = self._static_np * gain_multiplier(
            self._tuner(x[:, None, :])[:, 0, :], self.config.gain_bounds
        )
        ff = self._feedforward_of(slot)
        refs, errors, rate, value_input, _ = self._errors(i, observation, gains, ff)
        u = (gains * errors).sum(axis=1)  # the critic's input at the last state (not applied)
        if ff is not None:
            u = u + ff
        policy = {}
        if self._policy:  # the action is not applied: only the state (the bootstrap) is used
            policy = {
                "u_prev": slot.hist[:, 0],
                "action": np.zeros((self.axes, 3)),
                "value_input": value_input,
            }
        slot.append(
            tuner_input=x,
            errors=errors,
            u=u,
            s=meas,
            s_prev=slot.hist[:, 2],
            rate=rate,
            reference=refs,
            **policy,
        )
        slot.terminal = terminal

    # learning --------------------------------------------------------------------------
    def ready(self) -> bool:
        """Whether some environment holds a full rollout (rollout_length transitions)."""
        need = self.config.rollout_length + 1
        return any(slot.n >= need for slot in self.slots)

    def pending(self) -> bool:
        """Whether any transition is waiting (e.g. the tail of an episode)."""
        return any(slot.n >= 2 for slot in self.slots)

    def take_batch(self, flush: bool = False) -> Batch | None:
        """Pop complete transitions into a `Batch`: full rollouts, or everything if flush."""
        length = self.config.rollout_length
        now = {k: [] for k in self._fields}
        nxt = {k: [] for k in _NEXT if k in self._fields}
        boot = []
        for slot in self.slots:
            available = slot.n - 1
            take = available if flush else (length if available >= length else 0)
            if take > 0:
                # Copies: the buffer is reused (drop_front) before the batch is assembled.
                for k in self._fields:
                    now[k].append(slot.buf[k][:take].copy())
                for k in nxt:
                    nxt[k].append(slot.buf[k][1 : take + 1].copy())
                b = np.ones(take)
                # The window ends at the terminal observation: no bootstrap from it.
                if slot.terminal and take + 1 == slot.n:
                    b[-1] = 0.0
                boot.append(b)
            if flush:
                slot.n = 0
            elif take > 0:
                slot.drop_front(take)
        if not boot:
            return None

        def axes_first(parts):  # [(T, A, ...)] -> tensor (A, B, ...)
            return torch.from_numpy(np.ascontiguousarray(np.swapaxes(np.concatenate(parts), 0, 1)))

        n = sum(len(b) for b in boot)
        policy = {}
        if self._policy:
            policy = {
                "action": axes_first(now["action"]),
                "value_input": axes_first(now["value_input"]),
                "value_input_next": axes_first(nxt["value_input"]),
                "u_prev": axes_first(now["u_prev"]),
            }
        return Batch(
            tuner_input=axes_first(now["tuner_input"]),
            errors=axes_first(now["errors"]),
            u=axes_first(now["u"]),
            s=axes_first(now["s"]),
            s_prev=axes_first(now["s_prev"]),
            s_next=axes_first(nxt["s"]),
            rate_next=axes_first(nxt["rate"]),
            errors_next=axes_first(nxt["errors"]),
            reference_next=axes_first(nxt["reference"]),
            u_next=axes_first(nxt["u"]),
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


def _shift_history(hist: np.ndarray, u: np.ndarray, s: np.ndarray, errors: np.ndarray) -> None:
    """Advance the tuner's delayed inputs by one step, in place."""
    hist[:, 1] = hist[:, 0]
    hist[:, 0] = u
    hist[:, 3] = hist[:, 2]
    hist[:, 2] = s
    hist[:, 4:] = errors


def apply_update(nets: AgentNets, optimizer, loss: torch.Tensor, grad_clip: float) -> None:
    """backward, clip the global gradient norm, step."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(nets.parameters(), grad_clip)
    optimizer.step()


def make_optimizer(nets: AgentNets, config: AgentConfig, optimizer_cls=torch.optim.Adam, **kwargs):
    """Adam with the tuner's and the identification nets' learning rates (and, with
    lr_value, the value net's in a third group).

    The fused implementation: one kernel for all parameters instead of one per tensor
    (measured 150 vs 380 us per step for these nets).
    """
    kwargs.setdefault("fused", True)
    own_value = config.lr_value > 0 and nets.value is not None  # a third group
    groups = [
        {"params": nets.tuner_parameters(with_value=not own_value), "lr": config.lr_tuner},
        {"params": nets.sysid_parameters(), "lr": config.lr_sysid},
    ]
    if own_value:
        groups.append({"params": list(nets.value.parameters()), "lr": config.lr_value})
    return optimizer_cls(groups, **kwargs)
