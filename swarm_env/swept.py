"""Clearance in continuous time: along the exact arcs of eq. (8) between two sampling instants.

Over one step a robot drives a constant motion ``(v, omega)``, a circular arc (a segment when
``omega = 0``, a point when ``v = 0``). The disturbance is held constant over the step (one
draw per step, SPEC section 2), so its displacement grows linearly in time and joins the
chord. At the fraction ``tau`` of the step the position is

    ``p(tau) = p0 + tau (p1 - p0) + R(theta0) [a(tau T) - tau a(T)]``

with ``a(t)`` the increments of eq. (8) over a time ``t``
(:func:`swarm_env.dynamics.motion_increments`) and ``p1`` the sampled end, noise included
(:meth:`Paths.at`). The bracket, the arc's deviation from its chord, vanishes at both ends.

**The certified bound.** A path with ``|p''| <= A`` deviates from its linear interpolant by at
most ``A T^2 tau (1 - tau) / 2`` (the Green's function of ``d^2 / dt^2`` on the step), and an
arc has ``|p''| = |v omega|``; the arc and the chord each run at most ``|v| tau T`` from the
start, so the deviation is also at most ``2 |v| T min(tau, 1 - tau)``. Both lie under the
trapezoid ``min(c tau, h, c (1 - tau))`` with ``c = min(|v omega| T^2 / 2, 2 |v| T)`` and
``h = min(|v omega| T^2 / 8, |v| T)`` (:func:`deviation_bounds`); two robots' trapezoids add.
So the relative position ``r(tau)`` of two robots (or of a robot and an obstacle, which does
not move) satisfies ``|r(tau)| >= |r0 + tau (r1 - r0)| - trapezoid(tau)``, and with an unknown
disturbance of bound ``D`` per robot added to a nominal chord, ``- tau (D_i + D_j)`` more:
:func:`chord_lower_bound`, the minimum over ``tau`` in closed form. It is at most the sum of
the trapezoids' heights below the true minimum: the true minimum is at most the
chord's least distance plus the heights, the bound at least that distance less them.

**The exact minimum.** :func:`swept_minimum` refines where the bound says the path may come
closer than its ends: it samples the exact path on sub-intervals and bounds each by the same
argument (on a sub-interval of width ``w`` the trapezoid shrinks to ``c w``, ``h w^2``), until
every sub-interval's bound is within ``tolerance`` of the least sample: the minimum is then
known to ``tolerance`` (1e-9 m), and a negative value is a sample of the exact path.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from swarm_env.dynamics import motion_increments
from swarm_env.geometry import obstacle_clearances, robot_clearances

#: Sub-intervals each refined interval is split into (the bound's gap shrinks 64-fold per level).
SPLIT = 8
#: The refinement stops at this depth whatever the tolerance (an interval is then ``8^-12`` of a step).
MAX_DEPTH = 12
#: Default accuracy of :func:`swept_minimum` (m), far below any geometry and far above rounding.
TOLERANCE = 1e-9


class StepMotion(NamedTuple):
    """What a team did over one sampling step: the poses it started from and the motion each robot drove.

    Attributes:
        start: ``(..., N, 3)`` poses at the start of the step.
        v: ``(..., N)`` linear speed of the applied motion (m/s).
        omega: ``(..., N)`` its angular speed (rad/s).
    """

    start: np.ndarray
    v: np.ndarray
    omega: np.ndarray


class Paths(NamedTuple):
    """The paths of ``P`` points over one step of duration ``dt``: arcs of eq. (8) plus a displacement linear in time.

    An obstacle is a path with ``v = omega = 0`` and ``end`` equal to its centre.

    Attributes:
        start: ``(P, 3)`` poses at the start.
        end: ``(P, 2)`` positions at the end (the sampled ones, disturbance included).
        v: ``(P,)`` linear speeds.
        omega: ``(P,)`` angular speeds.
    """

    start: np.ndarray
    end: np.ndarray
    v: np.ndarray
    omega: np.ndarray

    def at(self, tau: np.ndarray, dt: float) -> np.ndarray:
        """Positions ``(P, S, 2)`` at the fractions ``tau`` ``(P, S)`` of the step (formula: module docstring)."""
        v, omega = self.v[:, None], self.omega[:, None]
        part = motion_increments(v, omega, tau * dt)  # the arc driven by tau T, in the start frame
        whole = motion_increments(v, omega, dt)
        along = part.along - tau * whole.along  # the arc's deviation from its chord
        across = part.across - tau * whole.across
        cos, sin = np.cos(self.start[:, 2:3]), np.sin(self.start[:, 2:3])
        x0, y0 = self.start[:, 0:1], self.start[:, 1:2]
        x = x0 + tau * (self.end[:, 0:1] - x0) + (cos * along - sin * across)
        y = y0 + tau * (self.end[:, 1:2] - y0) + (sin * along + cos * across)
        return np.stack([x, y], axis=-1)


def deviation_bounds(v: np.ndarray, omega: np.ndarray, dt: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slope ``c`` and height ``h`` of the trapezoid bounding an arc's deviation from its chord over ``dt``.

    ``|p(tau) - chord(tau)| <= min(c tau, h, c (1 - tau))`` with ``c = min(|v omega| dt^2 / 2, 2 |v| dt)``
    and ``h = min(|v omega| dt^2 / 8, |v| dt)`` (module docstring); ``h <= c / 2`` always.
    """
    speed = np.abs(np.asarray(v, dtype=np.float64))
    curvature = speed * np.abs(np.asarray(omega, dtype=np.float64))  # |p''| on the arc
    dt = np.asarray(dt, dtype=np.float64)
    return np.minimum(0.5 * curvature * dt * dt, 2.0 * speed * dt), np.minimum(0.125 * curvature * dt * dt, speed * dt)


