"""Collision, clearance and the polytope approximation of eq. (10) (SPEC section 3).

The true geometry (discs) decides collisions in the environment and in every metric; the
polytope, a regular ``n``-gon circumscribing a disc, is what the controllers constrain.
"""

from __future__ import annotations

import numpy as np

from swarm_env.validation import check_int


class DiscClearances:
    """The clearances ``|p_i - q_j| - reach_j - margin_j`` between points and disc centres, SPEC section 3.

    The one implementation of the clearances, for robots and obstacles alike. Coordinates
    come first (``x`` and ``y`` rows), so both are differenced in one array operation, and the
    environment can hand over robots and obstacles as one table and get both kinds of
    clearance at once. Built over fixed arrays (views of them are taken here, and the scratch
    made here), each call computes the clearances of the values they hold then: a simulator
    builds one over its position buffers, as numpy's per-call overhead (about 0.4 us), not
    arithmetic, dominates the few-robot case; :func:`disc_clearances` builds one per call.

    Args:
        points: ``(2, ..., N)`` point coordinates (robot centres).
        centers: ``(2, ..., M)`` disc centre coordinates.
        reach: subtracted first, broadcastable to ``(..., N, M)`` (``2 R_rob`` for a robot,
            ``R_obs`` for an obstacle; ``-inf`` gives ``+inf``, used for a robot and itself).
        margin: subtracted second (``0`` for a robot, ``R_rob`` for an obstacle).
    """

    def __init__(
        self, points: np.ndarray, centers: np.ndarray, reach: np.ndarray | float, margin: np.ndarray | float
    ) -> None:
        self._points, self._centers = points[..., :, None], centers[..., None, :]  # (2, ..., N, 1), (2, ..., 1, M)
        # Scratch in the memory order numpy picks for the operands (episode axis innermost
        # when the caller's tables are laid out that way); the values do not matter yet.
        with np.errstate(all="ignore"):
            self._difference = np.subtract(self._points, self._centers)  # (2, ..., N, M)
        self._square = np.empty_like(self._difference)
        self._square_x, self._square_y = self._square[0], self._square[1]
        self._sum = np.empty_like(self._square_x)
        # The clearances come out in C order whatever the scratch's, like reach and margin
        # (an in-place operation on operands of different layouts is several times slower).
        self._c_order = self._sum.flags.c_contiguous
        self._reach, self._margin = reach, margin

    def __call__(self) -> np.ndarray:
        """``(..., N, M)`` clearances of the current values, a new array."""
        np.subtract(self._points, self._centers, self._difference)
        np.multiply(self._difference, self._difference, self._square)
        total = np.add(self._square_x, self._square_y, self._sum)
        clearance = np.sqrt(total) if self._c_order else np.sqrt(total, np.empty(total.shape))
        np.subtract(clearance, self._reach, clearance)
        return np.subtract(clearance, self._margin, clearance)


def disc_clearances(
    points: np.ndarray, centers: np.ndarray, reach: np.ndarray | float, margin: np.ndarray | float
) -> np.ndarray:
    """:class:`DiscClearances` of ``points`` and ``centers`` (see there), ``(..., N, M)``."""
    return DiscClearances(np.asarray(points), np.asarray(centers), reach, margin)()


def _coordinates_first(positions: np.ndarray) -> np.ndarray:
    """``(..., N, 2)`` positions as a ``(2, ..., N)`` view (``np.moveaxis`` costs microseconds)."""
    positions = np.asarray(positions)
    last = positions.ndim - 1
    return positions.transpose((last, *range(last)))


def robot_clearances(positions: np.ndarray, robot_radius: float) -> np.ndarray:
    """Pairwise robot clearances ``|p_i - p_j| - 2 R_rob``.

    Args:
        positions: ``(..., N, 2)`` robot centres.
        robot_radius: ``R_rob`` (m).

    Returns:
        ``(..., N, N)`` clearances, ``+inf`` on the diagonal.
    """
    points = _coordinates_first(positions)
    clearance = disc_clearances(points, points, 2.0 * robot_radius, 0.0)
    n = positions.shape[-2]
    clearance[..., np.arange(n), np.arange(n)] = np.inf
    return clearance


def obstacle_clearances(
    positions: np.ndarray, centers: np.ndarray, radii: np.ndarray, robot_radius: float
) -> np.ndarray:
    """Robot-obstacle clearances ``|p_i - c| - R_obs - R_rob``.

    Args:
        positions: ``(..., N, 2)`` robot centres.
        centers: ``(K, 2)`` obstacle centres.
        radii: ``(K,)`` obstacle radii.
        robot_radius: ``R_rob`` (m).

    Returns:
        ``(..., N, K)`` clearances.
    """
    points = _coordinates_first(positions)
    # (2, 1, ..., 1, K): the coordinate axis first, then broadcast over the leading axes of positions.
    centers = np.asarray(centers).T.reshape((2,) + (1,) * (points.ndim - 2) + (-1,))
    return disc_clearances(points, centers, radii, robot_radius)


def min_clearances(
    positions: np.ndarray, centers: np.ndarray, radii: np.ndarray, robot_radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """Smallest robot-robot and robot-obstacle clearance of each robot, two ``(..., N)`` arrays.

    ``+inf`` where there is no other robot or no obstacle. A negative value is a collision.
    """
    robots = robot_clearances(positions, robot_radius).min(axis=-1)
    if len(radii) == 0:
        return robots, np.full(positions.shape[:-1], np.inf)
    return robots, obstacle_clearances(positions, centers, radii, robot_radius).min(axis=-1)


def face_normals(n_faces: int) -> np.ndarray:
    """Unit normals ``h_j = [cos(2 pi j / n), sin(2 pi j / n)]`` of the ``n``-gon, ``(n, 2)``."""
    check_int("faces", n_faces, 3)
    angles = 2.0 * np.pi * np.arange(n_faces) / n_faces
    return np.stack([np.cos(angles), np.sin(angles)], axis=-1)


def polytope_offsets(centers: np.ndarray, rho: np.ndarray | float, normals: np.ndarray) -> np.ndarray:
    """Offsets ``S_j = h_j . c + rho`` of eq. (10), ``(..., n)`` for ``centers`` ``(..., 2)``."""
    return centers @ normals.T + np.asarray(rho)[..., None]


def polytope_margin(
    points: np.ndarray, centers: np.ndarray, rho: np.ndarray | float, normals: np.ndarray
) -> np.ndarray:
    """Signed distance-like margin of ``points`` outside the polytope, eq. (10).

    ``max_j (h_j . p - S_j)``: the point is outside the ``n``-gon circumscribing the disc of
    radius ``rho`` around ``c`` (safe, "at least one inequality satisfied") exactly when the
    margin is ``>= 0``; a tightened constraint (eq. 14, 18) asks for ``>= margin``.

    Args:
        points: ``(..., 2)`` positions.
        centers: ``(..., 2)`` polytope centres (broadcast against ``points``).
        rho: radius of the circumscribed disc, broadcastable to the leading shape.
        normals: ``(n, 2)`` from :func:`face_normals`.

    Returns:
        ``(...)`` margins.
    """
    return ((points - centers) @ normals.T).max(axis=-1) - np.asarray(rho)


def polygon_vertices(center: np.ndarray, rho: float, normals: np.ndarray) -> np.ndarray:
    """Vertices of the ``n``-gon of eq. (10), ``(n, 2)``, for drawing and tests."""
    n = len(normals)
    half = np.pi / n
    circumradius = rho / np.cos(half)
    angles = 2.0 * np.pi * np.arange(n) / n + half
    return np.asarray(center) + circumradius * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
