"""A scenario at work in one episode: `PlantRuntime` applies the plant effects inside each
physics step (mass properties, rotor thrusts through lag, faults and sag, wind drag), and
`SensorRuntime` corrupts what the controller observes."""

from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np

from mjpid.sim.state import euler_rates_from_body_rates
from mjpid.sim.vehicle import QuadrotorParams
from mjpid.tasks.scenarios.dryden import DrydenGust
from mjpid.tasks.scenarios.effects import (
    BatterySag,
    InertiaScale,
    MotorLag,
    Payload,
    RotorFault,
    Scenario,
    SensorNoise,
    Wind,
)


# Mass properties
@dataclasses.dataclass(frozen=True, eq=False)
class MassProperties:
    """The vehicle body's mass properties: mass kg, principal moments kg m^2, centre of
    mass (body frame, m) and principal axes (quaternion w, x, y, z, body frame)."""

    mass: float
    inertia: np.ndarray
    com: np.ndarray
    axes: np.ndarray

    def key(self) -> tuple:
        return (self.mass, *self.inertia.tolist(), *self.com.tolist(), *self.axes.tolist())


def mass_properties(
    params: QuadrotorParams, payloads: list[Payload], inertia_scale: float
) -> MassProperties:
    """Combined mass properties of the (inertia-scaled) vehicle and its payloads.

    Inertia about the combined centre of mass c by the parallel-axis theorem:
    J = sum_k [J_k + m_k (|r_k|^2 I - r_k r_k^T)], r_k = c_k - c; then its principal axes.
    """
    m0 = params.mass
    # The vehicle's own inertia tensor at its own centre of mass (body frame; the
    # reference vehicle's: diagonal, at the origin).
    j0 = np.asarray(params.inertia_tensor, float) * inertia_scale
    parts = [(m0, j0, np.asarray(params.com, float))]
    for p in payloads:
        frac = p.mass_fraction if p.inertia_fraction is None else p.inertia_fraction
        parts.append(
            (
                p.mass_fraction * m0,
                np.diag(np.asarray(params.inertia, float) * frac),
                np.asarray(p.com_offset, float),
            )
        )
    mass = sum(m for m, _, _ in parts)
    com = sum(m * c for m, _, c in parts) / mass
    tensor = np.zeros((3, 3))
    for m, j, c in parts:
        r = c - com
        tensor += j + m * (r @ r * np.eye(3) - np.outer(r, r))
    if np.allclose(tensor, np.diag(np.diag(tensor)), rtol=0, atol=1e-15 * np.trace(tensor)):
        moments, axes = np.diag(tensor).copy(), np.array([1.0, 0.0, 0.0, 0.0])
    else:
        import mujoco

        moments, vectors = np.linalg.eigh(tensor)
        if np.linalg.det(vectors) < 0:
            vectors[:, 0] = -vectors[:, 0]
        axes = np.empty(4)
        mujoco.mju_mat2Quat(axes, vectors.reshape(-1))
    return MassProperties(float(mass), moments, com, axes)