def chord_lower_bound(
    start: np.ndarray,
    delta: np.ndarray,
    growth: np.ndarray | float,
    slope: np.ndarray | float,
    height: np.ndarray | float,
) -> np.ndarray:
    """Certified lower bound on the distance from the origin of a path around the chord ``start + tau delta``.

    ``min over tau in [0, 1] of |start + tau delta| - tau growth - min(slope tau, height, slope (1 - tau))``:
    the relative position of two paths whose chord is ``start -> start + delta``, whose arcs
    deviate by the trapezoids of :func:`deviation_bounds` (``slope``, ``height`` summed over
    both), and whose unknown disturbance adds at most ``tau growth`` (``growth = D_i + D_j``;
    0 for a known path).

    Each of the trapezoid's three pieces makes ``|start + tau delta| - offset - rate tau``, a
    convex function of ``tau`` on its interval, whose derivative ``|delta| s / sqrt(s^2 + q^2) -
    rate`` (``s`` the coordinate along ``delta``, ``q`` the distance of the line from the origin)
    vanishes at ``s = kappa q / sqrt(1 - kappa^2)``, ``kappa = rate / |delta|``: the minimum is
    there, clipped to the interval (at an end when ``|kappa| >= 1``). The three pieces go in one
    computation, and each is evaluated at both ends as well (the least value found is a value of
    the function, and the minimiser is among the points tried).

    Args:
        start: ``(..., 2)`` relative position at the start.
        delta: ``(..., 2)`` relative displacement over the step (its chord).
        growth, slope, height: broadcastable to ``(...)``, ``height <= slope / 2``.

    Returns:
        ``(...)`` the bound (subtract the reach, ``2 R_rob`` or ``R_obs + R_rob``, for a clearance).
    """
    start, delta = np.asarray(start, dtype=np.float64), np.asarray(delta, dtype=np.float64)
    x0, y0, dx, dy = start[..., 0], start[..., 1], delta[..., 0], delta[..., 1]
    growth, slope, height = (np.asarray(x, dtype=np.float64) for x in (growth, slope, height))
    shape = np.broadcast_shapes(x0.shape, dx.shape, growth.shape, slope.shape, height.shape)
    length = np.hypot(dx, dy)
    safe = np.where(length > 0.0, length, 1.0)
    along = (x0 * dx + y0 * dy) / safe
    across = np.abs(x0 * dy - y0 * dx) / safe
    knee = np.where(slope > 0.0, height / np.where(slope > 0.0, slope, 1.0), 0.5)  # ramp meets top, <= 1/2
    zero, one = np.zeros(shape), np.ones(shape)
    # The pieces on a leading axis: rising ramp, top, falling ramp.
    lo = np.stack([zero, knee + zero, 1.0 - knee + zero])
    hi = np.stack([knee + zero, 1.0 - knee + zero, one])
    offset = np.stack([zero, height + zero, slope + zero])
    rate = np.stack([growth + slope + zero, growth + zero, growth - slope + zero])
    kappa = np.clip(rate / safe, -1.0, 1.0)
    turn = kappa * across / np.sqrt(np.maximum(1.0 - kappa * kappa, 1e-300))
    tau = np.clip(np.where(length > 0.0, (turn - along) / safe, lo), lo, hi)
    points = np.stack([lo, hi, tau])  # (3 points, 3 pieces, ...)
    value = np.hypot(x0 + points * dx, y0 + points * dy) - offset - rate * points
    return value.min(axis=(0, 1))


