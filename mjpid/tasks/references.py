"""Reference trajectories: position, velocity and yaw as functions of time.

All positions in the world frame, m; velocities m/s; yaw rad; time s from the episode
start. `velocity` is the analytic derivative where the path is smooth and zero at
waypoint jumps (a step has no finite rate), so derivative terms never kick.
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class Reference:
    """Base class: a reference the vehicle should follow."""

    def position(self, t: float) -> np.ndarray:
        """Reference position at time t, m, shape=(3,)."""
        raise NotImplementedError

    def velocity(self, t: float) -> np.ndarray:
        """Reference velocity at time t, m/s, shape=(3,)."""
        return np.zeros(3)

    def yaw(self, t: float) -> float:
        """Reference yaw at time t, rad."""
        return 0.0

    def steps(self, horizon: float) -> list[tuple[float, np.ndarray, np.ndarray]]:
        """Waypoint jumps in [0, horizon): (time s, position before, position after)."""
        return []


@dataclasses.dataclass(frozen=True)
class Hold(Reference):
    """A fixed point."""

    point: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def position(self, t: float) -> np.ndarray:
        return np.array(self.point, dtype=float)


@dataclasses.dataclass(frozen=True)
class Step(Reference):
    """Hold `start` until `at` seconds, then `end`."""

    start: tuple[float, float, float] = (0.0, 0.0, 1.0)
    end: tuple[float, float, float] = (1.0, 1.0, 1.5)
    at: float = 1.0

    def position(self, t: float) -> np.ndarray:
        return np.array(self.end if t >= self.at else self.start, dtype=float)

    def steps(self, horizon):
        if self.at < horizon:
            return [(self.at, np.array(self.start, float), np.array(self.end, float))]
        return []


@dataclasses.dataclass(frozen=True)
class SquareWaypoints(Reference):
    """The paper's square: corners held in turn, each for a quarter period.

    Corners (x, y) = (0, 0), (side, 0), (side, side), (0, side) at `height`; the corner
    changes every period / 4 seconds.
    """

    side: float = 2.0
    height: float = 1.0
    period: float = 50.0

    def corner(self, k: int) -> np.ndarray:
        x, y = ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0))[k % 4]
        return np.array([self.side * x, self.side * y, self.height])

    def position(self, t: float) -> np.ndarray:
        return self.corner(int(np.floor(4.0 * t / self.period)))

    def steps(self, horizon):
        quarter = self.period / 4.0
        n = int(np.ceil(horizon / quarter))
        return [
            (k * quarter, self.corner(k - 1), self.corner(k))
            for k in range(1, n)
            if k * quarter < horizon
        ]


@dataclasses.dataclass(frozen=True)
class SquareConstantSpeed(SquareWaypoints):
    """The same square flown along its edges at constant speed (4 side / period m/s)."""

    def position(self, t: float) -> np.ndarray:
        s = 4.0 * t / self.period
        k = int(np.floor(s))
        a = s - k
        return (1.0 - a) * self.corner(k) + a * self.corner(k + 1)

    def velocity(self, t: float) -> np.ndarray:
        k = int(np.floor(4.0 * t / self.period))
        return (self.corner(k + 1) - self.corner(k)) * (4.0 / self.period)

    def steps(self, horizon):
        return []


@dataclasses.dataclass(frozen=True)
class Circle(Reference):
    """A horizontal circle of `radius` about (cx, cy) at `height`, counter-clockwise."""

    radius: float = 1.0
    center: tuple[float, float] = (0.0, 0.0)
    height: float = 1.0
    period: float = 20.0

    @property
    def omega(self) -> float:
        return 2.0 * np.pi / self.period

    def position(self, t: float) -> np.ndarray:
        a = self.omega * t
        return np.array(
            [
                self.center[0] + self.radius * np.cos(a),
                self.center[1] + self.radius * np.sin(a),
                self.height_at(t),
            ]
        )

    def height_at(self, t: float) -> float:
        return self.height

    def velocity(self, t: float) -> np.ndarray:
        a, w = self.omega * t, self.omega
        return np.array(
            [-self.radius * w * np.sin(a), self.radius * w * np.cos(a), self.climb_rate]
        )

    @property
    def climb_rate(self) -> float:
        return 0.0


@dataclasses.dataclass(frozen=True)
class Helix(Circle):
    """The circle climbing at `climb` m/s from `height`."""

    height: float = 0.5
    climb: float = 0.05

    def height_at(self, t: float) -> float:
        return self.height + self.climb * t

    @property
    def climb_rate(self) -> float:
        return self.climb


@dataclasses.dataclass(frozen=True)
class FigureEight(Reference):
    """A horizontal figure eight (lemniscate of Gerono) about (cx, cy) at `height`:
    x = cx + a sin(w t), y = cy + (b / 2) sin(2 w t), w = 2 pi / period; a smooth
    reference whose RMSE is not dominated by jumps (peak speed sqrt(a^2 + b^2) w)."""

    a: float = 1.5
    b: float = 1.5
    center: tuple[float, float] = (0.0, 0.0)
    height: float = 1.0
    period: float = 20.0

    @property
    def omega(self) -> float:
        return 2.0 * np.pi / self.period

    def position(self, t: float) -> np.ndarray:
        w = self.omega
        return np.array(
            [
                self.center[0] + self.a * np.sin(w * t),
                self.center[1] + 0.5 * self.b * np.sin(2.0 * w * t),
                self.height,
            ]
        )

    def velocity(self, t: float) -> np.ndarray:
        w = self.omega
        return np.array([self.a * w * np.cos(w * t), self.b * w * np.cos(2.0 * w * t), 0.0])