# Runtimes
class PlantRuntime:
    """The plant effects of one episode, stepped by the physics once per physics step.

    The physics calls `start(physics)` after its reset, then before every physics step
    `inputs(physics, command)` -> (rotor thrusts N (4,), world force N (3,) or None).
    """

    def __init__(self, scenario: Scenario, params: QuadrotorParams, rng: np.random.Generator):
        self.scenario = scenario
        self.params = params
        self.payloads = scenario.of_type(Payload)
        self.faults = scenario.of_type(RotorFault)
        self.inertia_scale = math.prod(e.factor for e in scenario.of_type(InertiaScale))
        lags = scenario.of_type(MotorLag)
        self.lag = lags[-1].time_constant if lags else None
        sags = scenario.of_type(BatterySag)
        self.sag = sags[-1] if sags else None
        winds = scenario.of_type(Wind)
        self.wind = winds[-1] if winds else None
        h = params.timestep
        self._lag_gain = 1.0 - math.exp(-h / self.lag) if self.lag else 1.0
        self.gust = None
        if self.wind is not None and self.wind.turbulent:
            sigma, length = self.wind.scales()
            mean = np.asarray(self.wind.mean, float)
            speed = math.hypot(mean[0], mean[1])
            self._gust_axes = np.array(
                [
                    [mean[0] / speed, mean[1] / speed, 0.0],
                    [-mean[1] / speed, mean[0] / speed, 0.0],
                    [0.0, 0.0, 1.0],
                ]
            )  # rows: u, v, w directions in the world frame
            self.gust = DrydenGust(sigma, length, speed, h, rng)
        # Mass-property and fault changes, in time order.
        self.change_times = sorted({e.at for e in self.payloads + self.faults if e.at > 0})
        self.reset()

    @property
    def per_step(self) -> bool:
        """Whether anything changes within a control period (lag, sag, wind)."""
        return self.lag is not None or self.sag is not None or self.wind is not None

    def reset(self) -> None:
        self._thrust: np.ndarray | None = None
        self._next_change = 0
        self.mass = self._mass_at(0.0)
        self.efficiency = self._efficiency_at(0.0)
        if self.gust is not None:
            self.gust.reset()

    def _mass_at(self, t: float) -> MassProperties:
        active = [p for p in self.payloads if (p.at <= t) != p.drop]
        return mass_properties(self.params, active, self.inertia_scale)

    def _efficiency_at(self, t: float) -> np.ndarray:
        eff = np.ones(self.params.n_rotors)
        for f in self.faults:
            if f.at <= t:
                for r in f.rotors:
                    eff[r - 1] = min(eff[r - 1], f.efficiency)
        return eff

    def start(self, physics) -> None:
        self.reset()
        physics.set_mass_properties(self.mass)

    def static_until(self, t: float, t_end: float) -> bool:
        """Whether nothing changes in [t, t_end): the step may run as one block."""
        if self.per_step:
            return False
        n = self._next_change
        return n >= len(self.change_times) or self.change_times[n] >= t_end - 1e-9

    def inputs(self, physics, command: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        t = physics.time()
        while (
            self._next_change < len(self.change_times)
            and self.change_times[self._next_change] <= t + 1e-9
        ):
            t_change = self.change_times[self._next_change]
            self._next_change += 1
            mass = self._mass_at(t_change)
            if mass.key() != self.mass.key():
                self.mass = mass
                physics.set_mass_properties(mass)
            self.efficiency = self._efficiency_at(t_change)
        p = self.params
        f = np.clip(command, p.thrust_min, p.thrust_max)
        if self.lag is not None:
            if self._thrust is None:
                self._thrust = f.copy()
            else:
                self._thrust += self._lag_gain * (f - self._thrust)
            f = self._thrust
        scale = self.efficiency
        if self.sag is not None:
            scale = scale * max(1.0 - self.sag.rate * t, self.sag.floor)
        thrusts = f * scale
        force = None
        if self.wind is not None:
            wind = np.asarray(self.wind.mean, float)
            if any(self.wind.oscillation):
                w = self.wind.oscillation_frequency
                wind = wind + np.asarray(self.wind.oscillation, float) * math.sin(w * t)
            if self.gust is not None:
                wind = wind + self.gust.step() @ self._gust_axes
            rel = physics.vehicle_velocity() - wind
            force = -self.wind.drag_coefficient * math.sqrt(rel @ rel) * rel
        return thrusts, force


class SensorRuntime:
    """Corrupts the measured state for one episode (bias, noise, latency in control steps)."""

    def __init__(self, sensor: SensorNoise, rng: np.random.Generator):
        self.sensor = sensor
        self.rng = rng
        self.history: collections.deque = collections.deque(maxlen=sensor.latency_steps + 1)

    def measure(self, position, velocity, euler, body_rates):
        """Measured (position, velocity, euler, euler_rates, body_rates) for the true state."""
        s, rng = self.sensor, self.rng
        pos = position + np.asarray(s.position_bias) + s.position_std * rng.standard_normal(3)
        vel = velocity + s.velocity_std * rng.standard_normal(3)
        eul = euler + np.asarray(s.attitude_bias) + s.attitude_std * rng.standard_normal(3)
        rates = body_rates + s.rate_std * rng.standard_normal(3)
        sample = (pos, vel, eul, euler_rates_from_body_rates(eul, rates), rates)
        if not self.history:
            self.history.extend([sample] * (s.latency_steps + 1))
        else:
            self.history.append(sample)
        return self.history[0]
