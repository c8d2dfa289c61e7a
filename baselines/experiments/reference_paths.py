"""Whether a collision-free path of the tube's references exists at ``R_M`` (the inflated geometry).

The tube MPC (:mod:`baselines.tube`) plans references that keep ``R_obs + R_rob + R_M`` from
every obstacle centre and ``2 (R_rob + R_M)`` from each other; with ``R_M ~ 0.51`` m on the
seed's robots, these inflated discs fill much of a thesis-like arena. This module decides, for
a layout, whether the references *can* reach their goals at all in that inflated geometry,
independently of the controller:

- **Necessary conditions** (any failing proves that no path exists): every goal lies less than
  the goal tolerance inside the inflated obstacle discs (a robot parks within the tolerance, so
  a reference's target is the nearest point outside them: the goal itself where it is free);
  the targets keep ``2 (R_rob + R_M)`` from each other; each
  reference alone, with the other robots ignored, has a path from its start to its target in the
  plane minus the inflated obstacles (a reference starting inside a disc may leave it, as the
  QP's relaxed rows allow, so its path starts at the nearest point outside).
- **A witness** (one found proves that a path exists): the references move one at a time between
  rest spots (the starts, the targets and a grid of spacing ``spacing`` over the arena grown by
  ``margin``), each along a path in the connected component of the free space left by the
  obstacles and the other references' discs. Such a sequence is a collision-free joint path of
  the references; the search over the rest spots is exact (shapely components and a fixed
  point over all joint rest states).

Neither is found: *undecided* (a path may need rest spots off the grid or simultaneous motion).
:mod:`baselines.experiments.tube_diagnosis` runs this check beside the tube's episodes.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Point, box
from shapely.ops import nearest_points, unary_union

from swarm_env.scenario import Scenario, load_scenario


@dataclass(frozen=True)
class ReferencePaths:
    """What the inflated geometry of one layout allows the references (all distances in m).

    Attributes:
        scenario: the layout's name.
        tube_radius: ``R_M``.
        goal_depth: per robot, how deep its goal lies inside the inflated obstacle discs
            (``R_obs + R_rob + R_M - |goal - c|``, largest over obstacles; ``<= 0``: outside).
        start_depth: the same for the starts.
        goals_apart: whether every two targets keep ``2 (R_rob + R_M)``.
        single_path: per robot, whether its reference alone has a path start -> target around
            the inflated obstacles (in the unbounded plane).
        target_offset: per robot, the distance from its goal to its target (0: the goal is free).
        witness: whether a one-at-a-time joint path over the rest spots was found.
        verdict: ``"path"`` (a witness), ``"no path"`` (a necessary condition fails) or
            ``"undecided"``.
        reasons: why there is no path (empty otherwise).
    """

    scenario: str
    tube_radius: float
    goal_depth: list[float]
    start_depth: list[float]
    goals_apart: bool
    target_offset: list[float]
    single_path: list[bool]
    witness: bool
    verdict: str
    reasons: list[str]


#: Segments per quarter circle of the polygons that stand for the discs.
_QUAD_SEGMENTS = 16


def _discs(centers: np.ndarray, radii: np.ndarray, outer: bool) -> Any:
    """Union of polygons standing for the discs ``(centers, radii)`` (empty without discs).

    ``outer=False``: inscribed polygons, inside the discs, for the necessary conditions (a free
    space that is disconnected even around the smaller polygons is disconnected around the discs).
    ``outer=True``: circumscribed polygons, containing the discs, for the witness (a path clear
    of the larger polygons is clear of the discs).
    """
    grow = 1.0 / np.cos(np.pi / (4 * _QUAD_SEGMENTS)) if outer else 1.0
    discs = [Point(c).buffer(float(r) * grow, quad_segs=_QUAD_SEGMENTS) for c, r in zip(centers, radii, strict=True)]
    return unary_union(discs)


def _exit(point: np.ndarray, free: Any) -> np.ndarray:
    """``point`` itself when it lies in ``free``, else the nearest point of ``free`` (a hair inside)."""
    if free.intersects(Point(point)):
        return np.asarray(point, dtype=np.float64)
    near = np.asarray(nearest_points(free, Point(point))[0].coords[0])
    # Step a hair further in so that the point counts as inside its component.
    return near + 1e-7 * (near - point) / max(float(np.linalg.norm(near - point)), 1e-300)


def _component_labels(free: Any, points: np.ndarray) -> np.ndarray:
    """Index of the connected part of ``free`` holding each point ``(P, 2)``; -1 outside ``free``."""
    labels = np.full(len(points), -1, dtype=np.int64)
    parts = list(getattr(free, "geoms", [free])) if not free.is_empty else []
    for k, part in enumerate(parts):
        hit = shapely.intersects_xy(part, points[:, 0], points[:, 1])
        labels[hit & (labels < 0)] = k
    return labels


def reference_paths(
    scenario: Scenario | str,
    tube_radius: float,
    spacing: float = 0.4,
    margin: float = 0.5,
) -> ReferencePaths:
    """Decide whether the tube's references can reach their goals in the inflated geometry.

    Args:
        scenario: the layout (or its name).
        tube_radius: ``R_M`` of the tube (m).
        spacing: grid spacing of the rest spots of the witness search (m).
        margin: how far the rest spots and the witness's free space extend beyond the arena (m),
            the margin of the tube's geodesic guide.

    Returns:
        The verdict with the measurements behind it.

    Raises:
        ValueError: a negative ``tube_radius`` or a non-positive ``spacing``.
    """
    if not (np.isfinite(tube_radius) and tube_radius >= 0):
        raise ValueError(f"reference_paths: tube_radius: must be a number >= 0, got {tube_radius!r}")
    if not (np.isfinite(spacing) and spacing > 0):
        raise ValueError(f"reference_paths: spacing: must be a positive number, got {spacing!r}")
    sc = load_scenario(scenario)
    r_rob = sc.robot.radius
    pair = 2.0 * (r_rob + tube_radius)
    rho = np.asarray(sc.obstacle_radii, dtype=np.float64) + r_rob + tube_radius
    centers = np.asarray(sc.obstacle_centers, dtype=np.float64).reshape(-1, 2)
    starts, goals = np.asarray(sc.starts[:, :2], dtype=np.float64), np.asarray(sc.goals, dtype=np.float64)
    n = len(goals)

    def depth(points: np.ndarray) -> list[float]:
        if len(rho) == 0:
            return [float("-inf")] * len(points)
        return (rho - np.linalg.norm(points[:, None] - centers, axis=-1)).max(axis=1).round(4).tolist()

    goal_depth, start_depth = depth(goals), depth(starts)
    # The unbounded plane minus the inflated obstacles: a box far beyond every disc stands for it.
    xmin, xmax, ymin, ymax = sc.arena
    far = 10.0 + float(rho.max(initial=0.0)) + pair
    plane = box(xmin - far, ymin - far, xmax + far, ymax + far).difference(_discs(centers, rho, outer=False))
    targets = np.stack([_exit(g, plane) for g in goals])
    offset = np.linalg.norm(targets - goals, axis=1)
    gap = np.linalg.norm(targets[:, None] - targets[None], axis=-1)
    np.fill_diagonal(gap, np.inf)
    goals_apart = bool(np.all(gap >= pair))
    single = []
    for i in range(n):
        labels = _component_labels(plane, np.stack([_exit(starts[i], plane), targets[i]]))
        single.append(bool(labels[0] >= 0 and labels[0] == labels[1]))

    tolerance = sc.goal_tolerance
    reasons = [
        f"goal of robot {i} is {d:.3f} m inside an inflated obstacle (goal tolerance {tolerance:g} m)"
        for i, d in enumerate(offset)
        if d > tolerance
    ]
    if not goals_apart:
        i, j = np.unravel_index(np.argmin(gap), gap.shape)
        reasons.append(f"goals of robots {i} and {j} are {gap[i, j]:.3f} m apart < 2 (R_rob + R_M) = {pair:.3f} m")
    reasons += [f"robot {i} alone has no path around the inflated obstacles" for i in range(n) if not single[i]]

    witness = False
    if not reasons:
        domain = box(xmin - margin, ymin - margin, xmax + margin, ymax + margin).difference(
            _discs(centers, rho, outer=True)
        )
        witness = _one_at_a_time_witness(domain, starts, targets, pair, spacing, (xmin, xmax, ymin, ymax), margin)
    verdict = "no path" if reasons else ("path" if witness else "undecided")
    return ReferencePaths(
        scenario=sc.name,
        tube_radius=round(float(tube_radius), 4),
        goal_depth=goal_depth,
        start_depth=start_depth,
        goals_apart=goals_apart,
        target_offset=offset.round(4).tolist(),
        single_path=single,
        witness=witness,
        verdict=verdict,
        reasons=reasons,
    )


def _one_at_a_time_witness(
    free: Any,
    starts: np.ndarray,
    goals: np.ndarray,
    pair: float,
    spacing: float,
    arena: tuple[float, float, float, float],
    margin: float,
) -> bool:
    """Whether the references reach the goals moving one at a time between rest spots.

    The rest spots are the starts (moved out of the obstacles' discs), the goals and the grid
    nodes in ``free``. With the two others resting at spots ``(b, c)`` (three robots), the
    moving reference may go from spot ``a`` to any spot in ``a``'s connected component of
    ``free`` minus the discs of radius ``pair`` around ``b`` and ``c``. A greedy search toward
    the goals tries first; where it gives up, the reachable joint rest states are computed as a
    fixed point over every move, and the witness exists when the goals' joint state is among them.
    """
    n = len(goals)
    xmin, xmax, ymin, ymax = arena
    xs = np.arange(xmin - margin, xmax + margin + 1e-9, spacing)
    ys = np.arange(ymin - margin, ymax + margin + 1e-9, spacing)
    grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    grid = grid[shapely.intersects_xy(free, grid[:, 0], grid[:, 1])]
    first = np.stack([_exit(s, free) for s in starts])
    goals = np.stack([_exit(g, free) for g in goals])
    spots = np.concatenate([first, goals, grid])  # (S, 2): starts 0..n-1, targets n..2n-1
    if n == 1:
        labels = _component_labels(free, spots)
        return bool(labels[0] >= 0 and labels[0] == labels[1])
    if n != 3:
        raise ValueError(f"reference_paths: the witness search handles 1 or 3 robots, got {n}")
    moves = _Moves(free, spots, pair)
    return moves.greedy(goals) or moves.fixed_point()


class _Moves:
    """The one-at-a-time moves of three references between rest spots, components cached per pair."""

    def __init__(self, free: Any, spots: np.ndarray, pair: float) -> None:
        self.free, self.spots, self.pair = free, spots, pair
        count = len(spots)
        self.apart = np.linalg.norm(spots[:, None] - spots[None], axis=-1) >= pair  # (S, S)
        np.fill_diagonal(self.apart, False)
        # labels[b, c, a]: component of spot a in free minus the discs at b and c (-1: a not
        # free there), computed the first time two others rest at (b, c).
        self.labels = np.full((count, count, count), -1, dtype=np.int32)
        self.known = ~self.apart  # two spots too close to rest together need no labels
        self.start, self.goal = (0, 1, 2), (3, 4, 5)

    def label(self, b: int, c: int) -> np.ndarray:
        """``(S,)`` components of every spot with the others at ``b`` and ``c``."""
        if not self.known[b, c]:
            others = _discs(self.spots[[b, c]], np.array([self.pair, self.pair]), outer=True)
            lab = _component_labels(self.free.difference(others), self.spots)
            lab[~(self.apart[b] & self.apart[c])] = -1
            self.labels[b, c] = self.labels[c, b] = lab
            self.known[b, c] = self.known[c, b] = True
        return self.labels[b, c]

    def greedy(self, goals: np.ndarray, budget: int = 400) -> bool:
        """Best-first search on the summed distance to the goals, ``budget`` states expanded at most."""
        cost = np.linalg.norm(self.spots[None] - goals[:, None], axis=-1)  # (3, S)
        queue = [(0.0, self.start)]
        seen = {self.start}
        for _ in range(budget):
            if not queue:
                return False
            _, state = heapq.heappop(queue)
            if state == self.goal:
                return True
            for mover in range(3):
                b, c = (state[k] for k in range(3) if k != mover)
                lab = self.label(b, c)
                if lab[state[mover]] < 0:
                    continue
                for spot in np.flatnonzero(lab == lab[state[mover]]):
                    nxt = tuple(int(spot) if k == mover else state[k] for k in range(3))
                    if nxt not in seen:
                        seen.add(nxt)
                        heapq.heappush(queue, (float(sum(cost[k, nxt[k]] for k in range(3))), nxt))
        return False

    def fixed_point(self) -> bool:
        """Every joint rest state reachable from the starts; whether the goals' state is one."""
        count = len(self.spots)
        reached = np.zeros((count, count, count), dtype=bool)  # reached[s0, s1, s2]
        reached[self.start] = True
        while True:
            before = int(reached.sum())
            for axis in range(3):
                # Move the robot of ``axis``: its spot is the last axis of labels[others..., a].
                moved = np.moveaxis(reached, axis, -1)  # (S, S, S): others first, the mover last
                for b, c in zip(*np.nonzero(moved.any(axis=-1) & ~self.known), strict=True):
                    self.label(int(b), int(c))
                labels = self.labels
                key = np.where(labels >= 0, labels, labels.max(initial=0) + 1)
                hit = np.zeros(moved.shape[:2] + (int(key.max()) + 1,), dtype=bool)
                b, c, a = np.nonzero(moved & (labels >= 0))
                hit[b, c, key[b, c, a]] = True
                spread = np.take_along_axis(hit, key, axis=-1) & (labels >= 0)
                reached = np.moveaxis(moved | spread, -1, axis)
                if reached[self.goal]:
                    return True
            if int(reached.sum()) == before:
                return False
