"""Depth-first branch-and-bound over one coupled group of robots: :class:`GroupSearch`.

The exact group solver of :func:`baselines.search.solve`. Each robot's feasible sequences are
sorted by cost, with forward checking: choosing a sequence for one robot filters the candidate
lists of its coupled neighbours in one vectorised pair check, and the bound is the partial cost
plus the cheapest surviving candidate of every robot still to assign. Nodes are expanded in
increasing cost, so a node whose bound reaches the incumbent ends its whole level. Robots are
ordered most coupled first, then widest cost spread first: a robot whose sequences all cost
about the same (one nearly parked) prunes nothing as an early level. The last two levels are
searched a block of candidates at a time, each block one vectorised pair check over the other
robot's candidates cheap enough to beat the incumbent; pair-table rows are computed once per step.

A node is one candidate of one robot expanded (in the last two levels, each candidate of the
block), in an order fixed by the costs alone, so ``node_limit`` nodes end the search at the same
incumbent on any machine.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from baselines.problem import PRUNE_TOL, SwitchingProblem

#: Pair-table rows checked per vectorised call (bounds the temporaries to a few MB).
_ROW_BATCH = 64
#: Candidates of the second-to-last robot of a group search expanded per vectorised block.
_BLOCK = 16


class _BudgetSpent(Exception):
    """Raised inside the branch-and-bound when a budget is spent; ``args[0]`` names it."""


class GroupSearch:
    """Depth-first branch-and-bound with forward checking over one coupled group.

    A domain is a boolean mask over a robot's feasible sequences sorted by cost, so its
    cheapest survivor is the first ``True``. The pair check of one candidate against all of a
    neighbour's candidates is computed once per step and reused by every node.

    Args:
        problem: the program (pair geometry, margins and uncertainty table).
        group: the robots of the group.
        edges: their coupled pairs ``(i, j)``.
        positions, costs, feasible: the step's ``(N, S, N_p, 2)``, ``(N, S)``, ``(N, S)`` tables.
        pair_offsets: ``(N, N)`` state-dependent right-hand sides of the pair constraints
            (:func:`baselines.search.solve`), or ``None`` for none.

    Attributes:
        nodes: nodes expanded so far.
        best_cost: objective of the incumbent (``inf`` while there is none).
        best: the incumbent, robot -> position in its sorted candidate list.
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
        self.pair_offsets = pair_offsets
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
            self.sorted_pos[r], self.sorted_unc[r] = positions[r, idx], problem.uncertainty[idx]
            # Face projections h_f . p once per candidate: a pair check is then a subtraction and a max.
            self.sorted_proj[r] = self.sorted_pos[r] @ problem.normals.T  # (S_r, N_p, n)
            self.sorted_xy[r] = (self.sorted_pos[r][..., 0].copy(), self.sorted_pos[r][..., 1].copy())
        # (r, q) -> (pair table over the sorted candidates, which of its rows are computed)
        self._tables: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self.best_cost = math.inf
        self.best: dict[int, int] = {}
        self.nodes = 0
        self._deadline = math.inf
        self._node_limit = math.inf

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
        problem = self.problem
        xq, yq = self.sorted_xy[q]
        xr, yr = self.sorted_xy[r]
        dx = xq[None, :width] - xr[pos][:, None]  # (A, width, N_p)
        dy = yq[None, :width] - yr[pos][:, None]
        distance = np.sqrt(dx * dx + dy * dy)
        need = (
            problem.margin.pair(self.sorted_unc[q][None, :width], self.sorted_unc[r][pos][:, None])
            + problem.pair_rho
            + (0.0 if self.pair_offsets is None else self.pair_offsets[q, r])
        )
        need = np.broadcast_to(need, distance.shape)
        ok = distance * problem.cos_half >= need + PRUNE_TOL
        band = ~ok & (distance >= need - PRUNE_TOL)
        if band.any():
            a_idx, s_idx, k_idx = np.nonzero(band)
            diff = self.sorted_proj[q][s_idx, k_idx] - self.sorted_proj[r][pos[a_idx], k_idx]  # (B, n)
            margins = diff.max(axis=-1)
            if not problem.symmetric:
                margins = np.minimum(margins, -diff.min(axis=-1))
            ok[a_idx, s_idx, k_idx] = margins >= need[a_idx, s_idx, k_idx]
        return ok.all(axis=-1)

    def run(self, deadline: float, node_limit: float) -> tuple[np.ndarray | None, str | None]:
        """Search until done, ``node_limit`` nodes expanded, or ``deadline`` (``time.perf_counter`` seconds).

        Returns:
            The pair ``(picked, limit)``, ``picked`` the sequence index per member of the group
            (``None`` without a plan), ``limit`` the budget that ended the search (``None``,
            ``"node_limit"`` or ``"time_limit"``).
        """
        self._deadline, self._node_limit = deadline, node_limit
        cand = self.cand
        # The all-spin plan (sequence 0) is the first incumbent, so a spent budget still has a plan.
        spin = {r: int(np.flatnonzero(cand[r] == 0)[0]) for r in self.group if cand[r].size and np.any(cand[r] == 0)}
        if len(spin) == len(self.group) and all(self.row(a, spin[a], b)[spin[b]] for a, b in self.edges):
            self.best_cost = float(sum(self.sorted_cost[r][spin[r]] for r in self.group))
            self.best = dict(spin)
        limit = None
        domains = {r: np.ones(len(cand[r]), dtype=bool) for r in self.group}
        try:
            self._search(0, domains, {r: 0 for r in self.group}, 0.0, {})
        except _BudgetSpent as spent:
            limit = spent.args[0]
        if not self.best:
            return None, limit
        return np.array([cand[r][self.best[r]] for r in self.group], dtype=np.int64), limit

    def _spend(self, count: int) -> None:
        """Count ``count`` nodes about to be expanded, or end the search when a budget forbids it."""
        if self.nodes + count > self._node_limit:
            raise _BudgetSpent("node_limit")
        self.nodes += count
        if time.perf_counter() > self._deadline:
            raise _BudgetSpent("time_limit")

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
            self._spend(1)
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
            self._spend(len(block))
            # Candidates t of q with h[0] + c_q(t) >= incumbent cannot improve it for any s here.
            slack = PRUNE_TOL * (1.0 + abs(self.best_cost))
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
