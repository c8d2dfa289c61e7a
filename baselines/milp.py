"""The switching integer program as a MILP in cvxpy + HiGHS: ``--solver milp`` (SPEC section 12).

The same program :class:`baselines.branch_and_bound.GroupSearch` solves by branch-and-bound,
over one coupled group of robots at a time (the lazy constraint generation of
:func:`baselines.search.solve` calls it in its place):

- **one-hot selection** ``x_r in {0, 1}^{S_r}``, ``sum x_r = 1``, over robot ``r``'s
  obstacle-feasible enumerated sequences (obstacle constraints and the stage costs are
  properties of a sequence, so they enter as the candidate list and the objective
  ``sum_r c_r . x_r``, exactly);
- **big-M face binaries** ``z_{ab,k,f}`` for each coupled pair ``(a, b)`` and prediction step
  ``k``: ``sum_f z >= 1`` and ``h_f . (p_a(k) - p_b(k)) >= rho + m_ab(k) - M (1 - z)``, with
  ``h_f . p_r(k)`` linear in ``x_r`` (a table lookup) and ``M`` the tightest big-M of each
  row (from the extreme projections of the two candidate lists). An odd ``n`` adds the
  other direction, as the engine's pair convention does.
- the margin ``m_ab(k)``: additive margins (nominal, robust: ``R_t^a + R_t^b``) are linear in
  ``x``; the chance margin ``f(eps) sqrt(Sigma_a + Sigma_b)`` is not, so its rows are split by
  the uncertainty levels of the two robots (``Sigma(k)`` takes few values per step), each
  row switched off by big-M unless both robots sit at those levels.

**The extension point.** A constraint the enumeration cannot express (a shared resource, a
coupling over robots' motions, a bound on the number of moving robots, ...) goes in
:meth:`MILPGroupSearch.extra_constraints`: subclass, return cvxpy constraints on the selection
variables (``x[r] @ table`` is any per-sequence quantity of robot ``r``), and set the
controller's ``group_solver`` to the subclass (or pass it to :func:`baselines.search.solve`).
Note that the search only builds a group's MILP for robots whose pair constraints the
unconstrained choice violated; a constraint coupling robots the search does not group needs the
whole team in one group (``prune=False`` and one :func:`solve_joint` call).
"""

from __future__ import annotations

import functools
import math
import os
import sys
import time
from collections.abc import Sequence
from typing import Any

import cvxpy as cp
import numpy as np

from baselines.problem import SwitchingProblem
from baselines.search import components

#: Tightening of the pair rows (m), above HiGHS' feasibility tolerance: a MILP solution
#: always passes the engine's own pair check.
ROW_TOLERANCE = 1e-6
#: HiGHS options: the exact optimum (no relative gap), no banner.
HIGHS_OPTIONS: dict[str, Any] = {
    "output_flag": False,
    "mip_rel_gap": 0.0,
    "mip_abs_gap": 1e-10,
    "mip_feasibility_tolerance": 1e-9,
}


@functools.cache
def silence_banner() -> None:
    """Create the process's first HiGHS solver with stdout closed: HiGHS prints its banner then, once.

    ``verbose=False`` and ``output_flag`` silence the solves but not that banner (highspy 1.16).
    """
    import highspy

    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            highspy.Highs()
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def _is_additive(problem: SwitchingProblem) -> bool:
    """Whether the pair margin splits as ``m(u_a, u_b) = m(u_a, 0) + m(0, u_b)`` on the problem's table."""
    u, margin = problem.uncertainty, problem.margin
    zero = np.zeros_like(u)
    return bool(np.allclose(margin.pair(u, u[::-1]), margin.pair(u, zero) + margin.pair(zero, u[::-1])))


