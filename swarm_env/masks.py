"""Action masks (SPEC section 10): the motions each robot may take without coordination.

Motion ``m`` is allowed for robot ``i`` when its one-step worst-case position, the nominal
step of eq. (8) grown by the disturbance bound ``D_M(m)``, stays outside every obstacle
polytope of eq. (10) and outside the pair polytope around **every** position the neighbour
``j`` can reach in one step (each of its motions ``m'``, grown by ``D_M(m')``): the robust
margin (14) against the neighbour's whole one-step reachable set. So when every robot picks an
allowed motion at the same time, each pair keeps ``h . (p_i - p_j) >= 2 R + D_M(m) + D_M(m')``
for the motions actually taken, and no collision follows: sound for simultaneous moves with
no coordination, at the price of conservatism. With ``horizon = H`` (:class:`ActionMasker`)
the rule covers the motion and then ``H - 1`` steps of spinning, each ball grown by
``(H - 1) D_M(spin)``. Where a robot has no such motion, spinning is allowed anyway (the least
displacement) and nothing is guaranteed for it (:meth:`ActionMasker.safe` tells the two apart).

**What is guaranteed**, for bounded noise (a robot's error after motion ``m`` at most
``D_M(m)``, in any direction): a robot that takes a motion the rule proves safe does not hit
an obstacle at the next step and keeps ``(H - 1) D_M(spin)`` of clearance; a pair where either
robot does so does not collide and keeps ``2 (H - 1) D_M(spin)``. So a robot's collision with
an obstacle needs ``H`` consecutive steps at which it had no proven-safe motion, and a pair's
collision ``H`` such steps for both.

- *No or multiplicative disturbance*: spinning is never displaced, hence always proven safe:
  robots that take only allowed motions never collide (one-step safety is recursively
  feasible; every ``H`` gives the same masks).
- *Additive disturbance*: spinning drifts, so a robot can be left with no proven-safe motion
  and the guarantee lasts ``H`` steps, not forever.
- *Gaussian disturbance*: ``D_M`` is the 3-sigma value, so the above holds on the steps where
  every draw lies within 3 sigma (a 2-D draw leaves that disc with probability ``e^-4.5 = 1.1 %``).

**In continuous time.** The rule above is about the next sampling instant. Between the two
instants each robot drives an arc of eq. (8) and its error grows as ``tau D_M(m)`` (one draw
held over the step), so a motion is allowed only if, besides, the first step keeps every
disc clearance ``>= 0`` all along, against the obstacles and against every neighbour motion,
by the certified bound :func:`swarm_env.swept.chord_lower_bound` (the relative chord, both
arcs' deviation from their chords, the growing error); a pair already in collision is not
checked. The ``H - 1`` spinning steps need nothing more: the nominal position stays, and the
error balls only grow, so the last sampled constraint covers them. At the seed's
``T = 0.1 s`` the chord is 0.017 m and the bound rarely binds; at ``T = 1 s`` it refuses
motions that cross a neighbour's arc between two clear instants (``tests/test_continuous_time.py``).

| | no disturbance | bounded multiplicative | bounded additive | Gaussian, multiplicative | Gaussian, additive |
|---|---|---|---|---|---|
| action masks | holds | holds | not guaranteed [b] | holds within 3 sigma | not guaranteed |

Each cell is a claim at the sampling instants and along the arcs between them ([b]: the
counterexample below; "holds within 3 sigma": on the steps where every draw lies within the
3-sigma disc).

Tests that try to break each cell (``tests/test_safety_table.py``): robots choosing uniformly
among their allowed motions or the one nearest to a collision, errors uniform, Gaussian cut at
3 sigma and adversarial, from fuzzed crowded states, every built-in scenario and generated
layouts, each step checked against the clearances above and each collision against the ``H``
steps before it. The additive counterexample [b] (a test): on ``crowd`` with additive noise of
0.05 m/s, seed 4, the env's one-step masks (``parallel_env(..., action_mask=True)``) with each
robot taking the greedy controller's motion where its mask allows it and spinning otherwise
collide at step 95.
"""

from __future__ import annotations

import numpy as np

