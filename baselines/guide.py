"""The geodesic guide: a cost-to-go field per goal around the inflated obstacles (SPEC 5.4).

This is our addition to the seed, needed to leave the local minima of the convex tube QP (and
offered as the optional terminal cost of the switching MPCs of 5.1-5.3): the goal of cost (9)
or (26) sits behind an inflated obstacle, the projection of the goal falls inside the blocking
polytope face and the plan stalls. The guide replaces the Euclidean distance to the goal with
the length of the shortest collision-free path, and gives a "carrot", the point a fixed length
ahead along that path.

Method (one graph per scenario and inflation, one Dijkstra per goal, all in
:func:`scipy.sparse.csgraph.dijkstra`):

- a grid of spacing ``resolution`` over the scenario arena grown by ``margin``; a node is
  blocked when it lies inside a disc of radius ``R_obs + inflation``;
- every node that sees the goal (the segment to the goal misses every inflated disc) gets the
  exact Euclidean distance, through one extra source node per goal; the rest is reached by a
  16-connected grid (steps ``(1, 0)``, ``(1, 1)``, ``(2, 1)`` and their symmetric copies), whose
  straight-line error is at most ``1 / cos(13.3 deg) - 1 = 2.7 %`` and applies only to the part
  of a path after it leaves the goal's line of sight (an 8-connected grid errs by up to 8.2 %);
- a second pass extends the field into the blocked nodes (and any free pocket the first pass
  cannot reach) at unit cost per metre from the rim, so the field is continuous across a rim;
  :meth:`GeodesicGuide.distance` then adds ``penalty`` times the exact depth inside the
  inflated discs, so a point inside an obstacle gets a finite value that grows with depth and a
  point just outside one is not polluted by steep values at the blocked nodes next to it;
- points outside the grid are clamped to it and pay ``penalty`` per metre outside.

A free pocket walled in by overlapping inflated discs gets the length of a path through the
walls (no penalty): finite, so the controllers still get a gradient out, but optimistic.

:meth:`GeodesicGuide.distance` is a vectorised bilinear lookup, :meth:`GeodesicGuide.carrot`
walks the Dijkstra predecessor tree.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from shapely import LineString

from swarm_env.scenario import Scenario, load_scenario
from swarm_env.validation import check_number

#: Grid steps of the 16-connected neighbourhood (one of each symmetric pair; edges are two-way).
_STEPS = np.array([(1, 0), (0, 1), (1, 1), (1, -1), (2, 1), (1, 2), (2, -1), (1, -2)])


def _segments_clear(starts: np.ndarray, end: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Whether each segment ``starts[v] -> end`` misses every disc ``(centers, radii)``, ``(V,)``."""
    if len(radii) == 0:
        return np.ones(len(starts), dtype=bool)
    seg = end - starts  # (V, 2)
    length2 = np.maximum((seg * seg).sum(-1), 1e-18)[:, None]  # (V, 1)
    rel = centers[None, :, :] - starts[:, None, :]  # (V, K, 2)
    t = np.clip((rel[..., 0] * seg[:, None, 0] + rel[..., 1] * seg[:, None, 1]) / length2, 0.0, 1.0)
    gap_x = t * seg[:, None, 0] - rel[..., 0]
    gap_y = t * seg[:, None, 1] - rel[..., 1]
    return np.all(gap_x * gap_x + gap_y * gap_y >= radii * radii, axis=1)


