"""The switching integer program of SPEC 5.1-5.3 as data: :class:`SwitchingProblem`.

Decision: the switching sequences ``sigma_i(0..N_p-1)`` of all robots; cost: the sum over
robots and prediction steps ``k = 1..N_p`` of a stage cost; constraints: the polytopes of
eq. (10) around obstacles and around the other robots' predicted positions, tightened by a
margin, at ``k = 1..N_p``. A design is three strategy objects
(:class:`baselines.strategies.Strategies`: uncertainty propagation, stage cost, margin); a
variant passes its own sequence table (the shield and the barrier certificates: one motion,
then spinning). :func:`baselines.search.solve` finds the exact joint optimum.

1. **All sequences at once.** The ``M^(N_p / b)`` sequences of one robot (``b`` = move
   blocking) form a table ``(S, N_p)`` built once. Eq. (8) commutes with rotations about
   the robot's position, so :func:`swarm_env.dynamics.step` is called once, at heading 0,
   for the whole table; at run time every robot's ``(S, N_p)`` predicted positions are that
   table rotated by its heading and shifted to its position (one broadcast, no loop over
   sequences). Uncertainty tables (``R_t``, ``Sigma``) depend on the sequence only and are
   built once too.
2. **Per-robot part.** Stage costs and obstacle feasibility of every sequence of every
   robot, with :func:`swarm_env.geometry.polytope_margin`; obstacles that no sequence can
   reach (a bound from the reachable disc, the ``n``-gon's inradius and the largest margin)
   are skipped: the pruning never changes the optimum.
3. **Coupling.** Two robots are coupled when their horizon-reachable discs, grown by the
   polytope and the largest pair margin, can meet (:meth:`SwitchingProblem.coupled_pairs`).

Pair convention: the pair constraint of robots ``i, j`` at step ``k`` asks ``p_i(k)`` to be
outside the ``n``-gon around ``p_j(k)`` **and** ``p_j(k)`` outside the ``n``-gon around
``p_i(k)`` (``rho = 2 R_rob``). For an even ``n`` the ``n``-gon is centrally symmetric and the
two are the same inequality; for an odd ``n`` this keeps the constraint symmetric in ``i, j``.

Recursive feasibility: constraints start at ``k = 1`` and the all-spin sequence keeps every
position with zero added uncertainty under the multiplicative model, so it is feasible
whenever the current positions satisfy the untightened constraints; the robust margin of
eq. (14) keeps the true positions there under bounded multiplicative disturbances.
"""

from __future__ import annotations

import math

import numpy as np

from baselines.guide import GeodesicGuide
from baselines.settings import SwitchingSettings
from baselines.strategies import Strategies
from swarm_env.dynamics import step
from swarm_env.geometry import face_normals, polytope_margin
from swarm_env.scenario import SAFE_MOTION, Scenario

#: Largest number of switching sequences per robot the engine enumerates.
MAX_SEQUENCES = 1 << 16
#: Slack of the pruning bounds (m), far above rounding and far below any geometry.
PRUNE_TOL = 1e-9