def path_bounds(a: Paths, b: Paths, dt: float) -> np.ndarray:
    """:func:`chord_lower_bound` of the relative paths ``a - b`` over the whole step, ``(P,)`` (no reach subtracted)."""
    slope_a, height_a = deviation_bounds(a.v, a.omega, dt)
    slope_b, height_b = deviation_bounds(b.v, b.omega, dt)
    start = a.start[:, :2] - b.start[:, :2]
    return chord_lower_bound(start, (a.end - b.end) - start, 0.0, slope_a + slope_b, height_a + height_b)


def swept_minimum(
    a: Paths,
    b: Paths,
    reach: np.ndarray,
    dt: float,
    ends: np.ndarray | None = None,
    ceiling: np.ndarray | float = np.inf,
    tolerance: float = TOLERANCE,
) -> np.ndarray:
    """The least clearance ``|p_a(tau) - p_b(tau)| - reach`` over the step, to ``tolerance``, for ``P`` pairs.

    The returned value is the least of exact samples of the paths (the two ends included), so
    it is never below the true minimum, and no more than ``tolerance`` above it wherever the
    true minimum is below ``ceiling - tolerance`` (a sub-interval whose bound is at least
    ``ceiling - tolerance`` is not refined: ``ceiling = 0`` decides collisions only).

    Args:
        a, b: the two paths of each pair (``b`` an obstacle: ``v = omega = 0``, ``end`` its centre).
        reach: ``(P,)`` subtracted from the distance (``2 R_rob``; ``R_obs + R_rob``).
        dt: the step's duration ``T`` (s).
        ends: ``(P,)`` the lesser clearance at the two ends as the caller measured them (so
            that a path whose least clearance is at an end gives that value, bit for bit);
            ``None``: measured here.
        ceiling: ``(P,)`` or a number, see above.
        tolerance: accuracy (m).

    Returns:
        ``(P,)`` clearances.
    """
    reach = np.asarray(reach, dtype=np.float64)
    ceiling = np.broadcast_to(np.asarray(ceiling, dtype=np.float64), reach.shape)
    start = a.start[:, :2] - b.start[:, :2]
    end = a.end - b.end
    if ends is None:
        best = np.minimum(np.hypot(start[:, 0], start[:, 1]), np.hypot(end[:, 0], end[:, 1])) - reach
    else:
        best = np.array(ends, dtype=np.float64)
    pair = np.arange(len(reach))
    lo, hi = np.zeros(len(reach)), np.ones(len(reach))
    r_lo, r_hi = start, end
    for _ in range(MAX_DEPTH):
        width = (hi - lo) * dt  # each sub-interval is an arc of the same motion, of this duration
        slope_a, height_a = deviation_bounds(a.v[pair], a.omega[pair], width)
        slope_b, height_b = deviation_bounds(b.v[pair], b.omega[pair], width)
        bound = chord_lower_bound(r_lo, r_hi - r_lo, 0.0, slope_a + slope_b, height_a + height_b) - reach[pair]
        keep = bound < np.minimum(best[pair], ceiling[pair]) - tolerance
        if not keep.any():
            break
        pair, lo, width, r_lo, r_hi = pair[keep], lo[keep], (hi - lo)[keep], r_lo[keep], r_hi[keep]
        fractions = lo[:, None] + width[:, None] * (np.arange(1, SPLIT) / SPLIT)  # (Q, SPLIT - 1)
        inner = _relative(a, b, pair, fractions, dt)  # (Q, SPLIT - 1, 2)
        np.minimum.at(best, pair, (np.hypot(inner[..., 0], inner[..., 1]) - reach[pair, None]).min(axis=1))
        points = np.concatenate([r_lo[:, None], inner, r_hi[:, None]], axis=1)  # (Q, SPLIT + 1, 2)
        bounds = np.concatenate([lo[:, None], fractions, (lo + width)[:, None]], axis=1)
        pair = np.repeat(pair, SPLIT)
        lo, hi = bounds[:, :-1].ravel(), bounds[:, 1:].ravel()
        r_lo, r_hi = points[:, :-1].reshape(-1, 2), points[:, 1:].reshape(-1, 2)
    return best