class GeodesicGuide:
    """Geodesic distance ("cost-to-go") to each robot's goal around the inflated obstacles.

    Args:
        scenario: the scenario (goals, obstacles, arena), or its name or path.
        inflation: added to every obstacle radius (m); ``None`` means the robot radius
            ``R_rob`` (the true collision geometry). The tube MPC passes ``R_rob + R_M``.
        resolution: grid spacing (m).
        margin: how far the grid extends beyond the scenario arena (m).
        penalty: cost per metre of a path inside an inflated obstacle or outside the grid.

    Attributes:
        distances: ``(N, ny, nx)`` geodesic distance of every grid node to each goal.
        origin: ``(2,)`` position of node ``[0, 0]``; node ``[iy, ix]`` is at
            ``origin + resolution * (ix, iy)``.
        blocked: ``(ny, nx)`` nodes inside some inflated obstacle.

    Raises:
        ValueError: a non-positive ``resolution`` or ``penalty``, or a negative ``inflation``
            or ``margin``.
    """

    def __init__(
        self,
        scenario: Scenario | str | Path,
        inflation: float | None = None,
        resolution: float = 0.025,
        margin: float = 0.5,
        penalty: float = 20.0,
    ) -> None:
        self.scenario = load_scenario(scenario)
        inflation = self.scenario.robot.radius if inflation is None else inflation
        for name, value, positive in (
            ("inflation", inflation, False),
            ("resolution", resolution, True),
            ("margin", margin, False),
            ("penalty", penalty, True),
        ):
            try:
                check_number(name, value, positive=positive)
            except ValueError as err:
                raise ValueError(f"GeodesicGuide: {err}") from None
        self.inflation = float(inflation)
        self.resolution = float(resolution)
        self.penalty = float(penalty)
        self.goals = np.asarray(self.scenario.goals, dtype=np.float64)
        self.centers = np.asarray(self.scenario.obstacle_centers, dtype=np.float64).reshape(-1, 2)
        self.radii = np.asarray(self.scenario.obstacle_radii, dtype=np.float64) + self.inflation

        xmin, xmax, ymin, ymax = self.scenario.arena
        lo = np.array([min(xmin, self.goals[:, 0].min()), min(ymin, self.goals[:, 1].min())]) - margin
        hi = np.array([max(xmax, self.goals[:, 0].max()), max(ymax, self.goals[:, 1].max())]) + margin
        self.shape = (int(np.ceil((hi[1] - lo[1]) / resolution)) + 1, int(np.ceil((hi[0] - lo[0]) / resolution)) + 1)
        self.origin = lo
        ny, nx = self.shape
        iy, ix = np.mgrid[0:ny, 0:nx]
        self._nodes = (self.origin + resolution * np.stack([ix, iy], axis=-1)).reshape(-1, 2)  # (V, 2)
        self.blocked = self._inside(self._nodes, self.radii).reshape(self.shape)
        self._edges = self._grid_edges()

        n = len(self.goals)
        self.distances = np.empty((n, ny, nx))
        self._parents = np.empty((n, ny * nx), dtype=np.int64)
        self._goal_radii: list[np.ndarray] = []
        self._solve()

    def _inside(self, points: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """Whether each point of ``(V, 2)`` lies strictly inside some disc of ``radii``."""
        if len(radii) == 0:
            return np.zeros(len(points), dtype=bool)
        d2 = ((points[:, None, :] - self.centers) ** 2).sum(-1)
        return np.any(d2 < radii**2, axis=1)

    def _grid_edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Both directions of every 16-connected edge: tails, heads and lengths ``(E,)``."""
        ny, nx = self.shape
        index = np.arange(ny * nx).reshape(self.shape)
        tails, heads, lengths = [], [], []
        for dx, dy in _STEPS:
            ys = slice(max(0, -dy), ny - max(0, dy))
            xs = slice(max(0, -dx), nx - max(0, dx))
            a = index[ys, xs].ravel()
            b = index[ys.start + dy : ys.stop + dy, xs.start + dx : xs.stop + dx].ravel()
            tails += [a, b]
            heads += [b, a]
            lengths += [np.full(2 * len(a), self.resolution * np.hypot(dx, dy))]
        return np.concatenate(tails), np.concatenate(heads), np.concatenate(lengths)

    def _solve(self) -> None:
        """Two Dijkstra passes per group of goals sharing the same obstacle radii.

        Pass 1 runs over free nodes only, seeded with the exact distance of every node that sees
        the goal. Pass 2 extends the field into blocked (and unreachable) nodes at unit cost per
        metre from the free nodes next to them, so that the field stays continuous across an
        obstacle's rim; the depth penalty is added analytically in :meth:`distance`, which keeps
        bilinear interpolation just outside a rim free of the steep inside values.
        """
        groups: dict[bytes, list[int]] = {}
        for i, g in enumerate(self.goals):
            # A goal inside an inflated disc (a tight layout with a large tube) would see nothing
            # and sit in a penalised region: shrink that disc to pass just outside the goal.
            gap = np.linalg.norm(self.centers - g, axis=1) if len(self.radii) else np.zeros(0)
            radii = np.where(gap < self.radii, np.maximum(gap - self.resolution, 0.0), self.radii)
            self._goal_radii.append(radii)
            groups.setdefault(radii.tobytes(), []).append(i)
        v = len(self._nodes)
        tails, heads, lengths = self._edges
        for members in groups.values():
            radii = self._goal_radii[members[0]]
            blocked = self._inside(self._nodes, radii)
            free_edge = ~blocked[tails] & ~blocked[heads]
            sources = []
            for i in members:
                seen = np.flatnonzero(~blocked & _segments_clear(self._nodes, self.goals[i], self.centers, radii))
                sources.append((seen, np.maximum(np.linalg.norm(self._nodes[seen] - self.goals[i], axis=1), 1e-12)))
            dist, parents = _seeded_dijkstra(v, tails[free_edge], heads[free_edge], lengths[free_edge], sources)
            for k, i in enumerate(members):
                known = np.isfinite(dist[k])
                into_unknown = ~known[heads]
                rim = np.unique(tails[into_unknown & known[tails]])
                ext, ext_parents = _seeded_dijkstra(
                    v, tails[into_unknown], heads[into_unknown], lengths[into_unknown], [(rim, dist[k, rim])]
                )
                self.distances[i] = np.where(known, dist[k], ext[0]).reshape(self.shape)
                self._parents[i] = np.where(known, parents[k], ext_parents[0])
                # Rim nodes are seeds of pass 2 and reached in pass 1: their pass-1 parent stands.

    def _depth(self, points: np.ndarray) -> np.ndarray:
        """Depth of ``(N, ..., 2)`` points inside the inflated discs of each robot's goal, ``(N, ...)``."""
        depth = np.zeros(points.shape[:-1])
        if len(self.radii) == 0:
            return depth
        radii = np.asarray(self._goal_radii)  # (N, K)
        for k, c in enumerate(self.centers):
            r = radii[:, k].reshape((-1,) + (1,) * (points.ndim - 2))
            depth = np.maximum(depth, r - np.linalg.norm(points - c, axis=-1))
        return depth

    def _grid_coordinates(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fractional node coordinates ``(..., 2)`` clamped to the grid, and the distance outside."""
        frac = (points - self.origin) / self.resolution
        upper = np.array([self.shape[1] - 1, self.shape[0] - 1], dtype=np.float64)
        clamped = np.clip(frac, 0.0, upper)
        outside = np.linalg.norm(frac - clamped, axis=-1) * self.resolution
        return clamped, outside

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Geodesic distance of ``points`` to each robot's goal (bilinear interpolation).

        Args:
            points: ``(N, ..., 2)`` positions, the first axis the robot index.

        Returns:
            ``(N, ...)`` distances (m); inside an inflated obstacle or outside the grid the value
            grows by ``penalty`` per metre of depth.
        """
        points = np.asarray(points, dtype=np.float64)
        n = len(self.goals)
        if points.ndim < 2 or points.shape[0] != n or points.shape[-1] != 2:
            raise ValueError(f"GeodesicGuide.distance: points: expected shape (N={n}, ..., 2), got {points.shape}")
        frac, outside = self._grid_coordinates(points)
        ny, nx = self.shape
        i0 = np.minimum(np.floor(frac).astype(np.int64), [nx - 2, ny - 2])
        t = frac - i0
        robot = np.arange(n).reshape((n,) + (1,) * (points.ndim - 2))
        base = (robot * ny + i0[..., 1]) * nx + i0[..., 0]
        flat = self.distances.reshape(-1)
        tx, ty = t[..., 0], t[..., 1]
        value = (1 - ty) * ((1 - tx) * flat[base] + tx * flat[base + 1]) + ty * (
            (1 - tx) * flat[base + nx] + tx * flat[base + nx + 1]
        )
        return value + self.penalty * (outside + self._depth(points))

    def carrot(self, positions: np.ndarray, lookahead: float) -> np.ndarray:
        """The point ``lookahead`` metres ahead along each robot's shortest path to its goal.

        The path goes from the position to its nearest grid node, along the Dijkstra tree
        while the goal is hidden, then straight to the goal; the goal itself is returned when
        the path is shorter than ``lookahead``.

        Args:
            positions: ``(N, 2)`` robot (or reference) positions.
            lookahead: path length ahead (m), ``> 0``.

        Returns:
            ``(N, 2)`` carrot points.
        """
        positions = np.asarray(positions, dtype=np.float64)
        n = len(self.goals)
        if positions.shape != (n, 2):
            raise ValueError(f"GeodesicGuide.carrot: positions: expected shape ({n}, 2), got {positions.shape}")
        if not (np.isfinite(lookahead) and lookahead > 0):
            raise ValueError(f"GeodesicGuide.carrot: lookahead: must be a positive number, got {lookahead!r}")
        carrots = self.goals.copy()
        frac, _ = self._grid_coordinates(positions)
        rounded = np.rint(frac).astype(np.int64)
        node = rounded[:, 1] * self.shape[1] + rounded[:, 0]
        radii = np.asarray(self._goal_radii).reshape(n, -1)
        sees = np.array(
            [_segments_clear(positions[i : i + 1], self.goals[i], self.centers, radii[i])[0] for i in range(n)]
        )
        # Grid path of twice the lookahead (string pulling shortens it), all robots at once.
        length = int(np.ceil(2.0 * lookahead / self.resolution)) + 2
        chain = np.empty((n, length + 1), dtype=np.int64)
        chain[:, 0] = node
        robots = np.arange(n)
        for k in range(length):
            parent = self._parents[robots, chain[:, k]]
            chain[:, k + 1] = np.where(parent >= 0, parent, chain[:, k])
        for i in np.flatnonzero(~sees):
            nodes = chain[i]
            ends = np.flatnonzero(self._parents[i, nodes] < 0)
            points = self._nodes[nodes[: ends[0] + 1]] if len(ends) else self._nodes[nodes]
            if len(ends):
                points = np.vstack([points, self.goals[i]])
            path = [positions[i], *_pull_string(positions[i], points, self.centers, radii[i])]
            carrots[i] = _point_along(np.asarray(path), lookahead)
        for i in np.flatnonzero(sees):
            carrots[i] = _point_along(np.stack([positions[i], self.goals[i]]), lookahead)
        return carrots


def _point_along(path: np.ndarray, length: float) -> np.ndarray:
    """The point at arc length ``length`` along the polyline ``path`` ``(P >= 2, 2)`` (its end if shorter)."""
    return np.asarray(LineString(path).interpolate(length).coords[0], dtype=np.float64)


def _pull_string(start: np.ndarray, chain: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> list[np.ndarray]:
    """Taut version of the grid path ``start -> chain``: skip nodes while the shortcut is clear.

    The grid path zig-zags between the 16 step directions; jumping to the farthest chain point in
    line of sight removes that excess length (and the sideways first step to the nearest node).
    """
    path: list[np.ndarray] = []
    anchor, k = start, 0
    while k < len(chain):
        clear = _segments_clear(chain[k:], anchor, centers, radii)
        # First blocked shortcut ends the visible run; the next node is always taken.
        blocked = np.flatnonzero(~clear)
        j = k + (int(blocked[0]) - 1 if len(blocked) else len(chain) - 1 - k)
        j = max(j, k)
        path.append(chain[j])
        anchor, k = chain[j], j + 1
    return path


def _seeded_dijkstra(
    n_nodes: int,
    tails: np.ndarray,
    heads: np.ndarray,
    lengths: np.ndarray,
    sources: list[tuple[np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, np.ndarray]:
    """Dijkstra from seeded nodes: one extra source node per ``(nodes, initial values)`` pair.

    Returns:
        ``(S, V)`` distances and parents; a seed reached straight from its source has parent -1.
    """
    src_t = [np.full(len(nodes), n_nodes + k) for k, (nodes, _) in enumerate(sources)]
    size = n_nodes + len(sources)
    graph = csr_matrix(
        (
            np.concatenate([lengths, *(np.maximum(w, 1e-12) for _, w in sources)]),
            (np.concatenate([tails, *src_t]), np.concatenate([heads, *(nodes for nodes, _ in sources)])),
        ),
        shape=(size, size),
    )
    dist, parents = dijkstra(graph, directed=True, indices=np.arange(n_nodes, size), return_predecessors=True)
    parents = parents[:, :n_nodes]
    return dist[:, :n_nodes], np.where(parents >= n_nodes, -1, parents)