class MILPGroupSearch:
    """One coupled group's joint optimum as a MILP (a :class:`baselines.search.GroupSolver`).

    Args:
        problem: the program (pair geometry, margins and uncertainty table).
        group: the robots of the group.
        edges: their coupled pairs ``(i, j)``.
        positions, costs, feasible: the step's ``(N, S, N_p, 2)``, ``(N, S)``, ``(N, S)`` tables.
        pair_offsets: ``(N, N)`` state-dependent right-hand sides of the pair constraints, or ``None``.

    Attributes:
        nodes: HiGHS' branch-and-bound node count (``mip_node_count``), what ``node_limit`` counts.
        model: the last :class:`cvxpy.Problem` built.
    """

    def __init__(
        self,
        problem: SwitchingProblem,
        group: Sequence[int],
        edges: Sequence[tuple[int, int]],
        positions: np.ndarray,
        costs: np.ndarray,
        feasible: np.ndarray,
        pair_offsets: np.ndarray | None = None,
    ) -> None:
        self.problem, self.group, self.edges = problem, list(group), list(edges)
        self.positions = positions
        self.pair_offsets = pair_offsets
        self.cand = {r: np.flatnonzero(feasible[r]) for r in group}
        self.cost = {r: costs[r, self.cand[r]] for r in group}
        self.proj = {r: positions[r, self.cand[r]] @ problem.normals.T for r in group}  # (S_r, N_p, n)
        self.unc = {r: problem.uncertainty[self.cand[r]] for r in group}  # (S_r, N_p)
        self.additive = _is_additive(problem)
        self.nodes = 0
        self.model: cp.Problem | None = None

    def extra_constraints(self, x: dict[int, cp.Variable]) -> list[cp.Constraint]:
        """Constraints a user adds to the program (none here): override in a subclass.

        Args:
            x: robot -> its one-hot selection over ``self.cand[robot]`` (sequence indices of
                ``problem.sequences``).
        """
        return []

    def build(self) -> tuple[cp.Problem, dict[int, cp.Variable]]:
        """The group's MILP and its selection variables."""
        x = {r: cp.Variable(len(self.cand[r]), boolean=True, name=f"x{r}") for r in self.group}
        constraints = [cp.sum(x[r]) == 1 for r in self.group]
        for a, b in self.edges:
            constraints += self._pair_rows(a, b, x)
            if not self.problem.symmetric:
                constraints += self._pair_rows(b, a, x)
        constraints += self.extra_constraints(x)
        objective = cp.Minimize(cp.sum([self.cost[r] @ x[r] for r in self.group]))
        return cp.Problem(objective, constraints), x

    def _pair_rows(self, a: int, b: int, x: dict[int, cp.Variable]) -> list[cp.Constraint]:
        """``p_a(k)`` outside the ``n``-gon around ``p_b(k)`` at every step: big-M face binaries."""
        problem = self.problem
        n_p, n = self.proj[a].shape[1:]
        base = problem.pair_rho + self.offset(a, b) + ROW_TOLERANCE
        pa = self.proj[a].reshape(len(self.cand[a]), -1).T  # (N_p n, S_a)
        pb = self.proj[b].reshape(len(self.cand[b]), -1).T
        z = cp.Variable(n_p * n, boolean=True)
        rows = [cp.sum(cp.reshape(z, (n_p, n), order="C"), axis=1) >= 1]
        spread = pa.min(axis=1) - pb.max(axis=1)  # smallest left-hand side of each row
        if self.additive:
            zero_a, zero_b = np.zeros_like(self.unc[a]), np.zeros_like(self.unc[b])
            ga = np.repeat(problem.margin.pair(self.unc[a], zero_a).T, n, axis=0)  # (N_p n, S_a)
            gb = np.repeat(problem.margin.pair(zero_b, self.unc[b]).T, n, axis=0)
            big = np.maximum(base + ga.max(axis=1) + gb.max(axis=1) - spread, 0.0) + 1.0
            rows.append((pa - ga) @ x[a] - (pb + gb) @ x[b] >= base - cp.multiply(big, 1 - z))
            return rows
        for k in range(n_p):
            rows += self._level_rows(a, b, k, x, z[k * n : (k + 1) * n], base, spread[k * n : (k + 1) * n])
        return rows

    def _level_rows(
        self, a: int, b: int, k: int, x: dict[int, cp.Variable], z: Any, base: float, spread: np.ndarray
    ) -> list[cp.Constraint]:
        """Step ``k`` of a non-additive margin: one row block per pair of uncertainty levels."""
        margin = self.problem.margin
        levels_a, at_a = np.unique(self.unc[a][:, k], return_inverse=True)
        levels_b, at_b = np.unique(self.unc[b][:, k], return_inverse=True)
        lhs = self.proj[a][:, k, :].T @ x[a] - self.proj[b][:, k, :].T @ x[b]  # (n,)
        top = float(margin.pair(levels_a.max(), levels_b.max()))
        big = np.maximum(base + top - spread, 0.0) + 1.0
        rows = []
        for la, ua in enumerate(levels_a):
            ya = cp.sum(x[a][np.flatnonzero(at_a == la)])
            for lb, ub in enumerate(levels_b):
                yb = cp.sum(x[b][np.flatnonzero(at_b == lb)])
                need = base + float(margin.pair(ua, ub))
                rows.append(lhs >= need - cp.multiply(big, 1 - z) - big * (2 - ya - yb))
        return rows

    def run(self, deadline: float, node_limit: float) -> tuple[np.ndarray | None, str | None]:
        """Solve within ``node_limit`` HiGHS nodes and ``deadline`` (``time.perf_counter`` seconds).

        HiGHS' branch-and-bound is deterministic, so its node limit, like the engine's, gives the
        same plan on any machine; the deadline is its wall-clock guard.

        Returns:
            The pair ``(picked, limit)``, ``picked`` the sequence index per member of the group
            (``None`` without a plan), ``limit`` the budget that ended the search (``None``,
            ``"node_limit"`` or ``"time_limit"``).

        Raises:
            RuntimeError: HiGHS returned a selection that fails the engine's own pair check
                (a tolerance problem, never silently applied; the controller spins).
        """
        silence_banner()
        model, x = self.build()
        self.model = model
        options = dict(HIGHS_OPTIONS)
        if math.isfinite(deadline):
            options["time_limit"] = max(deadline - time.perf_counter(), 1e-3)
        if math.isfinite(node_limit):
            options["mip_max_nodes"] = max(int(node_limit), 0)
        model.solve(solver=cp.HIGHS, verbose=False, **options)
        info = model.solver_stats.extra_stats if model.solver_stats is not None else None
        self.nodes = int(getattr(info, "mip_node_count", 0) or 0)
        limit = None
        if model.status not in (cp.OPTIMAL, cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            limit = "node_limit" if self.nodes >= node_limit else "time_limit"
        if model.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE) or x[self.group[0]].value is None:
            return None, limit
        picked = np.array([self.cand[r][int(np.argmax(x[r].value))] for r in self.group], dtype=np.int64)
        self._verify(dict(zip(self.group, picked.tolist(), strict=True)))
        return picked, limit

    def offset(self, a: int, b: int) -> float:
        """The state-dependent right-hand side of the pair constraint of robots ``a, b`` (m)."""
        return 0.0 if self.pair_offsets is None else float(self.pair_offsets[a, b])

    def _verify(self, choice: dict[int, int]) -> None:
        problem = self.problem
        for a, b in self.edges:
            sa, sb = choice[a], choice[b]
            ok = problem.pair_feasible(
                self.positions[a, sa],
                problem.uncertainty[sa],
                self.positions[b, sb],
                problem.uncertainty[sb],
                self.offset(a, b),
            )
            if not ok:
                raise RuntimeError(f"milp: robots {a}, {b}: the HiGHS selection fails the engine's pair check")


