"""The exact joint optimum of a :class:`~baselines.problem.SwitchingProblem`: :func:`solve`.

One search for every controller on the switching engine (the MPCs, the shield, the barrier
certificates), for whatever cost table and feasibility it hands in:

1. **Decoupling.** Robots with no feasible sequence end the search (the caller's fallback);
   the coupled pairs (by default :meth:`SwitchingProblem.coupled_pairs`) make a graph whose
   connected components are solved independently (:func:`components`), a lone robot by one
   ``argmin``.
2. **Lazy constraint generation.** Solve with the pair constraints found violated so far, add
   the violated ones, repeat. A relaxation's optimum that keeps every constraint is the
   optimum, and the components of the violated pairs stay far smaller than the groups of robots
   that merely could meet.
3. **Coupled groups** go to a group solver: the branch-and-bound
   :class:`baselines.branch_and_bound.GroupSearch` (``solver = "enumeration"``), or the same
   program as a MILP, :class:`baselines.milp.MILPGroupSearch` (``solver = "milp"``, cvxpy +
   HiGHS, two to three orders of magnitude slower per step), or any class with their
   constructor and :meth:`GroupSolver.run`.

**The budget.** A step may spend ``node_limit`` nodes over all its groups and rounds: a count,
so the plan does not depend on how loaded the machine is. The wall-clock ``deadline`` is a
guard only (:attr:`baselines.settings.SwitchingSettings.time_limit`). Either one, when hit,
ends the search with the best plan found so far, and the status names it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from baselines.branch_and_bound import GroupSearch
from baselines.problem import SwitchingProblem


class GroupSolver(Protocol):
    """What :func:`solve` asks of a coupled-group solver.

    It is built as ``cls(problem, group, edges, positions, costs, feasible, pair_offsets)`` (the
    arguments of :class:`~baselines.branch_and_bound.GroupSearch`) for each coupled group.
    """

    nodes: int
    """Search nodes spent (reported in the plan's ``info``, counted against the node budget)."""

    def run(self, deadline: float, node_limit: float) -> tuple[np.ndarray | None, str | None]:
        """Search within ``node_limit`` nodes and until ``deadline`` (``time.perf_counter`` seconds).

        Returns:
            The pair ``(picked, limit)``, ``picked`` the row of ``problem.sequences`` per member of the group
            (``None`` without a plan), ``limit`` the budget that ended the search (``None``,
            ``"node_limit"`` or ``"time_limit"``).
        """
        ...


#: A group solver class (or any callable with its constructor's signature).
GroupSolverFactory = Callable[..., GroupSolver]


@dataclass
class Solution:
    """What :func:`solve` found.

    Attributes:
        choice: ``(N,)`` row of ``problem.sequences`` per robot; ``None`` when there is no plan.
        status: ``"optimal"``; ``"node_limit"`` or ``"time_limit"`` (that budget ran out: the best
            plan found); ``"infeasible"``; ``"out_of_nodes"`` or ``"timeout"`` (that budget ran out
            before any joint feasible plan).
        info: ``groups`` (sizes of the groups solved jointly), ``nodes`` and ``rounds`` (of
            constraint generation); without a plan, the ``reason``.
    """

    choice: np.ndarray | None
    status: str
    info: dict[str, Any] = field(default_factory=dict)


#: Status and reason of a group without a plan, by the limit that ended its search.
_UNSOLVED = {
    None: ("infeasible", "no joint feasible plan"),
    "node_limit": ("out_of_nodes", "node limit before any feasible plan"),
    "time_limit": ("timeout", "time limit before any feasible plan"),
}


def components(n: int, edges: np.ndarray) -> list[list[int]]:
    """Connected components of the coupling graph on ``n`` robots, ``edges`` ``(E, 2)``.

    Groups come in the order of their smallest member, members in increasing order, so the
    groups are solved (and the node budget spent) in a fixed order.
    """
    graph = csr_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    _, first = np.unique(labels, return_index=True)
    return [np.flatnonzero(labels == labels[k]).tolist() for k in np.sort(first)]


def solve(
    problem: SwitchingProblem,
    positions: np.ndarray,
    costs: np.ndarray,
    feasible: np.ndarray,
    deadline: float,
    *,
    node_limit: float = math.inf,
    group_solver: GroupSolverFactory = GroupSearch,
    pairs: Sequence[tuple[int, int]] | None = None,
    pair_offsets: np.ndarray | None = None,
    infeasible_reason: str = "no obstacle-feasible sequence",
) -> Solution:
    """The exact joint optimum of ``costs`` over the ``feasible`` sequences, with the pair constraints.

    Args:
        problem: the program (sequence table, uncertainty, pair geometry and margins).
        positions, costs, feasible: the step's ``(N, S, N_p, 2)``, ``(N, S)``, ``(N, S)`` tables.
        deadline: ``time.perf_counter`` seconds: the wall-clock guard.
        node_limit: search nodes the step may spend over all its groups (``inf``: no limit).
        group_solver: the solver of one coupled group.
        pairs: the robot pairs ``(i, j)`` whose pair constraints may bind; ``None``:
            :meth:`SwitchingProblem.coupled_pairs`.
        pair_offsets: ``(N, N)``: entry ``(a, b)`` is added to the margin of the pair
            constraint of robots ``a, b`` (the barrier certificate's ``(1 - gamma) h(x)``);
            ``None``: no offset.
        infeasible_reason: the reason given when a robot has no feasible sequence at all.

    Returns:
        The :class:`Solution`: a row of ``problem.sequences`` per robot once every pair
        constraint holds, or no choice (with the reason) when a robot or a group has no
        feasible plan, or none within the deadline.
    """
    n = len(positions)
    alone = np.flatnonzero(~feasible.any(axis=1))
    if len(alone):
        return Solution(None, "infeasible", {"reason": f"robot {int(alone[0])}: {infeasible_reason}"})
    if pairs is None:
        pairs = problem.coupled_pairs(positions, feasible)
    edges = np.array(pairs, dtype=np.int64).reshape(-1, 2)
    choice = np.argmin(np.where(feasible, costs, np.inf), axis=1)
    active = np.zeros(len(edges), dtype=bool)
    status, nodes, sizes, rounds = "optimal", 0, [], 0
    while True:
        ca, cb = choice[edges[:, 0]], choice[edges[:, 1]]
        offset = 0.0 if pair_offsets is None or not len(edges) else pair_offsets[edges[:, 0], edges[:, 1]][:, None]
        unc_a, unc_b = problem.uncertainty[ca], problem.uncertainty[cb]
        ok = problem.pair_feasible(positions[edges[:, 0], ca], unc_a, positions[edges[:, 1], cb], unc_b, offset)
        if ok.all():
            return Solution(choice, status, {"groups": sizes, "nodes": nodes, "rounds": rounds})
        rounds += 1
        touched = set(edges[~ok].ravel().tolist())
        active |= ~ok
        for group in components(n, edges[active]):
            if len(group) == 1 or not touched.intersection(group):
                continue
            members = set(group)
            group_edges = [(i, j) for i, j in edges[active].tolist() if i in members]
            search = group_solver(problem, group, group_edges, positions, costs, feasible, pair_offsets)
            picked, limit = search.run(deadline, node_limit - nodes)
            nodes += search.nodes
            sizes.append(len(group))
            if picked is None:
                status, reason = _UNSOLVED[limit]
                return Solution(None, status, {"reason": f"robots {sorted(group)}: {reason}", "nodes": nodes})
            if limit is not None and status == "optimal":
                status = limit  # the first limit hit names the step: what ended its search first
            choice[group] = picked