def _pick(paths: Paths, index: np.ndarray) -> Paths:
    """The paths ``index`` of ``paths``."""
    return Paths(*(field[index] for field in paths))


def _relative(a: Paths, b: Paths, pair: np.ndarray, fractions: np.ndarray, dt: float) -> np.ndarray:
    """``p_a - p_b`` of the pairs ``pair`` at ``fractions`` ``(Q, S)``: ``(Q, S, 2)``."""
    return _pick(a, pair).at(fractions, dt) - _pick(b, pair).at(fractions, dt)


def dips_below(a: Paths, b: Paths, reach: np.ndarray, dt: float, ends: np.ndarray) -> np.ndarray:
    """``(P,)`` bool: whether the clearance of each pair comes below zero within the step although ``ends >= 0``.

    Three tests, each on the pairs the one before leaves open: the chord's least distance less
    both trapezoids' heights (a few array operations), the bound of :func:`path_bounds`, and
    :func:`swept_minimum` (with ``ceiling = 0``). So a ``True`` is a sample of the exact paths
    with a negative clearance, and a ``False`` a certificate that the clearance stays above
    ``-tolerance``.

    Args:
        a, b, reach, dt: as for :func:`swept_minimum`.
        ends: ``(P,)`` the lesser clearance at the two ends, each ``>= 0``.
    """
    start = a.start[:, :2] - b.start[:, :2]
    delta = (a.end - b.end) - start
    heights = deviation_bounds(a.v, a.omega, dt)[1] + deviation_bounds(b.v, b.omega, dt)[1]
    along = -(start[:, 0] * delta[:, 0] + start[:, 1] * delta[:, 1])
    square = delta[:, 0] * delta[:, 0] + delta[:, 1] * delta[:, 1]
    t = np.clip(along / np.where(square > 0.0, square, 1.0), 0.0, 1.0)  # the chord's point nearest the origin
    dips = np.hypot(start[:, 0] + t * delta[:, 0], start[:, 1] + t * delta[:, 1]) - heights - reach < 0.0
    if dips.any():
        index = np.flatnonzero(dips)
        dips[index] = path_bounds(_pick(a, index), _pick(b, index), dt) - reach[index] < 0.0
    if dips.any():
        index = np.flatnonzero(dips)
        found = swept_minimum(_pick(a, index), _pick(b, index), reach[index], dt, ends=ends[index], ceiling=0.0)
        dips[index] = found < 0.0
    return dips


