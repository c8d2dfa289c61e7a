"""Finite bounds of the observation and of the global state, and their ``Box`` spaces.

Every robot stays in a box that follows from the scenario (its arena, its starts, goals and
obstacles) and from how far one step can move a robot, disturbance included
(:func:`step_reach`); every entry of an observation relates points of that box.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from swarm_env.scenario import Scenario
from swarm_env.task.fields import STATE_FIELDS
from swarm_env.task.settings import TaskSettings


def step_reach(scenario: Scenario) -> float:
    """Largest distance (m) a robot's centre can move in one step, disturbance included.

    A step of eq. (8) is a chord of the motion's arc, at most ``|v| T`` long. The disturbance
    adds its kind's bound ``D`` (multiplicative: ``magnitude |v| T``; additive: ``magnitude T``)
    times its distribution's :attr:`~swarm_env.noise.NoiseDistribution.reach`: 1 for the
    bounded one; a gaussian one is taken at :data:`~swarm_env.noise.GAUSSIAN_SIGMAS`
    standard deviations, ``GAUSSIAN_SIGMAS / 3`` times its 3-sigma bound.
    """
    robot, disturbance = scenario.robot, scenario.disturbance
    nominal = np.abs(robot.v) * scenario.dt
    extra = disturbance.displacement_bound(robot.v, scenario.dt) if disturbance.active else np.zeros_like(nominal)
    return float(np.max(nominal + extra * disturbance.noise.reach))


@dataclass(frozen=True)
class ObservationBounds:
    """The box every robot stays in during an episode, and the ranges derived from it.

    Robots start inside the scenario's arena (grown to hold every start, goal and obstacle
    centre) and move at most :func:`step_reach` per step, so within ``max_steps`` steps they
    stay in the arena grown by the margin ``max_steps * step_reach`` (plus 1 mm and 0.1 %
    for float32 rounding). Every position and offset an observation holds relates two
    points of that box, so ``L`` is its diagonal.

    Attributes:
        x_lo, x_hi, y_lo, y_hi: the grown box (m).
        robot_radius: ``R``.
        max_obstacle_radius: largest ``R_obs`` (0 without obstacles).
    """

    x_lo: float
    x_hi: float
    y_lo: float
    y_hi: float
    robot_radius: float
    max_obstacle_radius: float

    @classmethod
    def of(cls, scenario: Scenario) -> ObservationBounds:
        """The bounds of ``scenario`` over episodes of ``scenario.max_steps`` steps."""
        points = np.concatenate([scenario.starts[:, :2], scenario.goals, scenario.obstacle_centers.reshape(-1, 2)])
        arena = np.array(scenario.arena, dtype=np.float64)
        lo = np.minimum(points.min(axis=0), arena[[0, 2]])
        hi = np.maximum(points.max(axis=0), arena[[1, 3]])
        margin = scenario.max_steps * step_reach(scenario)
        grow = margin + 1e-3 + 1e-3 * float(np.max(hi - lo) + 2 * margin)
        radius = float(np.max(scenario.obstacle_radii)) if scenario.n_obstacles else 0.0
        return cls(lo[0] - grow, hi[0] + grow, lo[1] - grow, hi[1] + grow, scenario.robot.radius, radius)

    @property
    def diagonal(self) -> float:
        """``L``: the largest distance between two points of the box (m)."""
        return math.hypot(self.x_hi - self.x_lo, self.y_hi - self.y_lo)

    def range(self, kind: str) -> tuple[float, float]:
        """``(low, high)`` of a :class:`Field` bound kind."""
        big, r = self.diagonal, self.robot_radius
        ranges = {
            "unit": (-1.0, 1.0),
            "offset": (-big, big),
            "distance": (0.0, big),
            "robot_clearance": (-2.0 * r, big),
            "obstacle_clearance": (-self.max_obstacle_radius - r, big),
            "flag": (0.0, 1.0),
            "x": (self.x_lo, self.x_hi),
            "y": (self.y_lo, self.y_hi),
        }
        return ranges[kind]

    def box(self, kinds: list[str], shape: tuple[int, ...]) -> spaces.Box:
        """A float32 ``Box`` of ``shape`` whose last axis holds entries of the given kinds."""
        low, high = np.array([self.range(k) for k in kinds], dtype=np.float32).T
        return spaces.Box(np.broadcast_to(low, shape), np.broadcast_to(high, shape), shape, np.float32)


def observation_space(scenario: Scenario, settings: TaskSettings, shape: tuple[int, ...] = ()) -> spaces.Box:
    """The observation ``Box`` of ``shape + (obs_dim,)``, finite bounds from :class:`ObservationBounds`."""
    kinds = [f.bound for f, _ in settings.layout()]
    return ObservationBounds.of(scenario).box(kinds, shape + (settings.obs_dim,))


def state_space(scenario: Scenario) -> spaces.Box:
    """The global state ``Box`` ``(6 N,)`` (layout :data:`STATE_FIELDS`, robot-major)."""
    kinds = [f.bound for f in STATE_FIELDS] * scenario.n_robots
    return ObservationBounds.of(scenario).box(kinds, (len(kinds),))
