"""The task's collision test between two sampling instants: :class:`SweptCollisions`.

A robot counts as collided at a step when its clearance to a robot or an obstacle is
negative at the step's end (SPEC section 3), or when a pair clear at both of the step's ends
comes below zero in between, along the exact arcs of eq. (8) (:mod:`swarm_env.swept`). A pair
already in collision at the start was counted at the step before; only its end counts here.
"""

from __future__ import annotations

import numpy as np

from swarm_env.dynamics import motion_increments
from swarm_env.scenario import Scenario
from swarm_env.swept import Paths, StepMotion, deviation_bounds, dips_below

_ZERO = np.array(0.0)


class SweptCollisions:
    """Adds the collisions between sampling instants to a step's sampled ones, for a batch of episodes.

    A pair whose clearance at the end of a step is at least its relative chord plus both arcs'
    deviation from their chords cannot have come below zero within the step (the bound of
    :mod:`swarm_env.swept`); without noise a chord is at most the longest motion's, so that
    threshold is a constant, with noise it is twice the step's longest move. Almost every step
    ends there, at the cost of one comparison and one count; the few pairs below it get the
    bound and, where the bound is negative, the exact decision.

    Args:
        scenario: the task (robot, motions, obstacles, ``dt``, disturbance).
        reach: ``(N, N + K)`` first subtrahend of each clearance (``2 R_rob``, ``R_obs``; ``-inf`` on the diagonal).
        margin: ``(N + K,)`` second subtrahend (``0`` for a robot, ``R_rob`` for an obstacle).
    """

    def __init__(self, scenario: Scenario, reach: np.ndarray, margin: np.ndarray) -> None:
        robot = scenario.robot
        self.n = scenario.n_robots
        self.dt = scenario.dt
        self.reach, self.margin = reach, margin
        k = scenario.n_obstacles
        # Obstacles as paths that stand still; a dummy row keeps the gather valid when K = 0.
        self.obstacle_poses = np.zeros((max(k, 1), 3))
        self.obstacle_poses[:k, :2] = scenario.obstacle_centers
        increments = motion_increments(robot.v, robot.omega, scenario.dt)
        self.deviation = float(np.max(deviation_bounds(robot.v, robot.omega, scenario.dt)[1], initial=0.0))
        chord = float(np.max(np.hypot(increments.along, increments.across), initial=0.0))
        self.noisy = scenario.disturbance.active
        self.threshold = np.array(2.0 * (chord + self.deviation))  # 0-d: compared at every step

    def threshold_of(self, poses: np.ndarray, step: StepMotion) -> np.ndarray:
        """The end clearance from which no pair can have come below zero within ``step`` (0-d)."""
        if not self.noisy:
            return self.threshold
        # (coordinate views: contiguous in the simulator's layout)
        moved = np.hypot(poses[..., 0] - step.start[..., 0], poses[..., 1] - step.start[..., 1])
        return 2.0 * (moved.max() + self.deviation)

    def far(self, poses: np.ndarray, step: StepMotion, clearance: np.ndarray) -> bool:
        """Whether every pair ends farther apart than ``step`` could close: then no collision at all, sampled or swept.

        The usual case, settled by one comparison and one count (which also stand for the
        sampled test: every clearance is then positive).
        """
        return not np.count_nonzero(clearance < self.threshold_of(poses, step))

    def __call__(self, poses: np.ndarray, step: StepMotion, clearance: np.ndarray, collided: np.ndarray) -> np.ndarray:
        """``collided`` ``(B, N)`` with the pairs that came below zero within the step while clear at both of its ends.

        Args:
            poses: ``(B, N, 3)`` at the end of the step.
            step: its start poses ``(B, N, 3)`` and motions ``(B, N)``.
            clearance: ``(B, N, N + K)`` the sampled clearances at the end (robots, then obstacles).
            collided: ``(B, N)`` the sampled collisions at the end (returned unchanged, or a new array).
        """
        start = step.start
        near = clearance < self.threshold_of(poses, step)
        count = np.count_nonzero(near)
        # No pair close enough to have dipped, or only pairs in collision at the end.
        if not count or count == np.count_nonzero(clearance < _ZERO):
            return collided
        n = self.n
        b, i, e = np.nonzero(near & (clearance >= _ZERO))
        once = e > i  # each robot pair once (an obstacle's column is past every robot's)
        b, i, e = b[once], i[once], e[once]
        robot = e < n
        j, k = np.where(robot, e, 0), np.where(robot, 0, e - n)
        own_start = start[b, i]
        other_start = np.where(robot[:, None], start[b, j], self.obstacle_poses[k])
        # The start clearance in the arithmetic of swarm_env.geometry.DiscClearances.
        dx, dy = own_start[:, 0] - other_start[:, 0], own_start[:, 1] - other_start[:, 1]
        reach, margin = self.reach[i, e], self.margin[e]
        before = np.sqrt(dx * dx + dy * dy) - reach - margin
        clear = before >= 0.0
        if not clear.any():
            return collided
        b, i, e, j, k, robot = b[clear], i[clear], e[clear], j[clear], k[clear], robot[clear]
        own = Paths(own_start[clear], poses[b, i, :2], step.v[b, i], step.omega[b, i])
        other = Paths(
            other_start[clear],
            np.where(robot[:, None], poses[b, j, :2], self.obstacle_poses[k, :2]),
            np.where(robot, step.v[b, j], 0.0),
            np.where(robot, step.omega[b, j], 0.0),
        )
        ends = np.minimum(before[clear], clearance[b, i, e])
        hit = dips_below(own, other, reach[clear] + margin[clear], self.dt, ends)
        if hit.any():
            collided = collided.copy()
            collided[b[hit], i[hit]] = True
            collided[b[hit & robot], j[hit & robot]] = True
        return collided
