"""The switching MPC family of SPEC 5.1-5.3 on one exact engine.

Decision: the switching sequences ``sigma_i(0..N_p-1)`` of all robots; cost: the sum over
robots and prediction steps ``k = 1..N_p`` of a stage cost; constraints: the polytopes of
eq. (10) around obstacles and around the other robots' predicted positions, tightened by a
margin, at ``k = 1..N_p``. The three controllers differ only by the strategy objects of
:mod:`baselines.strategies` (uncertainty propagation, stage cost, margin).

How the exact joint optimum is found (the integer program is solved, not approximated):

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
   polytope and the largest pair margin, can meet; connected components are
   solved independently (:func:`scipy.sparse.csgraph.connected_components`), a lone robot
   by one ``argmin``.
4. **Coupled groups**: depth-first branch-and-bound over each robot's feasible sequences
   sorted by cost, with forward checking: choosing a sequence for one robot filters the
   candidate lists of its coupled neighbours in one vectorised pair check, and the bound is
   the partial cost plus the cheapest surviving candidate of every robot still to assign.
   Nodes are expanded in increasing cost, so a node whose bound reaches the incumbent ends
   its whole level. Robots are ordered most coupled first, then widest cost spread first: a
   robot whose sequences all cost about the same (one nearly parked) prunes nothing as an
   early level. The last two levels are searched a block of candidates at a time, each block
   one vectorised pair check over the other robot's candidates cheap enough to beat the
   incumbent; pair-table rows are computed once per step. A MILP (one-hot selection, big-M
   face binaries, cvxpy + HiGHS, :mod:`baselines.milp`, ``solver = "milp"``) solves the same
   program, two to three orders of magnitude slower per step.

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
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from baselines.guide import GeodesicGuide
from baselines.strategies import (
    QUANTILES,
    BallMargin,
    BallPropagation,
    ChanceMargin,
    ExpectedCost,
    Margin,
    Propagation,
    StageCost,
    VariancePropagation,
    WorstCaseCost,
)
from swarm_env.dynamics import step
from swarm_env.evaluation.controller import Controller, Plan, build_settings
from swarm_env.geometry import face_normals, polytope_margin
from swarm_env.scenario import Scenario
from swarm_env.validation import check_bool, check_choice, check_int, check_number, check_per_motion, check_probability

#: Largest number of switching sequences per robot the engine enumerates.
MAX_SEQUENCES = 1 << 16
#: Stage costs the robust MPC can run with (:class:`RobustSettings`).
ROBUST_COSTS = ("worst_case", "nominal")
#: Solvers of the coupled groups (:attr:`SwitchingSettings.solver`).
SOLVERS = ("enumeration", "milp")
#: Slack of the pruning bounds (m), far above rounding and far below any geometry.
_PRUNE_TOL = 1e-9
#: Pair-table rows checked per vectorised call (bounds the temporaries to a few MB).
_ROW_BATCH = 64
#: Candidates of the second-to-last robot of a group search expanded per vectorised block.
_BLOCK = 16


@dataclass(frozen=True)
class SwitchingSettings:
    """Settings shared by the switching MPCs (``[controllers.nominal]`` and CLI flags)."""

    horizon: int = 8
    """Prediction horizon ``N_p`` (steps)."""
    faces: int = 8
    """Faces ``n`` of the polytope of eq. (10)."""
    blocking: int = 1
    """Move blocking ``b``: each motion is held for ``b`` steps (``M^ceil(N_p / b)`` sequences)."""
    prune: bool = True
    """Skip robot-obstacle and robot-robot pairs that cannot meet within the horizon (exact)."""
    terminal_cost: bool = False
    """Add ``terminal_weight * d_geo(p(N_p))^2``, the geodesic cost-to-go (our addition)."""
    terminal_weight: float = 2.0
    """Weight of the terminal cost (compare: the stage costs sum ``N_p`` squared distances)."""
    guide_inflation: float | None = None
    """Obstacle inflation of the geodesic guide (m); ``None``: ``R_rob`` plus the polytope corners."""
    time_limit: float = 0.05
    """Budget of the branch-and-bound per step (s); when hit, the best plan found is returned."""
    solver: str = "enumeration"
    """Coupled-group solver: "enumeration" (exact branch-and-bound) or "milp" (the same program in cvxpy + HiGHS,
    where a user adds constraints: baselines.milp). The tube takes "clarabel" or "osqp" here."""

    def __post_init__(self) -> None:
        check_int("horizon", self.horizon, 1)
        check_int("faces", self.faces, 3)
        check_int("blocking", self.blocking, 1)
        if self.blocking > self.horizon:
            raise ValueError(f"blocking: must be <= horizon = {self.horizon}, got {self.blocking!r}")
        check_bool("prune", self.prune)
        check_bool("terminal_cost", self.terminal_cost)
        check_number("terminal_weight", self.terminal_weight)
        if self.guide_inflation is not None:
            check_number("guide_inflation", self.guide_inflation)
        check_number("time_limit", self.time_limit, positive=True)
        check_choice("solver", self.solver, SOLVERS)


@dataclass(frozen=True)
class RobustSettings(SwitchingSettings):
    """Robust MPC settings (section 3.2)."""

    disturbance_bound: float | tuple[float, ...] | None = None
    """``D_M``: ``None`` from the scenario's disturbance; a number is the bound of the fastest
    motion, scaled by ``|v_sigma| / a_1`` for the others (multiplicative model); a list gives one
    bound per motion."""
    cost: Literal["worst_case", "nominal"] = "worst_case"
    """Stage cost: ``"worst_case"`` (13), the seed's, or ``"nominal"`` (9) (the ablation's tightening only)."""
    tightening: bool = True
    """Tighten the constraints by ``R_t``, eq. (14); ``False``: untightened (10) (the ablation's cost only)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "disturbance_bound", check_per_motion("disturbance_bound", self.disturbance_bound))
        check_choice("cost", self.cost, ROBUST_COSTS)
        check_bool("tightening", self.tightening)


@dataclass(frozen=True)
class StochasticSettings(SwitchingSettings):
    """Stochastic MPC settings (section 3.3)."""

    epsilon: float = 0.1
    """Allowed violation probability of each chance constraint (17), in ``(0, 0.5)``."""
    quantile: str = "cantelli"
    """``"cantelli"`` (eq. 19, any distribution) or ``"gaussian"`` (normal quantile)."""
    initial_variance: float = 0.0
    """``Sigma(0)`` per axis (m^2)."""
    variance: float | tuple[float, ...] | None = None
    """``Sigma_D``: ``None`` from the scenario's disturbance; a number is the per-axis variance of
    the fastest motion, scaled by ``(|v_sigma| / a_1)^2``; a list gives one value per motion."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_probability("epsilon", self.epsilon, below=0.5)
        check_choice("quantile", self.quantile, QUANTILES)
        check_number("initial_variance", self.initial_variance)
        object.__setattr__(self, "variance", check_per_motion("variance", self.variance))


def _per_motion(name: str, value: float | tuple[float, ...] | None, scenario: Scenario, power: int) -> np.ndarray:
    """A per-motion table ``(M,)`` of ``D_M`` (``power`` 1) or ``Sigma_D`` (``power`` 2).

    ``None``: the scenario disturbance's own bound or variance; a list: as is; a number: the
    value of the fastest motion, scaled by ``|v_sigma|^power`` for the others.
    """
    speeds = scenario.robot.v
    if value is None:
        d = scenario.disturbance
        return d.displacement_bound(speeds, scenario.dt) if power == 1 else d.variance(speeds, scenario.dt)
    if isinstance(value, tuple):
        if len(value) != len(speeds):
            raise ValueError(f"{name}: expected {len(speeds)} values (one per motion), got {list(value)!r}")
        return np.array(value, dtype=np.float64)
    top = float(np.max(np.abs(speeds)))
    return value * (np.abs(speeds) / top) ** power if top > 0 else np.zeros(len(speeds))


def _components(n: int, edges: np.ndarray) -> list[list[int]]:
    """Connected components of the coupling graph on ``n`` robots, ``edges`` ``(E, 2)``.

    Groups come in the order of their smallest member, members in increasing order, so the
    groups are solved (and the time budget spent) in a fixed order.
    """
    graph = csr_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    _, first = np.unique(labels, return_index=True)
    return [np.flatnonzero(labels == labels[k]).tolist() for k in np.sort(first)]


class _TimeLimit(Exception):
    """Raised inside the branch-and-bound when the step's budget is spent."""


class SwitchingMPC(Controller):
    """The engine: exact joint optimum of the switching integer program (SPEC 5.1-5.3).

    Subclasses only pick the settings class and the three strategies (:meth:`strategies`).

    Args:
        scenario: a :class:`Scenario`, a built-in name or a path.
        settings: overrides of the scenario's ``[controllers.<name>]`` settings.
    """

    def __init__(self, scenario: Scenario | str | Path, **settings: Any) -> None:
        super().__init__(scenario)
        self.settings = build_settings(self.settings_class, self.name, self.scenario, settings)
        self.propagation, self.stage_cost, self.margin = self.strategies(self.scenario, self.settings)
        settings = self.settings
        sc = self.scenario
        robot = sc.robot
        self.sequences = self.sequence_table(robot.n_motions, settings.horizon, settings.blocking)  # (S, N_p)
        n_seq = len(self.sequences)
        v, omega = robot.v[self.sequences], robot.omega[self.sequences]  # (S, N_p)
        turned = sc.dt * np.cumsum(omega, axis=1)  # heading change after k steps, (S, N_p)
        before = np.concatenate([np.zeros((n_seq, 1)), turned[:, :-1]], axis=1)
        origin = np.stack([np.zeros_like(before), np.zeros_like(before), before], axis=-1)
        moves = step(origin, v, omega, sc.dt)[..., :2]  # one step of eq. (8) from heading `before`
        self._offsets = np.cumsum(moves, axis=1)  # (S, N_p, 2) positions at heading 0
        self._turned = turned
        self.uncertainty = self.propagation.propagate(self.sequences)  # (S, N_p)
        self._single_margin = self.margin.single(self.uncertainty)  # (S, N_p)
        self._normals = face_normals(settings.faces)
        self._symmetric = settings.faces % 2 == 0
        self._cos_half = math.cos(math.pi / settings.faces)
        # Reach bounds: no sequence moves a robot farther than `reach` within the horizon.
        self._reach = float(np.linalg.norm(self._offsets, axis=-1).max())
        u_max = self.uncertainty.max(axis=0)
        self._single_max = float(self.margin.single(u_max).max())
        self._pair_max = self.margin.pair(u_max, u_max)  # (N_p,) largest pair margin per step
        self._obstacle_rho = sc.obstacle_radii + robot.radius
        self._pair_rho = 2.0 * robot.radius
        self.group_solver: type = _GroupSearch
        if settings.solver == "milp":
            from baselines.milp import MILPGroupSearch  # cvxpy loads only when the MILP is asked for

            self.group_solver = MILPGroupSearch
        self.guide = None
        if settings.terminal_cost:
            inflation = settings.guide_inflation
            if inflation is None:
                # The n-gon's corners stick out of the disc by rho (1 / cos(pi / n) - 1).
                corner = float(np.max(self._obstacle_rho, initial=0.0)) * (1.0 / self._cos_half - 1.0)
                inflation = robot.radius + corner
            self.guide = GeodesicGuide(sc, inflation=inflation)

    @staticmethod
    def sequence_table(n_motions: int, horizon: int, blocking: int) -> np.ndarray:
        """Every switching sequence the engine chooses from, ``(S, N_p)``; row 0 spins throughout.

        All ``M^ceil(N_p / b)`` sequences, each motion held for ``b`` steps. Row 0 is the
        all-spin sequence (motion 0 everywhere), the recursive-feasibility plan. A subclass
        may offer a smaller table (the safety shield: one motion, then spinning).
        """
        blocks = -(-horizon // blocking)
        if n_motions**blocks > MAX_SEQUENCES:
            raise ValueError(
                f"horizon: {n_motions}^{blocks} = {n_motions**blocks} switching sequences per robot exceed "
                f"{MAX_SEQUENCES}; shorten the horizon or raise blocking (got horizon={horizon}, blocking={blocking})"
            )
        grid = np.indices((n_motions,) * blocks).reshape(blocks, -1).T  # (S, blocks)
        return np.repeat(grid, blocking, axis=1)[:, :horizon].astype(np.int64)

    # -- per-robot part -------------------------------------------------------------------

    def predict(self, poses: np.ndarray) -> np.ndarray:
        """Predicted positions of every sequence of every robot, ``(N, S, N_p, 2)``."""
        c, s = np.cos(poses[:, 2])[:, None, None], np.sin(poses[:, 2])[:, None, None]
        ox, oy = self._offsets[..., 0], self._offsets[..., 1]  # (S, N_p)
        out = np.empty((len(poses), *ox.shape, 2))
        # Written in place (no stack of two temporaries): the hot path of large teams.
        x, y, tmp = out[..., 0], out[..., 1], np.empty((len(poses), *ox.shape))
        np.add(poses[:, 0, None, None], np.multiply(c, ox, out=x), out=x)
        np.subtract(x, np.multiply(s, oy, out=tmp), out=x)
        np.add(poses[:, 1, None, None], np.multiply(s, ox, out=y), out=y)
        np.add(y, np.multiply(c, oy, out=tmp), out=y)
        return out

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
            near = (gap - self._reach) * self._cos_half - self._obstacle_rho < self._single_max + _PRUNE_TOL
            robots, obstacles = np.nonzero(near)
        else:
            robots, obstacles = np.divmod(np.arange(len(poses) * sc.n_obstacles), sc.n_obstacles)
        if len(robots) == 0:
            return feasible
        margins = polytope_margin(
            positions[robots],
            sc.obstacle_centers[obstacles][:, None, None, :],
            self._obstacle_rho[obstacles][:, None, None],
            self._normals,
        )  # (Q, S, N_p)
        ok = (margins >= self._single_margin).all(axis=-1)  # (Q, S)
        np.logical_and.at(feasible, robots, ok)
        return feasible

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
            near = gap * self._cos_half - self._pair_rho < self._pair_max + _PRUNE_TOL
            keep = near.any(axis=-1)
            i, j = i[keep], j[keep]
        return list(zip(i.tolist(), j.tolist(), strict=True))

    def pair_offset(self, a: np.ndarray | int, b: np.ndarray | int) -> np.ndarray | float:
        """State-dependent part of the pair constraint's right-hand side for robots ``a, b`` (m).

        0 for the MPCs; the barrier certificate (:mod:`baselines.cbf`) asks for
        ``(1 - gamma) h(x)`` of each pair here. Broadcasts like ``a`` and ``b``.
        """
        return 0.0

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
            offset: added to the margin (:meth:`pair_offset`), broadcasting against ``(..., N_p)``.

        Returns:
            ``(...)`` booleans: at every step each robot is outside the other's ``n``-gon.
        """
        margins = polytope_margin(positions_a, positions_b, self._pair_rho, self._normals)
        if not self._symmetric:
            margins = np.minimum(margins, polytope_margin(positions_b, positions_a, self._pair_rho, self._normals))
        return (margins >= self.margin.pair(uncertainty_a, uncertainty_b) + offset).all(axis=-1)

    # -- the integer program --------------------------------------------------------------

    def plan(self, poses: np.ndarray) -> Plan:
        """Exact joint optimum of the switching integer program at ``poses`` (``(N, 3)``).

        Returns:
            :class:`Plan` with ``motions`` ``(N, N_p)``, ``cost`` (the objective), ``status``
            (``"optimal"``, ``"time_limit"`` or ``"infeasible"``) and ``predicted``
            ``(N, N_p + 1, 3)``; ``info`` holds the sizes of the groups solved jointly, the
            branch-and-bound node count and the rounds of constraint generation.
        """
        poses = np.asarray(poses, dtype=np.float64)
        deadline = time.perf_counter() + self.settings.time_limit
        n = len(poses)
        positions = self.predict(poses)  # (N, S, N_p, 2)
        costs = self.sequence_costs(positions)  # (N, S)
        feasible = self.obstacle_feasible(poses, positions)  # (N, S)
        outcome = self.solve(positions, costs, feasible, deadline, "no obstacle-feasible sequence")
        if isinstance(outcome, Plan):
            return outcome
        choice, status, info = outcome
        robots = np.arange(n)
        predicted = np.empty((n, self.settings.horizon + 1, 3))
        predicted[:, 0] = poses
        predicted[:, 1:, :2] = positions[robots, choice]
        predicted[:, 1:, 2] = poses[:, 2, None] + self._turned[choice]
        cost = float(costs[robots, choice].sum())
        info["sequence_index"] = choice  # row of self.sequences chosen for each robot
        return Plan(self.sequences[choice], cost, status, predicted, info=info)

    def solve(
        self, positions: np.ndarray, costs: np.ndarray, feasible: np.ndarray, deadline: float, lonely: str
    ) -> tuple[np.ndarray, str, dict[str, Any]] | Plan:
        """The exact joint optimum of ``costs`` over the feasible sequences, with the pair constraints.

        The one search of the engine, for its own cost and for any subclass's (the shield, the
        barrier certificates): decoupling, then lazy constraint generation over the coupled groups.

        Args:
            positions, costs, feasible: ``(N, S, N_p, 2)``, ``(N, S)``, ``(N, S)`` tables.
            deadline: ``time.perf_counter`` seconds.
            lonely: the reason given when a robot has no feasible sequence at all.

        Returns:
            ``(row of self.sequences per robot, status, info)``, or the fallback :class:`Plan`.
        """
        alone = np.flatnonzero(~feasible.any(axis=1))
        if len(alone):
            return self._infeasible(len(positions), f"robot {int(alone[0])}: {lonely}")
        pairs = np.array(self.coupled_pairs(positions, feasible), dtype=np.int64).reshape(-1, 2)
        choice = np.argmin(np.where(feasible, costs, np.inf), axis=1)
        outcome = self._generate_constraints(pairs, choice, positions, costs, feasible, deadline)
        if isinstance(outcome, Plan):
            return outcome
        return (choice, *outcome)

    def _generate_constraints(
        self,
        pairs: np.ndarray,
        choice: np.ndarray,
        positions: np.ndarray,
        costs: np.ndarray,
        feasible: np.ndarray,
        deadline: float,
    ) -> Plan | tuple[str, dict[str, Any]]:
        """Lazy constraint generation over the coupled ``pairs``, updating ``choice`` in place.

        Solve with the pair constraints found violated so far, add the violated ones, repeat. A
        relaxation's optimum that keeps every constraint is the optimum, and the components of
        the violated pairs stay far smaller than the groups of robots that merely could meet.

        Returns:
            ``(status, info)`` once every pair constraint holds, or the fallback :class:`Plan`
            when a group has no joint feasible plan (or none within the time limit).
        """
        n = len(choice)
        active = np.zeros(len(pairs), dtype=bool)
        status, nodes, sizes, rounds = "optimal", 0, [], 0
        while True:
            ca, cb = choice[pairs[:, 0]], choice[pairs[:, 1]]
            offset = np.reshape(self.pair_offset(pairs[:, 0], pairs[:, 1]), (-1, 1))
            ok = self.pair_feasible(
                positions[pairs[:, 0], ca],
                self.uncertainty[ca],
                positions[pairs[:, 1], cb],
                self.uncertainty[cb],
                offset if len(pairs) else 0.0,
            )
            if ok.all():
                return status, {"groups": sizes, "nodes": nodes, "rounds": rounds}
            rounds += 1
            touched = set(pairs[~ok].ravel().tolist())
            active |= ~ok
            for group in _components(n, pairs[active]):
                if len(group) == 1 or not touched.intersection(group):
                    continue
                members = set(group)
                edges = [(i, j) for i, j in pairs[active].tolist() if i in members]
                search = self.group_solver(self, group, edges, positions, costs, feasible)
                picked, timed_out = search.run(deadline)
                nodes += search.nodes
                sizes.append(len(group))
                if picked is None:
                    reason = "time limit before any feasible plan" if timed_out else "no joint feasible plan"
                    return self._infeasible(
                        n, f"robots {sorted(group)}: {reason}", status="timeout" if timed_out else "infeasible"
                    )
                if timed_out:
                    status = "time_limit"
                choice[group] = picked

    def _infeasible(self, n: int, reason: str, status: str = "infeasible") -> Plan:
        return Plan.fallback(n, self.settings.horizon, status=status, reason=reason)


class _GroupSearch:
    """Depth-first branch-and-bound with forward checking over one coupled group.

    A domain is a boolean mask over a robot's feasible sequences sorted by cost, so its
    cheapest survivor is the first ``True``. The pair check of one candidate against all of a
    neighbour's candidates is computed once per step and reused by every node.

    Args:
        engine: the controller (pair check and uncertainty table).
        group: the robots of the group.
        edges: their coupled pairs ``(i, j)``.
        positions, costs, feasible: the engine's ``(N, S, N_p, 2)``, ``(N, S)``, ``(N, S)`` tables.

    Attributes:
        nodes: nodes expanded so far.
        best_cost: objective of the incumbent (``inf`` while there is none).
        best: the incumbent, robot -> position in its sorted candidate list.
    """

    def __init__(
        self,
        engine: SwitchingMPC,
        group: Sequence[int],
        edges: Sequence[tuple[int, int]],
        positions: np.ndarray,
        costs: np.ndarray,
        feasible: np.ndarray,
    ) -> None:
        self.engine, self.group, self.edges = engine, list(group), list(edges)
        neighbours: dict[int, set[int]] = {r: set() for r in group}
        for a, b in edges:
            neighbours[a].add(b)
            neighbours[b].add(a)
        # Most constrained first: its pair checks prune the largest candidate lists early. Among
        # equals, the widest spread of costs first: the bound cuts its list soonest, while a robot
        # whose sequences all cost about the same (one nearly parked) is best left to the last two
        # levels, which are searched a block at a time.
        spread = {r: float(np.ptp(costs[r, feasible[r]])) if feasible[r].any() else 0.0 for r in group}
        self.order = sorted(group, key=lambda r: (-len(neighbours[r]), -spread[r], r))
        self.later = [[q for q in self.order[k + 1 :] if q in neighbours[r]] for k, r in enumerate(self.order)]
        self.cand, self.sorted_cost, self.sorted_pos, self.sorted_unc = {}, {}, {}, {}
        self.sorted_proj: dict[int, np.ndarray] = {}
        self.sorted_xy: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for r in group:
            idx = np.flatnonzero(feasible[r])
            idx = idx[np.argsort(costs[r, idx], kind="stable")]
            self.cand[r], self.sorted_cost[r] = idx, costs[r, idx]
            self.sorted_pos[r], self.sorted_unc[r] = positions[r, idx], engine.uncertainty[idx]
            # Face projections h_f . p once per candidate: a pair check is then a subtraction and a max.
            self.sorted_proj[r] = self.sorted_pos[r] @ engine._normals.T  # (S_r, N_p, n)
            self.sorted_xy[r] = (self.sorted_pos[r][..., 0].copy(), self.sorted_pos[r][..., 1].copy())
        # (r, q) -> (pair table over the sorted candidates, which of its rows are computed)
        self._tables: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self.best_cost = math.inf
        self.best: dict[int, int] = {}
        self.nodes = 0
        self._deadline = math.inf

    def row(self, r: int, pos: int, q: int) -> np.ndarray:
        """Which candidates of ``q`` are pair-feasible with candidate ``pos`` of ``r``."""
        return self.rows(r, np.array([pos]), q, len(self.cand[q]))[0]

    def rows(self, r: int, pos: np.ndarray, q: int, width: int) -> np.ndarray:
        """:meth:`row` for several candidates ``pos`` of ``r``, over the ``width`` cheapest of ``q``: ``(A, width)``.

        The pair table of ``(r, q)`` is filled lazily and kept for the step, each row as wide as
        asked so far; the rows missing from one call go through one vectorised check (the
        per-call overhead, not the arithmetic, is what a single row costs).
        """
        table = self._tables.get((r, q))
        if table is None:
            table = (np.zeros((len(self.cand[r]), len(self.cand[q])), dtype=bool), np.zeros(len(self.cand[r]), int))
            self._tables[r, q] = table
        values, done = table
        missing = pos[done[pos] < width]
        for start in range(0, len(missing), _ROW_BATCH):
            chunk = missing[start : start + _ROW_BATCH]
            values[chunk, :width] = self._pair_rows(r, chunk, q, width)
            done[chunk] = width
        return values[pos, :width]

    def _pair_rows(self, r: int, pos: np.ndarray, q: int, width: int) -> np.ndarray:
        """The pair constraint of eq. (10) between candidates ``pos`` of ``r`` and the ``width`` first of ``q``.

        The ``n``-gon lies between its inscribed disc (radius ``rho``) and its circumscribed one
        (``rho / cos(pi / n)``), so ``max_f h_f . d`` lies in ``[|d| cos(pi / n), |d|]`` for the
        offset ``d = p_q - p_r``: the distance decides most (candidate, step) entries, and only
        the band in between needs the face projections. The slack keeps rounding out of the
        shortcut: the result is the face test's.
        """
        engine = self.engine
        xq, yq = self.sorted_xy[q]
        xr, yr = self.sorted_xy[r]
        dx = xq[None, :width] - xr[pos][:, None]  # (A, width, N_p)
        dy = yq[None, :width] - yr[pos][:, None]
        distance = np.sqrt(dx * dx + dy * dy)
        need = (
            engine.margin.pair(self.sorted_unc[q][None, :width], self.sorted_unc[r][pos][:, None])
            + engine._pair_rho
            + engine.pair_offset(q, r)
        )
        need = np.broadcast_to(need, distance.shape)
        ok = distance * engine._cos_half >= need + _PRUNE_TOL
        band = ~ok & (distance >= need - _PRUNE_TOL)
        if band.any():
            a_idx, s_idx, k_idx = np.nonzero(band)
            diff = self.sorted_proj[q][s_idx, k_idx] - self.sorted_proj[r][pos[a_idx], k_idx]  # (B, n)
            margins = diff.max(axis=-1)
            if not engine._symmetric:
                margins = np.minimum(margins, -diff.min(axis=-1))
            ok[a_idx, s_idx, k_idx] = margins >= need[a_idx, s_idx, k_idx]
        return ok.all(axis=-1)

    def run(self, deadline: float) -> tuple[np.ndarray | None, bool]:
        """Search until done or ``deadline`` (``time.perf_counter`` seconds).

        Returns:
            ``(sequence index per member of the group or None, whether the budget ran out)``.
        """
        self._deadline = deadline
        cand = self.cand
        # The all-spin plan (sequence 0) is the first incumbent, so a time limit still has a plan.
        spin = {r: int(np.flatnonzero(cand[r] == 0)[0]) for r in self.group if cand[r].size and np.any(cand[r] == 0)}
        if len(spin) == len(self.group) and all(self.row(a, spin[a], b)[spin[b]] for a, b in self.edges):
            self.best_cost = float(sum(self.sorted_cost[r][spin[r]] for r in self.group))
            self.best = dict(spin)
        timed_out = False
        domains = {r: np.ones(len(cand[r]), dtype=bool) for r in self.group}
        try:
            self._search(0, domains, {r: 0 for r in self.group}, 0.0, {})
        except _TimeLimit:
            timed_out = True
        if not self.best:
            return None, timed_out
        return np.array([cand[r][self.best[r]] for r in self.group], dtype=np.int64), timed_out

    def _search(
        self, level: int, domains: dict[int, np.ndarray], first: dict[int, int], partial: float, chosen: dict[int, int]
    ) -> None:
        """Expand the candidates of robot ``order[level]`` in increasing cost."""
        if level == len(self.order) - 2:
            self._search_last_two(domains, first, partial, chosen)
            return
        r = self.order[level]
        rest = self.order[level + 1 :]
        rest_bound = sum(float(self.sorted_cost[q][first[q]]) for q in rest)
        c_r = self.sorted_cost[r]
        for pos in np.flatnonzero(domains[r]).tolist():
            here = partial + float(c_r[pos])
            if here + rest_bound >= self.best_cost:
                return  # candidates come in increasing cost: the rest of the level is no better
            self.nodes += 1
            if time.perf_counter() > self._deadline:
                raise _TimeLimit
            checked = self._forward_check(level, r, pos, domains, first)
            if checked is None:
                continue  # a neighbour lost every candidate
            new_domains, new_first = checked
            bound = here + sum(float(self.sorted_cost[q][new_first[q]]) for q in rest)
            if bound >= self.best_cost:
                continue
            chosen[r] = pos
            if not rest:
                self.best_cost, self.best = here, dict(chosen)
                return
            self._search(level + 1, new_domains, new_first, here, chosen)

    def _search_last_two(
        self, domains: dict[int, np.ndarray], first: dict[int, int], partial: float, chosen: dict[int, int]
    ) -> None:
        """The last two levels, a block of candidates at a time: the incumbent of expanding them node by node.

        Node by node, each candidate ``s`` of ``r`` (in increasing cost, while the bound is below the
        incumbent) takes its cheapest compatible candidate ``t*(s)`` of ``q``, and the first ``s``
        with the least ``(partial + c_r(s)) + c_q(t*(s))`` below the incumbent wins. Here a block of
        ``s`` gets its pair rows in one call, over the candidates of ``q`` cheap enough to beat the
        incumbent only (the rest cannot: costs are sorted), and the first argmin picks that same
        ``s`` with the same sums; the incumbent then cuts the next block.
        """
        r, q = self.order[-2], self.order[-1]
        c_r, c_q = self.sorted_cost[r], self.sorted_cost[q]
        coupled = q in self.later[-2]
        pos = np.flatnonzero(domains[r])
        here = partial + c_r[pos]  # increasing, like c_r
        for start in range(0, len(pos), _BLOCK):
            block, h = pos[start : start + _BLOCK], here[start : start + _BLOCK]
            bounded = h + float(c_q[first[q]]) < self.best_cost
            if not bounded[0]:
                return  # the later blocks cost more still
            block, h = block[bounded], h[bounded]
            self.nodes += len(block)
            if time.perf_counter() > self._deadline:
                raise _TimeLimit
            # Candidates t of q with h[0] + c_q(t) >= incumbent cannot improve it for any s here.
            slack = _PRUNE_TOL * (1.0 + abs(self.best_cost))
            width = int(np.searchsorted(c_q, self.best_cost - h[0] + slack, side="right"))
            if width == 0:
                return  # no candidate of q is cheap enough, for this block or any later one
            survivors = np.broadcast_to(domains[q][:width], (len(block), width))
            if coupled:
                survivors = survivors & self.rows(r, block, q, width)  # (A, width)
            pick = survivors.argmax(axis=1)
            total = np.where(survivors[np.arange(len(block)), pick], h + c_q[pick], np.inf)
            best = int(np.argmin(total))
            if total[best] < self.best_cost:
                chosen[r], chosen[q] = int(block[best]), int(pick[best])
                self.best_cost, self.best = float(total[best]), dict(chosen)

    def _forward_check(
        self, level: int, r: int, pos: int, domains: dict[int, np.ndarray], first: dict[int, int]
    ) -> tuple[dict[int, np.ndarray], dict[int, int]] | None:
        """Domains and cheapest survivors of the later neighbours once ``r`` takes ``pos``; ``None`` on a wipe-out."""
        if not self.later[level]:
            return domains, first
        new_domains, new_first = dict(domains), dict(first)
        for q in self.later[level]:
            dq = domains[q] & self.row(r, pos, q)
            k = int(dq.argmax())
            if not dq[k]:
                return None
            new_domains[q], new_first[q] = dq, k
        return new_domains, new_first


class NominalMPC(SwitchingMPC):
    """Nominal switching MPC, section 3.1: cost (9), untightened polytopes (10)."""

    name = "nominal"
    settings_class = SwitchingSettings

    def strategies(self, scenario: Scenario, settings: SwitchingSettings) -> tuple[Propagation, StageCost, Margin]:
        """No uncertainty, cost (9), no tightening."""
        return Propagation(), StageCost(), Margin()


class RobustMPC(SwitchingMPC):
    """Robust switching MPC, section 3.2: error ball (11)-(12), worst-case cost (13), tightening (14).

    ``D_M`` per motion comes from the scenario's disturbance
    (:meth:`~swarm_env.dynamics.Disturbance.displacement_bound`) unless ``disturbance_bound``
    is given.
    """

    name = "robust"
    settings_class = RobustSettings

    def strategies(self, scenario: Scenario, settings: RobustSettings) -> tuple[Propagation, StageCost, Margin]:
        """Error ball radius ``R_t`` (12), worst-case cost (13), tightening by ``R_t`` (14).

        ``cost="nominal"`` swaps (13) for (9) and ``tightening=False`` swaps (14) for (10): the
        two halves of the robust design, each alone, for the ablation.
        """
        self.disturbance_bound = _per_motion("disturbance_bound", settings.disturbance_bound, scenario, 1)
        cost = WorstCaseCost() if settings.cost == "worst_case" else StageCost()
        margin = BallMargin() if settings.tightening else Margin()
        return BallPropagation(self.disturbance_bound), cost, margin


class StochasticMPC(SwitchingMPC):
    """Stochastic switching MPC, section 3.3: variance (15), expected cost (16), chance constraints (18)-(19).

    ``Sigma_D`` per motion comes from the scenario's disturbance
    (:meth:`~swarm_env.dynamics.Disturbance.variance`) unless ``variance`` is given.
    """

    name = "stochastic"
    settings_class = StochasticSettings

    def strategies(self, scenario: Scenario, settings: StochasticSettings) -> tuple[Propagation, StageCost, Margin]:
        """Variance (15), expected cost (16), chance constraints (18)-(19)."""
        self.variance = _per_motion("variance", settings.variance, scenario, 2)
        return (
            VariancePropagation(self.variance, settings.initial_variance),
            ExpectedCost(),
            ChanceMargin(settings.epsilon, settings.quantile),
        )