from swarm_env.dynamics import Stepper, motion_increments, rotation_factors
from swarm_env.geometry import face_normals, polytope_margin
from swarm_env.scenario import SAFE_MOTION, Scenario
from swarm_env.swept import chord_lower_bound, deviation_bounds
from swarm_env.validation import check_int

DEFAULT_FACES = 8


class ActionMasker:
    """Computes ``(B, N, M)`` action masks for a scenario (its robot, obstacles and disturbance bound).

    Args:
        scenario: the task; the disturbance bound is its ``displacement_bound`` per motion
            (the 3-sigma value for gaussian noise).
        faces: sides of the polytopes of eq. (10).
        horizon: steps ``H`` the rule covers: the motion, then ``H - 1`` steps of spinning, the
            error ball growing by ``D_M(spin)`` each (eq. 12). Since spinning does not move the
            nominal position, that is the one-step rule with the bound
            ``D_M(m) + (H - 1) D_M(spin)``; under multiplicative noise (``D_M(spin) = 0``) every
            ``H`` gives the same masks.

    Attributes:
        bound: ``(M,)`` the one-step ``D_M`` of each motion.
        reach: ``(M,)`` the error ball after the motion and ``H - 1`` spinning steps.
        spin_always: whether spinning is never displaced (then it is always allowed).
        slope, height: ``(M,)`` each motion's arc-deviation trapezoid (:func:`swarm_env.swept.deviation_bounds`).
        chord: the longest motion's chord (m).
        swept_reach: a start clearance from which no robot's first step can come below zero (m).

    Raises:
        ValueError: ``horizon`` not an integer ``>= 1``.
    """

    def __init__(self, scenario: Scenario, faces: int = DEFAULT_FACES, horizon: int = 1) -> None:
        robot = scenario.robot
        self.scenario = scenario
        self.horizon = check_int("horizon", horizon, 1)
        self.normals = face_normals(faces)
        increments = motion_increments(robot.v, robot.omega, scenario.dt)  # (M,) each
        self._factors = rotation_factors(increments).reshape(2, 2, 1, 1, -1)  # against (B, N, M)
        self._turns = increments.turn
        self._steppers: dict[tuple[int, ...], Stepper] = {}  # one per batch shape, its buffers reused
        self.bound = scenario.disturbance.displacement_bound(robot.v, scenario.dt)  # (M,)
        self.reach = self.bound + (self.horizon - 1) * self.bound[SAFE_MOTION]  # (M,); H = 1: the bound itself
        self.spin_always = self.bound[SAFE_MOTION] == 0.0 and robot.v[SAFE_MOTION] == 0.0
        self.centers = scenario.obstacle_centers  # (K, 2)
        self.obstacle_rho = scenario.obstacle_radii + robot.radius  # (K,)
        self.pair_rho = 2.0 * robot.radius
        n = scenario.n_robots
        self.others = ~np.eye(n, dtype=bool)[:, :, None, None]  # (N, N, 1, 1): j != i
        # Along the first step (swarm_env.swept): each motion's arc deviation trapezoid, and the
        # start clearance from which no path of one step can come below zero, whatever the error:
        # chord, error ball and deviation of the farthest-reaching motion (twice for a pair).
        self.slope, self.height = deviation_bounds(robot.v, robot.omega, scenario.dt)  # (M,) each
        chord = np.hypot(increments.along, increments.across)
        self.chord = float(np.max(chord, initial=0.0))
        self.swept_reach = float(np.max(chord + self.bound + self.height))

    def __call__(self, poses: np.ndarray) -> np.ndarray:
        """``(B, N, M)`` int8: 1 where the motion is allowed, for poses ``(B, N, 3)``.

        The motions :meth:`safe` proves safe; where a robot has none, spinning (the least
        displacement), for which nothing is guaranteed.
        """
        ok = self.safe(poses)
        if not self.spin_always:  # otherwise spinning is already allowed everywhere
            ok[..., SAFE_MOTION] |= ~ok.any(axis=-1)
        return ok.astype(np.int8)

    def safe(self, poses: np.ndarray) -> np.ndarray:
        """``(B, N, M)`` bool: the motions the worst-case rule proves safe at poses ``(B, N, 3)``.

        Spinning is among them whenever it is never displaced (:attr:`spin_always`).
        """
        nxt = self._next_positions(poses)  # (B, N, M, 2)
        ok = np.ones(nxt.shape[:-1], dtype=bool)
        # Along the step, only where some start clearance may be below what one step can close:
        # a start clearance is at least an end's polytope margin less the chords (the polytope
        # holds the disc), so the margins computed here settle the usual case in one reduction.
        near_obstacle = near_pair = False
        if len(self.centers):
            margins = polytope_margin(nxt[..., None, :], self.centers, self.obstacle_rho, self.normals)  # (B,N,M,K)
            ok &= (margins >= self.reach[:, None]).all(axis=-1)
            near_obstacle = margins.min() < self.swept_reach + self.chord
        pairs = None
        if nxt.shape[1] > 1:
            pairs = b, i, j = self._near_pairs(poses[..., :2])
            if len(b):
                rel = nxt[b, i][:, :, None, :] - nxt[b, j][:, None, :, :]  # (Q, M, M', 2)
                margins = (rel @ self.normals.T).max(axis=-1) - self.pair_rho  # (Q, M, M')
                needed = self.reach[:, None] + self.reach[None, :]  # (M, M')
                np.logical_and.at(ok, (b, i), (margins >= needed).all(axis=-1))
                near_pair = margins.min() < 2.0 * (self.swept_reach + self.chord)
        if near_obstacle or near_pair:
            # The look along the step is ANDed in: the motions already refused need none, nor spinning where
            # it is allowed regardless.
            look = ok.copy()
            if self.spin_always:
                look[..., SAFE_MOTION] = False
            ok &= self._swept_safe(poses[..., :2], nxt, look, near_obstacle, pairs if near_pair else None)
        if self.spin_always:
            ok[..., SAFE_MOTION] = True
        return ok

    def _near_pairs(self, start: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Indices ``(b, i, j)`` of the ordered pairs whose one-step margins might bind, from starts ``(B, N, 2)``.

        A pair's margin after one step is at least ``|p_i' - p_j'| cos(pi / F) - 2 R`` (the
        F-gon's faces are ``2 pi / F`` apart), and ``|p_i' - p_j'| >= d_ij - 2 chord``. Where that
        bound exceeds both twice the largest reach (so every motion pair keeps its margin) and
        ``2 (swept_reach + chord)`` (so the pair needs no look along the step), the pair changes
        no mask: the rest are the only ones computed, which keeps a team of 96 from ``N^2 M^2``
        work. Exact: the same masks as every pair (a tolerance of 1e-9 m keeps borderline pairs).
        """
        gap = start[:, :, None, :] - start[:, None, :, :]  # (B, N, N, 2)
        floor = (np.hypot(gap[..., 0], gap[..., 1]) - 2.0 * self.chord) * np.cos(np.pi / len(self.normals))
        binding = max(2.0 * float(self.reach.max()), 2.0 * (self.swept_reach + self.chord)) + self.pair_rho
        return np.nonzero((floor <= binding + 1e-9) & self.others[None, :, :, 0, 0])

    def _swept_safe(
        self,
        start: np.ndarray,
        nxt: np.ndarray,
        look: np.ndarray,
        obstacles: bool,
        pairs: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
    ) -> np.ndarray:
        """``(B, N, M)`` bool: the motions whose first step keeps every clearance ``>= 0`` throughout (swept).

        The error of a step held constant grows as ``tau D_M(m)``, so a robot's true path lies
        within its arc's deviation plus ``tau D_M(m)`` of its nominal chord, and a pair's relative
        path within the sum of both of the relative chord (each neighbour motion ``m'`` alike):
        :func:`~swarm_env.swept.chord_lower_bound`. Pairs already in collision at the start, and
        pairs farther apart than one step can close (:attr:`swept_reach`), are not checked.

        Args:
            start: ``(B, N, 2)`` positions; ``nxt``: ``(B, N, M, 2)`` after one step of each motion.
            look: ``(B, N, M)`` the motions to check; the others come out true (the caller ANDs
                the result into masks that are false there, or overrides them).
            obstacles: whether to look at the obstacles at all.
            pairs: the ordered pairs ``(b, i, j)`` to look among (:meth:`_near_pairs`, a superset
                of those one step can bring into contact), or ``None``.
        """
        ok = np.ones(nxt.shape[:-1], dtype=bool)
        delta = nxt - start[:, :, None, :]  # (B, N, M, 2) nominal chords
        bound, slope, height = self.bound, self.slope, self.height
        if obstacles:
            offset = start[:, :, None, :] - self.centers  # (B, N, K, 2)
            clear = np.hypot(offset[..., 0], offset[..., 1]) - self.obstacle_rho  # (B, N, K)
            b, i, k = np.nonzero((clear >= 0.0) & (clear < self.swept_reach))
            if len(b):
                rho = self.obstacle_rho[k][:, None]
                kept = _clear_paths(offset[b, i, k][:, None], delta[b, i], bound, slope, height, rho, look[b, i])
                np.logical_and.at(ok, (b, i), kept)  # (Q, M)
        if pairs is not None:
            b, i, j = pairs
            rel = start[b, i] - start[b, j]  # (Q, 2)
            clear = np.hypot(rel[:, 0], rel[:, 1]) - self.pair_rho
            near = np.flatnonzero((clear >= 0.0) & (clear < 2.0 * self.swept_reach))
            if len(near):
                b, i, j = b[near], i[near], j[near]
                kept = _clear_paths(
                    rel[near][:, None, None],
                    delta[b, i][:, :, None] - delta[b, j][:, None, :],  # (Q, M, M')
                    bound[:, None] + bound[None, :],
                    slope[:, None] + slope[None, :],
                    height[:, None] + height[None, :],
                    self.pair_rho,
                    look[b, i][:, :, None],
                )
                np.logical_and.at(ok, (b, i), kept.all(axis=-1))
        return ok

    def _next_positions(self, poses: np.ndarray) -> np.ndarray:
        """``(B, N, M, 2)``: the position after one step of each motion, eq. (8), from ``poses`` ``(B, N, 3)``."""
        stepper = self._steppers.get(poses.shape)
        if stepper is None:
            stepper = self._steppers[poses.shape] = Stepper(np.empty((3, *poses.shape[:-1], len(self._turns))))
        stepper.rows[...] = poses.transpose(2, 0, 1)[..., None]
        stepper.advance(self._factors, self._turns)
        return stepper.rows[:2].transpose(1, 2, 3, 0)


#: A path whose chord keeps this much (m) beyond the reach, less growth and height, needs no three-piece bound.
SETTLED_MARGIN = 1e-9


def _clear_paths(
    start: np.ndarray,
    delta: np.ndarray,
    growth: np.ndarray,
    slope: np.ndarray,
    height: np.ndarray,
    reach: np.ndarray | float,
    look: np.ndarray,
) -> np.ndarray:
    """``chord_lower_bound(start, delta, growth, slope, height) >= reach`` where ``look``, true elsewhere, broadcast.

    The bound is a value of the function it minimises (:func:`swarm_env.swept.chord_lower_bound`),
    ``|start + tau delta| - tau growth - min(slope tau, height, slope (1 - tau))`` at some
    ``tau`` in ``[0, 1]``, so it is at least the chord's distance from the origin less
    ``growth`` and ``height``. Where that clears ``reach`` by :data:`SETTLED_MARGIN` (float64's
    rounding at these sizes is about 1e-15 m) the comparison is true, without the bound's
    thirty-odd array operations: the same booleans as computing it everywhere.
    """
    x0, y0, dx, dy = start[..., 0], start[..., 1], delta[..., 0], delta[..., 1]
    squared = dx * dx + dy * dy
    tau = np.minimum(np.maximum(-(x0 * dx + y0 * dy) / np.where(squared > 0.0, squared, 1.0), 0.0), 1.0)  # nearest
    clear = np.hypot(x0 + tau * dx, y0 + tau * dy) - growth - height >= reach + SETTLED_MARGIN  # broadcast shape
    clear |= ~look
    if clear.all():
        return clear
    rest = np.nonzero(~clear)
    start, delta = (np.broadcast_to(x, (*clear.shape, 2))[rest] for x in (start, delta))
    growth, slope, height, reach = (np.broadcast_to(x, clear.shape)[rest] for x in (growth, slope, height, reach))
    clear[rest] = chord_lower_bound(start, delta, growth, slope, height) >= reach
    return clear