def solve_joint(problem: SwitchingProblem, poses: np.ndarray) -> float:
    """The whole joint program at ``poses`` as MILPs, every coupled pair at once (no lazy rounds).

    The peer of the lazy constraint generation of :func:`baselines.search.solve`
    (``benchmarks/mpc_solve_time.py``): one MILP per connected component of the coupled pairs,
    lone robots by one ``argmin``.

    Returns:
        The objective (``inf`` when a group has no joint feasible plan).
    """
    positions = problem.predict(poses)
    costs = problem.sequence_costs(positions)
    feasible = problem.obstacle_feasible(poses, positions)
    if not feasible.any(axis=1).all():
        return math.inf
    pairs = np.array(problem.coupled_pairs(positions, feasible), dtype=np.int64).reshape(-1, 2)
    choice = np.argmin(np.where(feasible, costs, np.inf), axis=1)
    for group in components(len(poses), pairs):
        if len(group) == 1:
            continue
        members = set(group)
        edges = [(i, j) for i, j in pairs.tolist() if i in members]
        picked, _ = MILPGroupSearch(problem, group, edges, positions, costs, feasible).run(math.inf, math.inf)
        if picked is None:
            return math.inf
        choice[group] = picked
    return float(costs[np.arange(len(poses)), choice].sum())
