"""The disturbance reachable set of the auxiliary closed loop and its radius ``R_M`` (eq. 24-25).

In the rotated coordinates of eq. (20) the robot under the auxiliary law is the piecewise
affine system (24), ``z+ = A_sigma z + B_sigma + w`` for ``z`` in ``Omega_sigma``, where
``Omega_sigma = {z : DeltaV_sigma(z) <= DeltaV_s(z) for all s}`` is an intersection of
half-planes (``DeltaV_sigma`` is affine in ``z``, :mod:`baselines.auxiliary`). The disturbance
enters after the affine step: with ``p+ = f_sigma(p) + T d`` and ``p_ref+ = p_ref + Delta p_ref``,
``z+ = R(theta+) (p+ - p_ref+) = A_sigma z + B_sigma + R(theta+) (T d - Delta p_ref)``, so
``|w| <= D_d + D_p <= D_M`` (SPEC 5.4) while the motion is chosen from the ``z`` before it.

Method: polygon set iteration with shapely (chosen over a grid because it is exact up to the
disc polygon and needs no resolution study),
``R_{k+1} = R_k U (U_sigma A_sigma (R_k n Omega_sigma) + B_sigma) (+) B(0, D_M)``, ``R_0 = {0}``.
The map distributes over unions, so each iteration only maps the part added by the last one.
Every approximation is outward, so the computed set contains the true one:

- the disc ``B(0, D_M)`` is a 32-gon circumscribing it (radius ``D_M / cos(pi / 32)``);
- the regions are closed, so a point on a switching line is mapped by both motions;
- each image is grown by ``2 eps`` and then simplified with tolerance ``eps`` (``eps = 10 um``),
  which keeps the vertex count bounded; the simplified set contains the grown one's inner
  parallel set at distance ``eps``, hence the ungrown image. This acts like a disturbance bound
  larger by ``2 eps``.

The iteration stops when the added area falls below ``1e-9`` m^2, and reports an unbounded set
(``ValueError``) when a point leaves the disc of radius ``limit`` (2 m by default). Before it, a
single closed-loop run with the disturbance always pushing outward is simulated: when that run
alone leaves the disc, the set is certainly unbounded and the (slow, ~1 mm per iteration near
the stability limit) set iteration is skipped.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import shapely
from shapely import affinity
from shapely.geometry import MultiPolygon, Point, Polygon, box

from baselines.auxiliary import SwitchedAffine
from swarm_env.scenario import Scenario, load_scenario
from swarm_env.validation import check_number

#: Sides of the polygon circumscribing the disturbance disc.
_DISC_SIDES = 32
#: Outward growth / simplification tolerance of each image (m).
_SIMPLIFY_EPS = 1e-5
#: Added area (m^2) below which the set has stopped growing.
_AREA_TOL = 1e-9
_MAX_ITERATIONS = 20000


@dataclass(frozen=True)
class ReachableSet:
    """The 0-reachable set of the closed loop (24) under ``|w| <= bound``.

    Attributes:
        radius: ``R_M`` of eq. (25), the largest ``|z|`` in the set (m).
        polygon: the set in the ``(z1, z2)`` plane (a shapely polygon, for plots and tests).
        bound: the disturbance bound ``D_M`` (m per step) it was computed for.
        iterations: number of set iterations until it stopped growing.
    """

    radius: float
    polygon: Polygon | MultiPolygon
    bound: float
    iterations: int

    def contains(self, z: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """Whether each point of ``(..., 2)`` lies in the set (closed, up to ``tol`` m)."""
        z = np.asarray(z, dtype=np.float64)
        grown = self.polygon.buffer(tol) if tol > 0 else self.polygon
        flat = z.reshape(-1, 2)
        return shapely.contains_xy(grown, flat[:, 0], flat[:, 1]).reshape(z.shape[:-1])


def reachable_set(scenario: Scenario | str | Path, bound: float, limit: float = 2.0) -> ReachableSet:
    """The 0-reachable set of the auxiliary closed loop (24) and its radius ``R_M`` (25).

    Results are cached per (motion set, ``T``, ``D_M``, ``limit``).

    Args:
        scenario: any scenario with the robot model and ``dt`` (or its name or path).
        bound: ``D_M``, the disturbance bound per step (m); the tube uses ``D_p + D_d``.
        limit: radius (m) beyond which the set counts as unbounded.

    Raises:
        ValueError: a bound that is not a positive number, or a set that leaves the disc of
            radius ``limit`` (no bounded reachable set for this ``disturbance_bound``).
    """
    scenario = load_scenario(scenario)
    for name, value in (("disturbance_bound", bound), ("limit", limit)):
        try:
            check_number(name, value, positive=True)
        except ValueError as err:
            raise ValueError(f"reachable_set: {err}") from None
    robot = scenario.robot
    return _cached(robot.motions, robot.v_max, robot.wheel_base, scenario.dt, float(bound), float(limit))


@lru_cache(maxsize=64)
def _cached(
    motions: tuple[tuple[float, float], ...], v_max: float, wheel_base: float, dt: float, bound: float, limit: float
) -> ReachableSet:
    from swarm_env.scenario import RobotModel

    system = SwitchedAffine.from_robot(RobotModel(0.0, wheel_base, 0.0, v_max, motions), dt)
    escape = outward_escape(system, bound, limit)
    if escape is not None:
        raise ValueError(
            f"reachable_set: disturbance_bound = {bound:.6g} m per step: the reachable set of the "
            f"auxiliary closed loop (24) is not bounded within {limit} m (a disturbance sequence "
            f"pushing outward takes |z| from 0 past {limit} m in {escape} steps); lower disturbance_bound"
        )
    return _iterate(system, bound, limit)


def outward_escape(system: SwitchedAffine, bound: float, limit: float, steps: int = 20000) -> int | None:
    """Steps after which the closed loop (24) under ``w = bound (z+ / |z+|)`` leaves ``|z| <= limit``.

    Pushing every step straight outward is one admissible disturbance sequence, so an escape
    is a certificate that the reachable set is not bounded within ``limit``; it is also much
    faster than iterating the set out to ``limit``. ``None`` when it stays inside for ``steps``.
    """
    g = (2.0 * np.einsum("mji,mj->mi", system.A, system.B)).tolist()
    c = np.einsum("mi,mi->m", system.B, system.B).tolist()
    A, B = system.A.tolist(), system.B.tolist()
    motions = range(len(c))
    z1 = z2 = 0.0
    for k in range(1, steps + 1):
        # Plain floats: this scalar loop is ~5x faster than numpy on 2-vectors.
        m = min(motions, key=lambda s: g[s][0] * z1 + g[s][1] * z2 + c[s])
        a, b = A[m], B[m]
        n1, n2 = a[0][0] * z1 + a[0][1] * z2 + b[0], a[1][0] * z1 + a[1][1] * z2 + b[1]
        norm = (n1 * n1 + n2 * n2) ** 0.5
        z1, z2 = (n1 + bound * n1 / norm, n2 + bound * n2 / norm) if norm > 0 else (n1 + bound, n2)
        if z1 * z1 + z2 * z2 > limit * limit:
            return k
    return None


def switching_regions(system: SwitchedAffine, half_width: float) -> list[Polygon]:
    """The regions ``Omega_sigma`` of (24), clipped to the square ``|z|_inf <= half_width``.

    ``DeltaV_sigma(z) = g_sigma . z + c_sigma`` with ``g = 2 A^T B`` and ``c = |B|^2``; region
    ``sigma`` is ``{z : (g_sigma - g_s) . z <= c_s - c_sigma for all s}`` (closed: ties belong
    to every tied motion, an outer approximation of the law's tie-breaking).
    """
    g = 2.0 * np.einsum("mji,mj->mi", system.A, system.B)
    c = np.einsum("mi,mi->m", system.B, system.B)
    square = box(-half_width, -half_width, half_width, half_width)
    regions = []
    for s in range(len(c)):
        region = square
        for t in range(len(c)):
            if t != s:
                region = region.intersection(_half_plane(g[s] - g[t], c[t] - c[s], half_width))
        regions.append(region)
    return regions


def _half_plane(a: np.ndarray, b: float, half_width: float) -> Polygon:
    """``{z : a . z <= b}`` clipped to the square ``|z|_inf <= half_width``."""
    square = box(-half_width, -half_width, half_width, half_width)
    norm = float(np.linalg.norm(a))
    if norm < 1e-15:
        return square if b >= 0 else Polygon()
    u = a / norm
    t = np.array([-u[1], u[0]])
    p0 = u * b / norm
    far = 10.0 * half_width + abs(b) / norm
    return Polygon([p0 + far * t, p0 + far * t - far * u, p0 - far * t - far * u, p0 - far * t]).intersection(square)


def _polygonal(geom: shapely.Geometry) -> Polygon | MultiPolygon:
    """The polygonal part of a (made valid) geometry; GEOS can return slivers and lines."""
    if not geom.is_valid:
        geom = shapely.make_valid(geom)
    if isinstance(geom, (Polygon, MultiPolygon)):
        return geom
    parts = [p for p in shapely.get_parts(geom) if isinstance(p, (Polygon, MultiPolygon)) and not p.is_empty]
    return shapely.union_all(parts) if parts else Polygon()


def _iterate(system: SwitchedAffine, bound: float, limit: float) -> ReachableSet:
    """Set iteration of the module docstring."""
    quad_segs = _DISC_SIDES // 4
    disc = bound / np.cos(np.pi / _DISC_SIDES) + 2.0 * _SIMPLIFY_EPS
    regions = switching_regions(system, 2.0 * limit)
    maps = [[a[0, 0], a[0, 1], a[1, 0], a[1, 1], b[0], b[1]] for a, b in zip(system.A, system.B, strict=True)]
    reached: Polygon | MultiPolygon = Point(0.0, 0.0).buffer(disc, quad_segs=quad_segs)
    frontier = reached
    for iteration in range(1, _MAX_ITERATIONS + 1):
        images = []
        for region, matrix in zip(regions, maps, strict=True):
            piece = frontier.intersection(region)
            if not piece.is_empty:
                images.append(_polygonal(affinity.affine_transform(piece, matrix)))
        grown = shapely.union_all(images).buffer(disc, quad_segs=quad_segs)
        image = _polygonal(grown.simplify(_SIMPLIFY_EPS, preserve_topology=False))
        frontier = _polygonal(image.difference(reached))
        reached = _polygonal(reached.union(image))
        radius = float(np.max(np.linalg.norm(shapely.get_coordinates(reached), axis=1)))
        if radius > limit:
            raise ValueError(
                f"reachable_set: disturbance_bound = {bound:.6g} m per step: the reachable set of the "
                f"auxiliary closed loop (24) is not bounded within {limit} m (it reached "
                f"{radius:.3f} m after {iteration} iterations); lower disturbance_bound"
            )
        if frontier.area < _AREA_TOL:
            return ReachableSet(radius, reached, bound, iteration)
    raise ValueError(
        f"reachable_set: disturbance_bound = {bound:.6g} m per step: the set iteration did not stop "
        f"growing within {_MAX_ITERATIONS} iterations (radius {radius:.3f} m)"
    )