def swept_min_clearances(
    step: StepMotion,
    end: np.ndarray,
    dt: float,
    centers: np.ndarray,
    radii: np.ndarray,
    robot_radius: float,
    tolerance: float = TOLERANCE,
) -> tuple[np.ndarray, np.ndarray]:
    """Least robot-robot and robot-obstacle clearance of each robot over one step, its start excluded: two ``(N,)``.

    The continuous counterpart of :func:`swarm_env.geometry.min_clearances` at the step's end:
    that function's value bit for bit, except where a path comes closer between the two
    instants than at both of them; there the least of exact samples of the paths
    (:func:`swept_minimum`), within ``tolerance`` of the true minimum. The start belongs to the
    step before, so an episode's least clearance is the least of these over its steps.

    Args:
        step: ``start`` ``(N, 3)``, ``v``, ``omega`` ``(N,)`` of the step.
        end: ``(N, 2)`` positions at its end (disturbance included).
        dt: ``T`` (s).
        centers, radii: ``(K, 2)``, ``(K,)`` obstacles.
        robot_radius: ``R_rob`` (m).
        tolerance: accuracy (m).
    """
    start = np.asarray(step.start, dtype=np.float64)
    end = np.asarray(end, dtype=np.float64)
    n, centers, radii = len(end), np.asarray(centers, dtype=np.float64).reshape(-1, 2), np.asarray(radii)
    before = np.concatenate(
        [robot_clearances(start[:, :2], robot_radius), obstacle_clearances(start[:, :2], centers, radii, robot_radius)],
        axis=1,
    )
    after = np.concatenate(
        [robot_clearances(end, robot_radius), obstacle_clearances(end, centers, radii, robot_radius)], axis=1
    )  # (N, N + K): robots, then obstacles
    result = after.copy()
    # Each robot's values at the end, robots and obstacles apart: a dip matters where it is below those.
    least = np.column_stack([after[:, :n].min(axis=1, initial=np.inf), after[:, n:].min(axis=1, initial=np.inf)])
    i, e = np.nonzero(np.isfinite(after))
    ceiling = least[i, (e >= n).astype(np.int64)]
    own = Paths(start[i], end[i], np.asarray(step.v, dtype=np.float64)[i], np.asarray(step.omega, dtype=np.float64)[i])
    other = _pick(_entities(start, end, step, centers), e)
    reach = np.concatenate([np.full(n, 2.0 * robot_radius), radii + robot_radius])[e]
    ends = np.minimum(before[i, e], after[i, e])
    bound = path_bounds(own, other, dt) - reach
    refine = np.flatnonzero((bound < ends - tolerance) & (bound < ceiling - tolerance))
    if len(refine):
        pair = _pick(own, refine), _pick(other, refine)
        found = swept_minimum(*pair, reach[refine], dt, ends=ends[refine], ceiling=ceiling[refine], tolerance=tolerance)
        dip = found < ends[refine]  # an inner sample closer than both ends
        result[i[refine][dip], e[refine][dip]] = found[dip]
    robot_min = result[:, :n].min(axis=1) if n > 1 else np.full(n, np.inf)
    return robot_min, result[:, n:].min(axis=1) if len(radii) else np.full(n, np.inf)


def _entities(start: np.ndarray, end: np.ndarray, step: StepMotion, centers: np.ndarray) -> Paths:
    """The ``N`` robots then the ``K`` obstacles as :class:`Paths` (an obstacle stands still at its centre)."""
    k = len(centers)
    poses = np.concatenate([start, np.concatenate([centers, np.zeros((k, 1))], axis=1)])
    zeros = np.zeros(k)
    v = np.concatenate([np.asarray(step.v, dtype=np.float64), zeros])
    omega = np.concatenate([np.asarray(step.omega, dtype=np.float64), zeros])
    return Paths(poses, np.concatenate([end, centers]), v, omega)


def face_change_depth(length: np.ndarray | float, rho: np.ndarray | float, faces: int) -> np.ndarray:
    """How far a segment of ``length`` with both ends outside the ``n``-gon of eq. (10) can enter its disc (m).

    The MPCs constrain sampled positions only. A half-plane holds along the chord between two
    samples where it holds at both (it is convex), so a chord enters the polytope only where
    the active face changes, by cutting a corner; for ``length`` at most a side
    (``2 rho tan(pi / n)``) it cuts one corner, at most ``(length / 2) tan(pi / n)`` deep
    (the isosceles cut), and the corner stands ``rho (sec(pi / n) - 1)`` beyond the disc:

        ``max(0, (length / 2) tan(pi / n) - rho (sec(pi / n) - 1))``

    Add both robots' arc deviations (:func:`deviation_bounds`) for the true path. Without the
    polytope (both ends merely outside the disc) the depth is the sagitta
    ``rho - sqrt(rho^2 - length^2 / 4)``, about ``length^2 / (8 rho)``.

    Raises:
        ValueError: ``length`` longer than a side.
    """
    half = np.pi / faces
    length, rho = np.asarray(length, dtype=np.float64), np.asarray(rho, dtype=np.float64)
    if np.any(length > 2.0 * rho * np.tan(half)):
        raise ValueError(f"length: {length} m is longer than a side of the {faces}-gon (2 rho tan(pi / n))")
    return np.maximum(0.0, 0.5 * length * np.tan(half) - rho * (1.0 / np.cos(half) - 1.0))
