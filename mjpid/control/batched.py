"""The static cascaded PID over E vehicles at once: `CascadePID`'s 2-DOF form on (E, ...) arrays.

The same loops, limits and anti-windup as `mjpid.control.pid.CascadePID` (its docstring
gives the equations), by the same functions (`mjpid.control.cascade`), on arrays with a
leading batch dimension so that one call serves E environments: what costs 30 us per
vehicle in scalar Python costs a few microseconds per vehicle here at E >= 16. Vehicle i of a batch gets the numbers it
gets in a batch of one (every operation is elementwise along the batch), and the scalar
controller's to round-off (`tests/test_batched.py` flies both).

Only the committed 2-DOF design (`integral_mode="back_calculation"`) is batched; the
original band form (`pid_band`) stays scalar, and a design asking for it is refused.

Observations are the batched tasks' (`mjpid.tasks.batched`): named arrays of shape
(E, k), world frame, ZYX Euler angles, SI units. About 550 lines, one idea (a cascade
over E): the batched cascade, and behind the same interface `CascadeList` (the scalar
PIDs: E = 1, the band design) and `ControllerRows` (any scalar controller per row, for
the matrix's batches).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from collections.abc import Mapping

import numpy as np

from mjpid.control import cascade
from mjpid.control.base import ControlOutput
from mjpid.control.gains import CascadeDesign
from mjpid.control.limits import ARRAY, BatchedThrustCap, tilt_setpoints
from mjpid.control.pid import CascadePID
from mjpid.errors import ConfigError
from mjpid.sim.mixer import Mixer
from mjpid.sim.vehicle import QuadrotorParams


@dataclasses.dataclass(frozen=True, eq=False)
class BatchControlOutput:
    """One control step of E vehicles (`ControlOutput`'s fields with a batch axis)."""

    thrusts: np.ndarray
    """Rotor thrust commands after saturation, N, shape=(E, n_rotors): the actions."""
    inputs: np.ndarray
    """Requested wrenches (T N, tau_x, tau_y, tau_z N m) before saturation, shape=(E, 4)."""
    saturated: np.ndarray
    """Whether the mixer changed the request, shape=(E,)."""
    references: np.ndarray
    """Per-axis setpoints (phi_d, theta_d, psi_d rad, z_d m), shape=(E, 4)."""
    measurements: np.ndarray
    """Per-axis measured states (phi, theta, psi rad, z m), shape=(E, 4)."""
    errors: np.ndarray
    """Per-axis PID errors (e_p, e_i, e_d), shape=(E, 4, 3)."""
    commands: np.ndarray
    """Per-axis accelerations (rad/s^2 roll, pitch, yaw; m/s^2 z), shape=(E, 4)."""
    gains: np.ndarray
    """Per-axis gains (Kp, Ki, Kd) used, shape=(E, 4, 3)."""
    feedforward: np.ndarray | None = None
    """Per-axis feed-forward accelerations, shape=(E, 4), or None."""
    outputs: tuple[ControlOutput, ...] | None = None
    """The scalar controllers' own outputs, one per row, when `CascadeList` made it."""

    def row(self, i: int) -> ControlOutput:
        """Row i as the single controller's `ControlOutput`."""
        if self.outputs is not None:
            return self.outputs[i]
        return ControlOutput(
            thrusts=self.thrusts[i],
            inputs=self.inputs[i],
            saturated=bool(self.saturated[i]),
            references=self.references[i],
            measurements=self.measurements[i],
            errors=self.errors[i],
            commands=self.commands[i],
            gains=self.gains[i],
            feedforward=None if self.feedforward is None else self.feedforward[i],
        )


class BatchedCascadePID:
    """Static cascaded PID (2-DOF form) for E vehicles of one model."""

    name = "pid"

    def __init__(
        self,
        params: QuadrotorParams,
        num_envs: int,
        design: CascadeDesign | None = None,
        dt: float = 0.01,
    ):
        """params: the (nominal) vehicle; num_envs: E; design: loop designs and limits
        (default the committed static design); dt: control period, s."""
        self.params = params
        self.num_envs = num_envs
        self.design = design or CascadeDesign.load()
        if self.design.integral_mode != "back_calculation":
            raise ConfigError(
                "the batched PID implements the 2-DOF design (integral_mode "
                f"'back_calculation'), not '{self.design.integral_mode}'"
            )
        self.dt = dt
        self.mixer = Mixer(params)
        self.static_gains = self.design.axis_gains()
        self.static_xy_gains = np.tile(self.design.xy.gains(), (2, 1))
        self._xy_limit = self.design.xy.integral_limit
        loops = self.design.axis_loops()
        self._axis_limits = np.array([d.integral_limit for d in loops])
        xy, rp = self.design.xy, self.design.roll_pitch
        weighted = (xy, xy, rp, rp, self.design.z)  # x, y, roll, pitch, z
        w = [d.setpoint_weight() for d in weighted]
        if not self.design.attitude_weighting:
            w[2] = w[3] = 1.0
        self._weights = np.array(w)
        self._lp_gains = np.array([1.0 - math.exp(-dt / d.prefilter_time()) for d in weighted])
        self._xy_tt = xy.tracking_time()
        self._axis_tt = np.array([d.tracking_time() for d in loops])
        self._thrust_cap = BatchedThrustCap(self.mixer)
        self._allocation = cascade.Allocation(params, self.design, self._thrust_cap, ops=ARRAY)
        e = num_envs
        self._xy_integral = np.zeros((e, 2))
        self._axis_integral = np.zeros((e, 4))
        self._lp = np.zeros((e, 5))
        self._started = np.zeros(e, dtype=bool)
        self._last_ki = np.zeros((e, 4))
        self._has_last = np.zeros(e, dtype=bool)
        self._last_xy_ki = np.zeros((e, 2))
        self._has_last_xy = np.zeros(e, dtype=bool)
        self.last_outer: tuple[np.ndarray, np.ndarray] | None = None
        self.reset()

    def reset(self, indices=None) -> None:
        """Forget the state of these vehicles (all when None) before their episodes."""
        idx = slice(None) if indices is None else np.asarray(indices, dtype=int)
        self._xy_integral[idx] = 0.0
        self._axis_integral[idx] = 0.0
        self._started[idx] = False
        self._has_last[idx] = False
        self._has_last_xy[idx] = False

    _STATE = (
        "_xy_integral",
        "_axis_integral",
        "_lp",
        "_started",
        "_last_ki",
        "_has_last",
        "_last_xy_ki",
        "_has_last_xy",
    )

    def state(self) -> dict[str, np.ndarray]:
        """A copy of every vehicle's controller state (integrators, filters, last gains)."""
        return {name: getattr(self, name).copy() for name in self._STATE}

    def restore(self, state: dict[str, np.ndarray], rows) -> None:
        """Put these vehicles' controller state back from `state` (`state()`'s)."""
        for name in self._STATE:
            getattr(self, name)[rows] = state[name][rows]

    @contextlib.contextmanager
    def _rows(self, rows):
        """Work on these vehicles only (None: all): their state gathered, then put back."""
        if rows is None:
            yield
            return
        full = {name: getattr(self, name) for name in self._STATE}
        count = self.num_envs
        for name, value in full.items():
            setattr(self, name, value[rows])
        self.num_envs = len(rows)
        try:
            yield
        finally:
            for name, value in full.items():
                value[rows] = getattr(self, name)
                setattr(self, name, value)
            self.num_envs = count

    # --------------------------------------------------------------------------------
    def _weighted(self, i: int, r, y, rate=None):
        """2-DOF weighted error of filter i: b r + (1 - b) LP(r) - y, shape=(E,)."""
        self._lp[:, i] = cascade.prefilter(self._lp[:, i], self._lp_gains[i], r, rate, self.dt)
        return cascade.weighted_error(self._weights[i], r, self._lp[:, i], y)

    def axis_errors(
        self,
        obs: Mapping[str, np.ndarray],
        xy_gains: np.ndarray | None = None,
        xy_feedforward: np.ndarray | None = None,
        *,
        rows=None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The outer loop; per-axis (references (E, 4), measurements (E, 4), errors
        (E, 4, 3)). xy_gains: (Kp, Ki, Kd) of x and y, shape=(E, 2, 3) (default static);
        xy_feedforward: world-frame accelerations (x, y), m/s^2, shape=(E, 2).
        rows: only these vehicles (indices (R,); obs and the arrays then have R rows),
        the others' state untouched. Sets `last_outer`."""
        with self._rows(rows):
            return self._axis_errors(obs, xy_gains, xy_feedforward)

    def _axis_errors(self, obs, xy_gains, xy_feedforward):
        g, dt = self.params.gravity, self.dt
        pos, vel = obs["position"], obs["velocity"]
        euler, rates = obs["euler"], obs["euler_rates"]
        ref_pos, ref_vel = obs["reference_position"], obs["reference_velocity"]
        gains = self._outer_gains(xy_gains)
        new = ~self._started
        if new.any():  # LP starts at the measured state (one rate step back)
            start = cascade.prefilter_start(pos[new], euler[new], ref_vel[new], dt)
            self._lp[new] = np.stack(start, axis=1)
            self._started[new] = True
        e_w = np.empty((self.num_envs, 2))
        e_w[:, 0] = self._weighted(0, ref_pos[:, 0], pos[:, 0], ref_vel[:, 0])
        e_w[:, 1] = self._weighted(1, ref_pos[:, 1], pos[:, 1], ref_vel[:, 1])
        e_d = ref_vel[:, :2] - vel[:, :2]
        acc = cascade.loop_output(
            gains[..., 0], gains[..., 1], gains[..., 2], e_w, self._xy_integral, e_d
        )
        if xy_feedforward is not None:
            acc = acc + xy_feedforward
        self.last_outer = (np.stack([e_w, self._xy_integral, e_d], axis=2), acc)
        """The x/y loops' last step: errors (E, 2, 3) (e_p, e_i, e_d of x and y, m, m s,
        m/s) and the world-frame accelerations asked for (E, 2), m/s^2, feed-forward
        included, before the tilt limit (`CascadePID.last_outer` over E)."""
        psi = euler[:, 2]
        c, s, a_fwd, a_left = cascade.yaw_frame(acc[:, 0], acc[:, 1], psi, ARRAY)
        theta_d, phi_d, fwd, left = tilt_setpoints(
            a_fwd, a_left, g, self.design.max_tilt, self.design.tilt_limit, ops=ARRAY
        )
        applied = np.stack([c * fwd - s * left, s * fwd + c * left], axis=1)
        ki = gains[..., 1]
        stepped = cascade.back_calculation(
            self._xy_integral, e_w, applied, acc, ki, self._xy_tt, dt, self._xy_limit, ARRAY
        )
        self._xy_integral = np.where(ki > 0, stepped, self._xy_integral)  # Ki = 0: frozen
        psi_d = obs["reference_yaw"][:, 0]

        references = np.stack([phi_d, theta_d, psi_d, ref_pos[:, 2]], axis=1)
        measurements = np.stack([euler[:, 0], euler[:, 1], psi, pos[:, 2]], axis=1)
        errors = np.empty((self.num_envs, 4, 3))
        errors[:, 0, 0] = self._weighted(2, phi_d, euler[:, 0])
        errors[:, 1, 0] = self._weighted(3, theta_d, euler[:, 1])
        errors[:, 2, 0] = cascade.yaw_error(psi_d, psi)
        errors[:, 3, 0] = self._weighted(4, ref_pos[:, 2], pos[:, 2], ref_vel[:, 2])
        errors[:, :, 1] = self._axis_integral
        errors[:, :3, 2] = -rates
        errors[:, 3, 2] = ref_vel[:, 2] - vel[:, 2]
        return references, measurements, errors

    def _outer_gains(self, xy_gains: np.ndarray | None) -> np.ndarray:
        """(E, 2, 3) gains of x and y; a Ki change rescales that loop's integral."""
        if xy_gains is None:
            gains = np.broadcast_to(self.static_xy_gains, (self.num_envs, 2, 3))
        else:
            gains = np.asarray(xy_gains, dtype=float)
            if gains.shape != (self.num_envs, 2, 3):
                raise ConfigError(f"xy_gains must have shape (E, 2, 3), got {gains.shape}")
        ki = gains[..., 1]
        last = np.where(self._has_last_xy[:, None], self._last_xy_ki, ki)  # none: no change
        if (last != ki).any():
            self._xy_integral = cascade.rescaled_xy_integral(
                self._xy_integral, last, ki, self._xy_limit, ARRAY
            )
        self._last_xy_ki = ki.copy()
        self._has_last_xy[:] = True
        return gains

    def max_total_thrust(self, tau_x: np.ndarray, tau_y: np.ndarray) -> np.ndarray:
        """`Mixer.max_total_thrust` over E (tau_x, tau_y N m, shape=(E,)), N."""
        return self._thrust_cap.max_total_thrust(tau_x, tau_y)

    def commands_to_inputs(self, commands: np.ndarray, obs: Mapping[str, np.ndarray]):
        """Per-axis accelerations (E, 4) -> wrenches (E, 4) (`cascade.Allocation.wrench`)."""
        return self._allocation.wrench(commands, obs["euler"])

    def applied_accelerations(self, thrusts: np.ndarray, obs: Mapping[str, np.ndarray]):
        """Thrusts (E, n) -> per-axis accelerations delivered on the nominal model (E, 4)
        (`cascade.Allocation.applied`)."""
        return self._allocation.applied(self.mixer.inputs(thrusts), obs["euler"])

    def act(
        self, obs: Mapping[str, np.ndarray], gains: np.ndarray | None = None, active=None
    ) -> BatchControlOutput:
        """One control step of every vehicle. gains: (E, 4, 3) of the inner loops, or
        (E, 6, 3) with x and y after them; default static. active: accepted for the
        batched-controller interface (`mjpid.eval.rollout.run_batch`); every row acts
        (row by row, so an ended row's numbers reach no other)."""
        xy = None
        if gains is None:
            k = np.broadcast_to(self.static_gains, (self.num_envs, 4, 3))
        else:
            k = np.asarray(gains, dtype=float)
            if k.shape[1] == 6:
                k, xy = k[:, :4], k[:, 4:]
        references, measurements, errors = self.axis_errors(obs, xy)
        return self.apply_gains(obs, k, references, measurements, errors)

    def apply_gains(
        self,
        obs: Mapping[str, np.ndarray],
        gains: np.ndarray,
        references: np.ndarray,
        measurements: np.ndarray,
        errors: np.ndarray,
        feedforward: np.ndarray | None = None,
        *,
        rows=None,
    ) -> BatchControlOutput:
        """The inner loops for gains (E, 4, 3), through the mixer (`CascadePID.apply_gains`;
        errors[:, :, 1] is rescaled in place on a Ki change). rows: as `axis_errors`."""
        with self._rows(rows):
            return self._apply_gains(obs, gains, references, measurements, errors, feedforward)

    def _apply_gains(self, obs, gains, references, measurements, errors, feedforward):
        ki = gains[..., 1]
        last = np.where(self._has_last[:, None], self._last_ki, ki)  # none: no change
        if (last != ki).any():
            rescaled = cascade.rescaled_inner_integral(errors[:, :, 1], last, ki, self._axis_limits)
            errors[:, :, 1] = rescaled
            self._axis_integral = rescaled.copy()
        self._last_ki = ki.copy()
        self._has_last[:] = True
        commands = cascade.inner_commands(gains, errors)
        if feedforward is not None:
            commands = commands + feedforward
        inputs = self.commands_to_inputs(commands, obs)
        mixed = self.mixer.mix(inputs)
        thrusts = mixed.thrusts
        applied = self.applied_accelerations(thrusts, obs)
        self._axis_integral = cascade.back_calculation(
            self._axis_integral,
            errors[:, :, 0],
            applied,
            commands,
            ki,
            self._axis_tt,
            self.dt,
            self._axis_limits,
            ARRAY,
        )
        return BatchControlOutput(
            thrusts=thrusts,
            inputs=inputs,
            saturated=mixed.saturated,
            references=references,
            measurements=measurements,
            errors=errors,
            commands=commands,
            gains=gains,
            feedforward=feedforward,
        )


class RowObservations(Mapping):
    """One environment's observation seen as a batch of one: obs[key] is shape=(1, k);
    `rows` holds the observation itself, which `CascadeList` hands its controller as is."""

    def __init__(self, observation: Mapping[str, np.ndarray]):
        self.rows = (observation,)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.rows[0][key][None]

    def __iter__(self):
        return iter(self.rows[0])

    def __len__(self) -> int:
        return len(self.rows[0])


class CascadeList:
    """E scalar `CascadePID`s behind `BatchedCascadePID`'s interface (rows, (E, ...)
    arrays): at one vehicle numpy's per-call cost makes the scalar controller the faster
    one, and the band form (`pid_band`) is only scalar. Same numbers as the scalar
    controller flown alone, bit for bit."""

    name = "pid"

    def __init__(
        self,
        params: QuadrotorParams,
        num_envs: int,
        design: CascadeDesign | None = None,
        dt: float = 0.01,
    ):
        self.cascades = [CascadePID(params, design, dt) for _ in range(num_envs)]
        first = self.cascades[0]
        self.params, self.num_envs, self.design, self.dt = params, num_envs, first.design, dt
        self.static_gains = first.static_gains
        self.static_xy_gains = first.static_xy_gains
        self.last_outer: tuple[np.ndarray, np.ndarray] | None = None
        self._obs = self._singles = None

    def reset(self, indices=None) -> None:
        self._obs = self._singles = None
        for i in range(self.num_envs) if indices is None else indices:
            self.cascades[int(i)].reset()

    def _each(self, obs: Mapping[str, np.ndarray], rows):
        """(j, controller, row j's observation) of each row. obs may carry `rows`, the
        single observations it was made of (`RowObservations`)."""
        idx = range(self.num_envs) if rows is None else rows
        singles = getattr(obs, "rows", None)
        if singles is None:
            if obs is not self._obs:  # made once per step, for both halves of the step
                self._obs = obs
                self._singles = [
                    {key: value[j] for key, value in obs.items()} for j in range(len(idx))
                ]
            singles = self._singles
        return [(j, self.cascades[int(i)], singles[j]) for j, i in enumerate(idx)]

    def axis_errors(self, obs, xy_gains=None, xy_feedforward=None, *, rows=None):
        """`BatchedCascadePID.axis_errors`, one scalar controller per row."""
        parts, outer = [], []
        for j, controller, row in self._each(obs, rows):
            parts.append(
                controller.axis_errors(
                    row,
                    None if xy_gains is None else xy_gains[j],
                    None if xy_feedforward is None else xy_feedforward[j],
                )
            )
            outer.append(controller.last_outer)
        if len(parts) == 1:
            (refs, meas, errors), ((outer_errors, acc),) = parts[0], outer
            self.last_outer = (outer_errors[None], acc[None])
            return refs[None], meas[None], errors[None]
        self.last_outer = tuple(np.stack(v) for v in zip(*outer, strict=True))
        refs, meas, errors = (np.stack(v) for v in zip(*parts, strict=True))
        return refs, meas, errors

    def apply_gains(
        self, obs, gains, references, measurements, errors, feedforward=None, *, rows=None
    ) -> BatchControlOutput:
        """`BatchedCascadePID.apply_gains`, one scalar controller per row (errors[j] is
        rescaled in place, as the scalar controller does)."""
        outs = tuple(
            controller.apply_gains(
                row,
                gains[j],
                references[j],
                measurements[j],
                errors[j],
                None if feedforward is None else feedforward[j],
            )
            for j, controller, row in self._each(obs, rows)
        )
        if len(outs) == 1:
            (o,) = outs
            stacked = [v[None] for v in (o.thrusts, o.inputs, o.commands)]
            saturated = np.array([o.saturated])
        else:
            stacked = [
                np.stack([getattr(o, k) for o in outs]) for k in ("thrusts", "inputs", "commands")
            ]
            saturated = np.array([o.saturated for o in outs])
        return BatchControlOutput(
            thrusts=stacked[0],
            inputs=stacked[1],
            saturated=saturated,
            references=references,
            measurements=measurements,
            errors=errors,
            commands=stacked[2],
            gains=gains,
            feedforward=feedforward,
            outputs=outs,
        )


class ControllerRows:
    """E scalar controllers (any `Controller`: built by one factory, one per environment)
    acting on the rows of a batched observation: the numbers each gives alone, bit for
    bit, for controllers no batched form exists of (pid_dob, se3, indi, ...), so that a
    batch of them still steps its plant and task together."""

    def __init__(self, controllers):
        self.controllers = list(controllers)
        self.num_envs = len(self.controllers)
        self.name = self.controllers[0].name
        self._last: list[ControlOutput | None] = [None] * self.num_envs

    def reset(self, indices=None) -> None:
        for i in range(self.num_envs) if indices is None else indices:
            self.controllers[int(i)].reset()
            self._last[int(i)] = None

    def act(self, obs: Mapping[str, np.ndarray], active=None) -> BatchControlOutput:
        """Each active row's controller acts on its row of `obs` (an inactive row repeats
        its last output: an environment that has ended asks its controller nothing)."""
        live = np.ones(self.num_envs, bool) if active is None else np.asarray(active, bool)
        for i, ctrl in enumerate(self.controllers):
            if live[i] or self._last[i] is None:
                self._last[i] = ctrl.act({key: value[i] for key, value in obs.items()})
        outs = tuple(self._last)
        ff = [o.feedforward for o in outs]
        return BatchControlOutput(
            thrusts=np.stack([o.thrusts for o in outs]),
            inputs=np.stack([o.inputs for o in outs]),
            saturated=np.array([o.saturated for o in outs]),
            references=np.stack([o.references for o in outs]),
            measurements=np.stack([o.measurements for o in outs]),
            errors=np.stack([o.errors for o in outs]),
            commands=np.stack([o.commands for o in outs]),
            gains=np.stack([o.gains for o in outs]),
            feedforward=None
            if all(f is None for f in ff)
            else np.stack([np.zeros(4) if f is None else f for f in ff]),
            outputs=outs,
        )


def batched_cascade(
    params: QuadrotorParams, num_envs: int, design: CascadeDesign | None = None, dt: float = 0.01
):
    """The cascade PID over E vehicles: `BatchedCascadePID` for the 2-DOF design at E > 1,
    else `CascadeList` (E = 1, or the band design)."""
    design = design or CascadeDesign.load()
    if num_envs > 1 and design.integral_mode == "back_calculation":
        return BatchedCascadePID(params, num_envs, design, dt)
    return CascadeList(params, num_envs, design, dt)