def sequence_table(n_motions: int, horizon: int, blocking: int) -> np.ndarray:
    """Every switching sequence of one robot, ``(S, N_p)``; row 0 spins throughout.

    All ``M^ceil(N_p / b)`` sequences, each motion held for ``b`` steps. Row 0 is the
    all-spin sequence (motion 0 everywhere), the recursive-feasibility plan.

    Raises:
        ValueError: more than :data:`MAX_SEQUENCES` sequences.
    """
    blocks = -(-horizon // blocking)
    if n_motions**blocks > MAX_SEQUENCES:
        raise ValueError(
            f"horizon: {n_motions}^{blocks} = {n_motions**blocks} switching sequences per robot exceed "
            f"{MAX_SEQUENCES}; shorten the horizon or raise blocking (got horizon={horizon}, blocking={blocking})"
        )
    grid = np.indices((n_motions,) * blocks).reshape(blocks, -1).T  # (S, blocks)
    return np.repeat(grid, blocking, axis=1)[:, :horizon].astype(np.int64)


def first_motion_table(n_motions: int, horizon: int) -> np.ndarray:
    """``(M, N_p)``: row ``m`` applies motion ``m`` at step 0 and spins afterwards (the shield, the certificates)."""
    table = np.full((n_motions, horizon), SAFE_MOTION, dtype=np.int64)
    table[:, 0] = np.arange(n_motions)
    return table


class SwitchingProblem:
    """One design of the switching program on one scenario: tables built once, per-step tables on demand.

    Args:
        scenario: robots, obstacles, goals and ``dt``.
        settings: horizon, faces, blocking, pruning and the terminal cost.
        strategies: the design's propagation, stage cost and margin.
        sequences: the table ``(S, N_p)`` to choose from (motion indices, ``N_p = settings.horizon``);
            ``None``: every sequence (:func:`sequence_table`).

    Attributes:
        sequences: ``(S, N_p)`` the switching sequences, one row each.
        offsets: ``(S, N_p, 2)`` their positions after ``k = 1..N_p`` steps from the origin at heading 0.
        turned: ``(S, N_p)`` their heading change after ``k`` steps.
        uncertainty: ``(S, N_p)`` ``R_t`` or ``Sigma`` along each sequence (the propagation's).
        single_margin: ``(S, N_p)`` tightening of a robot-obstacle constraint.
        pair_max: ``(N_p,)`` largest tightening of a robot-robot constraint at each step.
        single_max: largest robot-obstacle tightening.
        reach: no sequence moves a robot farther than this within the horizon (m).
        normals: ``(n, 2)`` face normals of the polytope (10).
        symmetric: whether the ``n``-gon is centrally symmetric (``n`` even).
        cos_half: ``cos(pi / n)``, the ratio of the ``n``-gon's inradius to its circumradius.
        obstacle_rho: ``(K,)`` ``R_obs + R_rob``, the inradius of each obstacle's polytope.
        pair_rho: ``2 R_rob``, the inradius of the polytope around another robot.
        guide: the geodesic guide of the terminal cost (``None`` without one).

    Raises:
        ValueError: a sequence table of the wrong shape or with a motion out of range.
    """

    def __init__(
        self,
        scenario: Scenario,
        settings: SwitchingSettings,
        strategies: Strategies,
        sequences: np.ndarray | None = None,
    ) -> None:
        self.scenario, self.settings = scenario, settings
        self.propagation, self.stage_cost, self.margin = strategies
        robot, dt = scenario.robot, scenario.dt
        if sequences is None:
            sequences = sequence_table(robot.n_motions, settings.horizon, settings.blocking)
        self.sequences = _checked_table(sequences, robot.n_motions, settings.horizon)  # (S, N_p)
        n_seq = len(self.sequences)
        v, omega = robot.v[self.sequences], robot.omega[self.sequences]  # (S, N_p)
        turned = dt * np.cumsum(omega, axis=1)  # heading change after k steps, (S, N_p)
        before = np.concatenate([np.zeros((n_seq, 1)), turned[:, :-1]], axis=1)
        origin = np.stack([np.zeros_like(before), np.zeros_like(before), before], axis=-1)
        moves = step(origin, v, omega, dt)[..., :2]  # one step of eq. (8) from heading `before`
        self.offsets = np.cumsum(moves, axis=1)  # (S, N_p, 2) positions at heading 0
        self.turned = turned
        self.uncertainty = self.propagation.propagate(self.sequences)  # (S, N_p)
        self.single_margin = self.margin.single(self.uncertainty)  # (S, N_p)
        self.normals = face_normals(settings.faces)
        self.symmetric = settings.faces % 2 == 0
        self.cos_half = math.cos(math.pi / settings.faces)
        self.reach = float(np.linalg.norm(self.offsets, axis=-1).max())
        u_max = self.uncertainty.max(axis=0)
        self.single_max = float(self.margin.single(u_max).max())
        self.pair_max = self.margin.pair(u_max, u_max)  # (N_p,) largest pair margin per step
        self.obstacle_rho = scenario.obstacle_radii + robot.radius
        self.pair_rho = 2.0 * robot.radius
        self.guide: GeodesicGuide | None = None
        if settings.terminal_cost:
            inflation = settings.guide_inflation
            if inflation is None:
                # The n-gon's corners stick out of the disc by rho (1 / cos(pi / n) - 1).
                corner = float(np.max(self.obstacle_rho, initial=0.0)) * (1.0 / self.cos_half - 1.0)
                inflation = robot.radius + corner
            self.guide = GeodesicGuide(scenario, inflation=inflation)

    @property
    def horizon(self) -> int:
        """``N_p``, the columns of :attr:`sequences`."""
        return int(self.sequences.shape[1])

    # -- per-robot part -------------------------------------------------------------------

    def predict(self, poses: np.ndarray) -> np.ndarray:
        """Predicted positions of every sequence of every robot at ``poses`` ``(N, 3)``: ``(N, S, N_p, 2)``."""
        c, s = np.cos(poses[:, 2])[:, None, None], np.sin(poses[:, 2])[:, None, None]
        ox, oy = self.offsets[..., 0], self.offsets[..., 1]  # (S, N_p)
        out = np.empty((len(poses), *ox.shape, 2))
        # Written in place (no stack of two temporaries): the hot path of large teams.
        x, y, tmp = out[..., 0], out[..., 1], np.empty((len(poses), *ox.shape))
        np.add(poses[:, 0, None, None], np.multiply(c, ox, out=x), out=x)
        np.subtract(x, np.multiply(s, oy, out=tmp), out=x)
        np.add(poses[:, 1, None, None], np.multiply(s, ox, out=y), out=y)
        np.add(y, np.multiply(c, oy, out=tmp), out=y)
        return out

    def predicted_poses(self, poses: np.ndarray, positions: np.ndarray, choice: np.ndarray) -> np.ndarray:
        """Poses ``(N, N_p + 1, 3)`` along the chosen rows ``choice`` ``(N,)``, starting at ``poses``."""
        n = len(poses)
        predicted = np.empty((n, self.horizon + 1, 3))
        predicted[:, 0] = poses
        predicted[:, 1:, :2] = positions[np.arange(n), choice]
        predicted[:, 1:, 2] = poses[:, 2, None] + self.turned[choice]
        return predicted

    def sequence_costs(self, positions: np.ndarray) -> np.ndarray:
        """Objective of every sequence of every robot, ``(N, S)``: stage costs (+ terminal cost)."""
        goals = self.scenario.goals
        dx = positions[..., 0] - goals[:, 0, None, None]
        dy = positions[..., 1] - goals[:, 1, None, None]
        d2 = dx * dx + dy * dy  # (N, S, N_p); the same sum as over the last axis, without a size-2 reduction
        cost = self.stage_cost.stage(d2, self.uncertainty).sum(axis=-1)
        if self.guide is not None:
            cost = cost + self.settings.terminal_weight * self.guide.distance(positions[:, :, -1, :]) ** 2
        return cost

    def obstacle_feasible(self, poses: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """Sequences of each robot that keep every (tightened) obstacle constraint, ``(N, S)``."""
        sc = self.scenario
        feasible = np.ones(positions.shape[:2], dtype=bool)
        if sc.n_obstacles == 0:
            return feasible
        if self.settings.prune:
            gap = np.linalg.norm(poses[:, None, :2] - sc.obstacle_centers, axis=-1)  # (N, K)
            near = (gap - self.reach) * self.cos_half - self.obstacle_rho < self.single_max + PRUNE_TOL
            robots, obstacles = np.nonzero(near)
        else:
            robots, obstacles = np.divmod(np.arange(len(poses) * sc.n_obstacles), sc.n_obstacles)
        if len(robots) == 0:
            return feasible
        margins = polytope_margin(
            positions[robots],
            sc.obstacle_centers[obstacles][:, None, None, :],
            self.obstacle_rho[obstacles][:, None, None],
            self.normals,
        )  # (Q, S, N_p)
        ok = (margins >= self.single_margin).all(axis=-1)  # (Q, S)
        np.logical_and.at(feasible, robots, ok)
        return feasible

    # -- coupling -------------------------------------------------------------------------

    def coupled_pairs(self, positions: np.ndarray, feasible: np.ndarray) -> list[tuple[int, int]]:
        """Robot pairs whose pair constraint some feasible sequences could violate.

        At each step ``k`` the positions of a robot's obstacle-feasible sequences lie in the
        disc around the centre of their bounding box; a pair is coupled when at some step the
        two discs, with the ``n``-gon's inradius ratio and the largest pair margin of that step,
        can meet. Without pruning every pair is coupled.

        Args:
            positions: ``(N, S, N_p, 2)`` predicted positions.
            feasible: ``(N, S)`` obstacle feasibility; every robot has at least one.
        """
        n = len(positions)
        i, j = np.triu_indices(n, k=1)
        if self.settings.prune and n > 1:
            where = feasible[:, :, None, None]
            lo = positions.min(axis=1, where=where, initial=np.inf)  # (N, N_p, 2)
            hi = positions.max(axis=1, where=where, initial=-np.inf)
            centre = 0.5 * (lo + hi)
            spread = ((positions - centre[:, None]) ** 2).sum(axis=-1)  # (N, S, N_p)
            radius = np.sqrt(spread.max(axis=1, where=feasible[:, :, None], initial=0.0))  # (N, N_p)
            gap = np.linalg.norm(centre[i] - centre[j], axis=-1) - radius[i] - radius[j]  # (P, N_p)
            near = gap * self.cos_half - self.pair_rho < self.pair_max + PRUNE_TOL
            keep = near.any(axis=-1)
            i, j = i[keep], j[keep]
        return list(zip(i.tolist(), j.tolist(), strict=True))

    def pair_feasible(
        self,
        positions_a: np.ndarray,
        uncertainty_a: np.ndarray,
        positions_b: np.ndarray,
        uncertainty_b: np.ndarray,
        offset: np.ndarray | float = 0.0,
    ) -> np.ndarray:
        """Pair constraint over the horizon, broadcasting sequences of robot ``a`` against ``b``.

        Args:
            positions_a, positions_b: ``(..., N_p, 2)`` predicted positions.
            uncertainty_a, uncertainty_b: ``(..., N_p)`` their uncertainties.
            offset: added to the margin (a state-dependent right-hand side such as the barrier
                certificate's ``(1 - gamma) h(x)``), broadcasting against ``(..., N_p)``.

        Returns:
            ``(...)`` booleans: at every step each robot is outside the other's ``n``-gon.
        """
        margins = polytope_margin(positions_a, positions_b, self.pair_rho, self.normals)
        if not self.symmetric:
            margins = np.minimum(margins, polytope_margin(positions_b, positions_a, self.pair_rho, self.normals))
        return (margins >= self.margin.pair(uncertainty_a, uncertainty_b) + offset).all(axis=-1)


def _checked_table(sequences: np.ndarray, n_motions: int, horizon: int) -> np.ndarray:
    """``sequences`` as an ``int64`` table ``(S, horizon)`` of motions in ``[0, n_motions)``."""
    table = np.asarray(sequences)
    if table.ndim != 2 or len(table) == 0 or table.shape[1] != horizon:
        raise ValueError(f"sequences: expected a table (S >= 1, horizon = {horizon}), got shape {table.shape}")
    if not np.issubdtype(table.dtype, np.integer) or table.min() < 0 or table.max() >= n_motions:
        raise ValueError(f"sequences: expected motion indices in [0, {n_motions}), got {table.dtype} values")
    return table.astype(np.int64, copy=False)
