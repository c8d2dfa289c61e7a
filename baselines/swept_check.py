"""The distributed MPC's last check along the exact arcs of eq. (8) between two sampling instants: :class:`ArcCheck`.

The MPCs constrain sampled positions only, and an arc clear of a neighbour's octagon at both
instants can still bulge into its disc in between, along a face (by up to the arc's deviation
from its chord, 0.12 mm per robot at the seed's numbers;
``tests/test_continuous_time.py::test_an_arc_along_an_octagon_face_enters_the_disc_at_the_seeds_numbers``).
So after the instant checks, every pair clear at the start of the step whose clearance comes
below zero within it gets a robot spun: the robot, against an obstacle; the one that moves,
against a spinning robot; of two moving robots, the later in the priority order. Below zero at
the end is a sampled test (spinning a robot can put a neighbour's next position on it); in
between, the env's own test (:func:`swarm_env.swept.dips_below`).

**Why it ends, and safely.** A spinning robot does not move (``v = 0``: its path is a point),
so a pair of spinning robots keeps its start clearance throughout the step, and a spinning robot
keeps its start clearance to every obstacle. Each round spins at least one more robot or finds
nothing, and no robot is set moving again: after at most ``N`` rounds no pair clear at the start
comes below zero; at worst every robot spins. A pair in contact at the start is not tested (the
step before counted it).

**Cost.** A robot's arc stays within its chord plus its deviation of its start, so a pair whose
start clearance is at least the two robots' sums cannot come below zero and is settled by one
comparison; the few pairs left go to ``dips_below``, which settles almost all of them by the
chord bound.
"""

from __future__ import annotations

import numpy as np

from swarm_env.geometry import obstacle_clearances, robot_clearances
from swarm_env.scenario import Scenario
from swarm_env.swept import Paths, deviation_bounds, dips_below


class ArcCheck:
    """Which robots to spin so that no pair of first-step arcs comes below zero clearance between the instants.

    Args:
        scenario: the task (robot radius and motions, obstacles, ``dt``).
    """

    def __init__(self, scenario: Scenario) -> None:
        robot = scenario.robot
        self.v = np.asarray(robot.v, dtype=np.float64)
        self.omega = np.asarray(robot.omega, dtype=np.float64)
        self.dt = scenario.dt
        self.radius = robot.radius
        self.centers = np.asarray(scenario.obstacle_centers, dtype=np.float64).reshape(-1, 2)
        self.radii = np.asarray(scenario.obstacle_radii, dtype=np.float64)
        self.height = deviation_bounds(self.v, self.omega, self.dt)[1]  # (M,) each motion's deviation from its chord

    def dipping(self, poses: np.ndarray, motions: np.ndarray, ends: np.ndarray, rank: np.ndarray) -> np.ndarray:
        """The robots to spin, for one round: one for each pair clear at the start whose clearance comes below zero.

        Args:
            poses: ``(N, 3)`` poses at the start of the step.
            motions: ``(N,)`` each robot's first motion (an index of the robot's table).
            ends: ``(N, 2)`` the positions those motions reach at the end of the step.
            rank: ``(N,)`` each robot's place in the priority order (of two moving robots the higher rank spins).

        Returns:
            Sorted robot indices (empty: no pair dips).
        """
        poses, ends = np.asarray(poses, dtype=np.float64), np.asarray(ends, dtype=np.float64)
        motions = np.asarray(motions, dtype=np.int64)
        start = poses[:, :2]
        v, omega = self.v[motions], self.omega[motions]
        moving = v != 0.0
        # How far each robot's arc strays from its start (0 for a robot spinning on the spot).
        stray = np.hypot(ends[:, 0] - start[:, 0], ends[:, 1] - start[:, 1]) + self.height[motions]
        spin: set[int] = set()
        before, after = robot_clearances(start, self.radius), robot_clearances(ends, self.radius)
        i, j = np.nonzero(np.triu((before < stray[:, None] + stray[None, :]) & (before >= 0.0), 1))
        if len(i):
            own = Paths(poses[i], ends[i], v[i], omega[i])
            other = Paths(poses[j], ends[j], v[j], omega[j])
            hit = self._hits(own, other, np.full(len(i), 2.0 * self.radius), before[i, j], after[i, j])
            for a, b in zip(i[hit].tolist(), j[hit].tolist(), strict=True):
                if moving[a] and moving[b]:
                    spin.add(a if rank[a] > rank[b] else b)
                else:
                    spin.add(a if moving[a] else b)
        if len(self.radii):
            before = obstacle_clearances(start, self.centers, self.radii, self.radius)
            after = obstacle_clearances(ends, self.centers, self.radii, self.radius)
            i, k = np.nonzero((before < stray[:, None]) & (before >= 0.0))
            if len(i):
                own = Paths(poses[i], ends[i], v[i], omega[i])
                centre = np.column_stack([self.centers[k], np.zeros(len(k))])
                obstacle = Paths(centre, self.centers[k], np.zeros(len(k)), np.zeros(len(k)))
                hit = self._hits(own, obstacle, self.radii[k] + self.radius, before[i, k], after[i, k])
                spin.update(i[hit].tolist())
        return np.array(sorted(spin), dtype=np.int64)

    def _hits(self, a: Paths, b: Paths, reach: np.ndarray, before: np.ndarray, after: np.ndarray) -> np.ndarray:
        """``(P,)`` bool: pairs clear at the start (``before >= 0``) that end in contact or dip in between."""
        hit = after < 0.0
        clear = np.flatnonzero(~hit)
        if len(clear):
            a, b = (Paths(*(field[clear] for field in paths)) for paths in (a, b))
            hit[clear] = dips_below(a, b, reach[clear], self.dt, np.minimum(before, after)[clear])
        return hit
