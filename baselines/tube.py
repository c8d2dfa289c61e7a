"""Tube-based MPC (section 3.4, SPEC 5.4): a reference QP plus the auxiliary switching law.

Each robot tracks a moving reference ``p_ref`` with the auxiliary law
``sigma_bar = argmin_sigma DeltaV_sigma`` (:mod:`baselines.auxiliary`). With the reference moving
by at most ``D_p`` per step and the disturbance displacing by at most ``D_d``, the tracking
error in the rotated coordinates obeys the PWA closed loop (24) with ``|w| <= D_p + D_d <= D_M``,
so it stays in the reachable set of :mod:`baselines.reachable`, inside the disc of radius
``R_M`` (25). The controller therefore only plans references, with a convex QP, eq. (26):

``min sum_i sum_k |p_ref_i(k) - target_i|^2`` over ``Delta p_ref_i(k)``, ``k = 1..N_p``, s.t.
``Delta p_ref`` in the ``rate_faces``-gon inscribed in the disc of radius ``D_p``; for every
robot, step and obstacle one face ``h . p_ref >= h . c + R_obs + R_rob + R_M`` of the polytope (10);
for every robot pair and step one face ``h . (p_ref_i - p_ref_j) >= 2 (R_rob + R_M)``.

Decisions the seed leaves open (documented here, our choices):

- **Faces.** Each constraint's face is the one of largest margin at the *candidate* plan: the
  previous plan shifted by one step (last step repeated), or "stay where you are" at the start
  and after a failed solve. The candidate satisfies every selected face, so the QP is always
  feasible and the plan recursively feasible.
- **Initial overlap.** When the candidate itself is closer than the inflated radius along the
  selected face (references start inside each other's or an obstacle's inflated disc, as with
  random layouts and ``R_M ~ 0.5`` m), that row asks only for ``h . x >= min(S, h . x_candidate)``:
  the reference may not get deeper, and the row becomes the full constraint as soon as the
  candidate clears it, after which it stays so. This keeps the QP feasible at ``t = 0``; the
  tube guarantee against collisions holds from the moment the references are separated.
- **Target.** ``carrot=True`` (default) replaces the goal of cost (26) with the point
  ``carrot_lookahead * N_p * D_p`` ahead along the shortest collision-free path around the
  inflated obstacles (:mod:`baselines.guide`): our addition to the seed, needed to leave the
  local minima where the goal's projection falls inside a blocking face. ``carrot=False`` is the
  seed's cost with the goal as the target. A reference inside the guide's discs (sliding along
  a face, or starting inside) takes its carrot from the nearest free grid node: from inside,
  the guide's path runs through the obstacle, and that carrot holds the reference against the
  face for good.
- **Yielding.** Two references that press on each other's pair face (measured along the
  polytope's faces, as the rows are) and have both stalled for ``yield_after`` steps away
  from their goals: one backs along its history until clear of the other's geodesic path.
- **Reference step.** The first planned step is clipped to the disc ``|Delta p_ref| <= D_p``
  (it already lies in the inscribed polygon up to solver tolerance), so that the bound
  ``R_M`` holds exactly.

What it guarantees, by disturbance (the safety table of the site's safety page; collisions at
the sampling instants):

| controller | none | bounded multiplicative | bounded additive | Gaussian multiplicative | Gaussian additive |
|---|---|---|---|---|---|
| tube | holds, references apart | no bounded tube at 0.4 | holds, references apart | not guaranteed | not guaranteed |

Robots stay within ``R_M`` of references that keep ``2 (R_rob + R_M)`` apart, so no collision
once the references are separated, while ``D_p + D_d <= D_M``. Under the seed's multiplicative
0.4 no bounded ``R_M`` exists and the controller refuses with a ``ValueError``; Gaussian noise
has no bound. Reaching the goals is not guaranteed: a goal within ``R_obs + R_rob + R_M`` of an
obstacle centre is out of the reference's reach (:mod:`baselines.experiments.reference_paths`
decides, per layout, whether the references have a path at all).

Solver: the cvxpy problem is built once with ``cp.Parameter`` (DPP) and re-solved each step with
Clarabel, OSQP on failure; when both fail the plan's status is not optimal, the base class
spins every robot and counts the fallback, and the reference stays where it is.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp
from scipy.ndimage import distance_transform_edt
from shapely import LineString, Point

from baselines.auxiliary import SwitchedAffine, auxiliary_motions
from baselines.guide import GeodesicGuide
from baselines.reachable import reachable_set
from swarm_env.evaluation.controller import Controller, Metric, Plan, build_settings
from swarm_env.geometry import face_normals, polytope_offsets
from swarm_env.scenario import Scenario
from swarm_env.validation import check_bool, check_choice, check_int, check_number

SOLVERS = ("clarabel", "osqp")


@dataclass(frozen=True)
class TubeSettings:
    """Settings of :class:`TubeMPC` (``[controllers.tube]`` of a scenario, or keywords)."""

    horizon: int = 20
    """Prediction horizon ``N_p`` of the reference QP (steps)."""
    faces: int = 8
    """Faces of the polytope (10) around obstacles and robots."""
    reference_rate: float | None = None
    """``D_p``: largest reference displacement per step (m); default ``0.4 T a_1`` (SPEC 5.4)."""
    disturbance_bound: float | None = None
    """``D_M`` of the tube (m per step); default ``reference_rate + D_d``; needs ``D_p + D_d <= D_M``."""
    rate_faces: int = 8
    """Sides of the polygon inscribed in the disc ``|Delta p_ref| <= D_p``."""
    solver: str = "clarabel"
    """First QP solver, ``"clarabel"`` or ``"osqp"``; the other one is the fallback."""
    carrot: bool = True
    """Target of cost (26): the geodesic carrot (our addition, True) or the goal itself (False)."""
    carrot_lookahead: float = 1.5
    """Carrot distance ahead along the geodesic path, as a multiple of ``N_p D_p``."""
    yield_after: int = 40
    """Steps two touching references may both stall before one of them yields (our addition)."""

    def __post_init__(self) -> None:
        try:
            for name in ("horizon", "faces", "rate_faces", "yield_after"):
                check_int(name, getattr(self, name), 3 if name in ("faces", "rate_faces") else 1)
            for name in ("reference_rate", "disturbance_bound", "carrot_lookahead"):
                value = getattr(self, name)
                if value is not None or name == "carrot_lookahead":
                    check_number(name, value, positive=True)
            check_choice("solver", self.solver, SOLVERS)
            check_bool("carrot", self.carrot)
        except ValueError as err:
            raise ValueError(f"tube: {err}") from None

    def resolved(self, scenario: Scenario) -> TubeSettings:
        """The settings with the scenario-dependent defaults filled in and the rate split checked.

        Raises:
            ValueError: ``reference_rate + D_d > disturbance_bound`` (SPEC 5.4: the reference
                motion and the disturbance push add up, Minkowski sum of discs).
        """
        d_d = disturbance_displacement(scenario)
        rate = 0.4 * scenario.dt * scenario.robot.max_speed if self.reference_rate is None else self.reference_rate
        bound = rate + d_d if self.disturbance_bound is None else self.disturbance_bound
        if rate + d_d > bound * (1.0 + 1e-9):
            raise ValueError(
                f"tube: disturbance_bound: {bound:.6g} m per step is smaller than reference_rate + D_d = "
                f"{rate:.6g} + {d_d:.6g} = {rate + d_d:.6g}; the tube needs D_p + D_d <= D_M (SPEC 5.4)"
            )
        return dataclasses.replace(self, reference_rate=float(rate), disturbance_bound=float(bound))


def disturbance_displacement(scenario: Scenario) -> float:
    """``D_d``: the largest displacement per step the scenario's disturbance can cause (m).

    The largest per-motion bound of the disturbance's kind (its model in
    :mod:`swarm_env.disturbances`): ``magnitude * T`` for additive, ``magnitude * a_1 * T`` for
    multiplicative. Gaussian distributions give their 3-sigma value, not a hard bound.
    """
    return float(np.max(scenario.disturbance.displacement_bound(scenario.robot.v, scenario.dt), initial=0.0))


class TubeMPC(Controller):
    """Tube-based MPC of section 3.4: the auxiliary law tracks references planned by QP (26).

    Args:
        scenario: the task (or its name or path).
        **settings: fields of :class:`TubeSettings`, over ``[controllers.tube]``.

    Attributes:
        tube_radius: ``R_M`` (m), radius of the reachable set for ``disturbance_bound``.
        references: ``(N, 2)`` the references the last :meth:`plan` applied the law against
            (the start positions before the first step); each robot stays within
            ``tube_radius`` of its reference whenever ``|w| <= D_M``.
        problem: the cvxpy problem, built once.

    A plan's ``info`` holds ``references`` ``(N, N_p + 1, 2)`` (the applied ones first, then the
    planned ones), the carrot ``target``, the metrics ``tube_radius`` and ``max_reference_error``
    (the largest distance of a robot from its reference over the episode), and the overlays
    ``references`` and ``tube_radius`` (the tube circles of the figures).
    """

    name = "tube"
    settings_class = TubeSettings

    def __init__(self, scenario: Scenario | str | Path, **settings: Any) -> None:
        super().__init__(scenario)
        sc = self.scenario
        self.settings = build_settings(self.settings_class, self.name, sc, settings).resolved(sc)
        s = self.settings
        self.faces = s.faces
        self.system = SwitchedAffine.from_robot(sc.robot, sc.dt)
        try:
            self.tube_radius = reachable_set(sc, s.disturbance_bound).radius
        except ValueError as err:
            d_d = disturbance_displacement(sc)
            raise ValueError(
                f"tube: {err} (here reference_rate {s.reference_rate:.6g} + the scenario's disturbance bound "
                f"D_d {d_d:.6g} <= disturbance_bound {s.disturbance_bound:.6g}; a smaller reference_rate or "
                "disturbance gives a bounded tube)"
            ) from None
        self._normals = face_normals(s.faces)
        self._obstacle_rho = sc.obstacle_radii + sc.robot.radius + self.tube_radius  # (K,)
        self._pair_rho = 2.0 * (sc.robot.radius + self.tube_radius)
        self.guide: GeodesicGuide | None = None
        if s.carrot:
            # Grow the guide's discs to circumscribe the polytopes, so the carrot path stays
            # outside every face the QP may select.
            rho = self._obstacle_rho.max(initial=0.0)
            extra = rho * (1.0 / math.cos(math.pi / s.faces) - 1.0)
            self.guide = GeodesicGuide(sc, inflation=sc.robot.radius + self.tube_radius + extra)
            # Nearest free node of every grid node: a blocked node's index points outside the discs.
            self._exit_node = distance_transform_edt(self.guide.blocked, return_distances=False, return_indices=True)
        self._lookahead = s.carrot_lookahead * s.horizon * s.reference_rate
        self._build_problem()
        self.reset()

    # --- the QP of eq. (26), built once -------------------------------------------------
    def _build_problem(self) -> None:
        s, sc = self.settings, self.scenario
        n, h, k_obs = sc.n_robots, s.horizon, sc.n_obstacles
        self._pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n)], dtype=np.int64).reshape(-1, 2)
        rows = n * h
        refs = cp.Variable((rows, 2), name="references")  # row i * N_p + (k - 1): p_ref_i(k)
        self._start = cp.Parameter((n, 2), name="start")
        self._target = cp.Parameter((n, 2), name="target")
        robot_of_row = np.repeat(np.arange(n), h)
        expand = sp.csr_matrix((np.ones(rows), (np.arange(rows), robot_of_row)), shape=(rows, n))
        # previous reference of each row: p_ref_i(k - 1), the start for k = 1
        first = np.arange(rows) % h == 0
        shift = sp.csr_matrix(
            (np.ones((~first).sum()), (np.flatnonzero(~first), np.flatnonzero(~first) - 1)), shape=(rows, rows)
        )
        from_start = sp.csr_matrix((np.ones(n), (np.flatnonzero(first), np.arange(n))), shape=(rows, n))
        steps = refs - shift @ refs - from_start @ self._start
        rate_normals = face_normals(s.rate_faces)
        constraints = [steps @ rate_normals.T <= s.reference_rate * math.cos(math.pi / s.rate_faces)]
        self._obs_face = self._obs_offset = self._pair_face = self._pair_offset = None
        if k_obs:
            m = rows * k_obs  # row (i * N_p + k - 1) * K + j
            self._obs_face = cp.Parameter((m, 2), name="obstacle_faces")
            self._obs_offset = cp.Parameter(m, name="obstacle_offsets")
            pick = sp.csr_matrix((np.ones(m), (np.arange(m), np.repeat(np.arange(rows), k_obs))), shape=(m, rows))
            constraints.append(cp.sum(cp.multiply(self._obs_face, pick @ refs), axis=1) >= self._obs_offset)
        if len(self._pairs):
            m = len(self._pairs) * h  # row p * N_p + k - 1
            i_rows = (self._pairs[:, 0:1] * h + np.arange(h)).ravel()
            j_rows = (self._pairs[:, 1:2] * h + np.arange(h)).ravel()
            diff = sp.csr_matrix(
                (np.r_[np.ones(m), -np.ones(m)], (np.r_[np.arange(m), np.arange(m)], np.r_[i_rows, j_rows])),
                shape=(m, rows),
            )
            self._pair_rows = (i_rows, j_rows)
            self._pair_face = cp.Parameter((m, 2), name="pair_faces")
            self._pair_offset = cp.Parameter(m, name="pair_offsets")
            constraints.append(cp.sum(cp.multiply(self._pair_face, diff @ refs), axis=1) >= self._pair_offset)
        cost = cp.sum_squares(refs - expand @ self._target)
        self._refs = refs
        self.problem = cp.Problem(cp.Minimize(cost), constraints)

    def reset(self) -> None:
        """New episode: references back at the start positions, no previous plan."""
        super().reset()
        self.references = self.scenario.starts[:, :2].copy()
        self._reference = self.references.copy()
        self._candidate: np.ndarray | None = None  # (N, N_p, 2)
        self._history = [self._reference.copy()]
        self._stalled = np.zeros(len(self._pairs), dtype=np.int64)
        self._yielding: dict[int, tuple[np.ndarray, int]] = {}  # robot -> (passer's path, steps back)

    # --- one control step ------------------------------------------------------------------
    def plan(self, poses: np.ndarray) -> Plan:
        """Auxiliary law against the current references, then QP (26) for the next ones."""
        s, n, h = self.settings, self.scenario.n_robots, self.settings.horizon
        current = self._reference
        self.references = current.copy()
        motions = auxiliary_motions(poses, current, self.system)[:, None].astype(np.int64)
        candidate = self._candidate if self._candidate is not None else np.repeat(current[:, None], h, axis=1)
        target = self.scenario.goals if self.guide is None else self.guide.carrot(self._exits(current), self._lookahead)
        target = self._deadlock_targets(current, target)
        self._set_parameters(current, target, candidate)
        status = self._solve()
        error = float(np.max(np.linalg.norm(np.asarray(poses)[:, :2] - self.references, axis=1)))
        info: dict[str, Any] = {
            "target": target,
            "metrics": {"tube_radius": Metric(self.tube_radius), "max_reference_error": Metric(error, "max")},
            "overlays": {"references": self.references, "tube_radius": self.tube_radius},
        }
        if status not in ("optimal", "feasible"):
            # Stay put: "stay" is always feasible next time, so forget the old plan too.
            self._candidate = None
            info["references"] = np.repeat(current[:, None], h + 1, axis=1)
            return Plan(motions, float("nan"), status, info=info)
        planned = np.asarray(self._refs.value).reshape(n, h, 2)
        step = planned[:, 0] - current
        length = np.linalg.norm(step, axis=1, keepdims=True)
        planned[:, 0] = current + step * np.minimum(1.0, s.reference_rate / np.maximum(length, 1e-300))
        self._reference = planned[:, 0].copy()
        self._history.append(self._reference.copy())
        self._candidate = np.concatenate([planned[:, 1:], planned[:, -1:]], axis=1)
        info["references"] = np.concatenate([current[:, None], planned], axis=1)
        return Plan(motions, float(self.problem.value), status, info=info)

    def _deadlock_targets(self, current: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Targets after resolving head-on stalls of two references (our addition to the seed).

        Two references pressed against each other's inflated disc while both carrots pull them
        through each other form a local minimum of the convex QP (26), as in a corridor narrower
        than ``2 (R_rob + R_M)``. When both have moved less than ``D_p`` in total over
        ``yield_after`` steps, one of them yields: it backs along its own reference history
        until it is clear of the other's remaining geodesic path. The yielding robot is the one
        whose way back stays farther from the other's way forward.
        """
        s, goals = self.settings, self.scenario.goals
        target = target.copy()
        for robot in list(self._yielding):
            path, back = self._yielding[robot]
            if _distance_to_path(current[robot], path) >= self._pair_rho + s.reference_rate or back >= len(
                self._history
            ):
                del self._yielding[robot]
                continue
            self._yielding[robot] = (path, back + 2)
            target[robot] = self._history[max(len(self._history) - 1 - back, 0)][robot]
        if len(self._pairs) == 0 or self.guide is None or len(self._history) <= s.yield_after:
            return target
        moved = np.linalg.norm(current - self._history[-1 - s.yield_after], axis=1)
        away = np.linalg.norm(current - goals, axis=1) > self.scenario.goal_tolerance
        stuck = (moved < s.reference_rate) & away
        i, j = self._pairs[:, 0], self._pairs[:, 1]
        # Touching along the polytope faces the pair rows use: two references pressed against a
        # face may sit up to 1 / cos(pi / faces) farther apart than the face's inradius.
        gap = np.max((current[i] - current[j]) @ self._normals.T, axis=1)
        touching = gap < self._pair_rho + 2.0 * s.reference_rate
        self._stalled = np.where(touching & stuck[i] & stuck[j], self._stalled + 1, 0)
        for p in np.flatnonzero(self._stalled >= 1):
            a, b = int(i[p]), int(j[p])
            if a in self._yielding or b in self._yielding:
                continue
            paths = {r: self._geodesic_path(current, r) for r in (a, b)}
            history = np.asarray(self._history)
            # Clearance of each one's way back (its history) from the other's way forward.
            back_clear = {r: min(_distance_to_path(q, paths[o]) for q in history[::10, r]) for r, o in ((a, b), (b, a))}
            yielder = a if back_clear[a] >= back_clear[b] else b
            passer = b if yielder == a else a
            self._yielding[yielder] = (paths[passer], 2 * s.yield_after)
            self._stalled[p] = 0
            target[yielder] = self._history[max(len(self._history) - 1 - 2 * s.yield_after, 0)][yielder]
        return target

    def _exits(self, positions: np.ndarray) -> np.ndarray:
        """``(N, 2)`` positions with those inside the guide's grown discs moved to the nearest free node.

        A reference slides along a polytope face, between the face (inradius ``rho``) and the
        guide's circumscribing disc, and may start deeper. Inside a disc the guide's tree leads
        through the obstacle to the rim nearest the goal, so a carrot taken there points into the
        face and the convex QP (26) stalls against it; a carrot taken from the nearest free node
        leads around the obstacle instead.
        """
        guide = self.guide
        if guide is None:
            return positions
        ny, nx = guide.shape
        node = np.rint((positions - guide.origin) / guide.resolution).astype(np.int64)
        ix, iy = np.clip(node[:, 0], 0, nx - 1), np.clip(node[:, 1], 0, ny - 1)
        inside = guide.blocked[iy, ix]
        ex_y, ex_x = self._exit_node[0][iy, ix], self._exit_node[1][iy, ix]
        exits = guide.origin + guide.resolution * np.stack([ex_x, ex_y], axis=-1)
        return np.where(inside[:, None], exits, positions)

    def _geodesic_path(self, current: np.ndarray, robot: int, spacing: float = 0.05) -> np.ndarray:
        """Points every ``spacing`` m along ``robot``'s geodesic path from its reference to its goal."""
        guide = self.guide
        start = self._exits(current)
        total = float(guide.distance(start[:, None])[robot, 0])
        lengths = np.arange(spacing, total + spacing, spacing)
        points = [current[robot]] + [guide.carrot(start, float(length))[robot] for length in lengths]
        return np.asarray(points)

    def _set_parameters(self, start: np.ndarray, target: np.ndarray, candidate: np.ndarray) -> None:
        """Faces from the candidate plan, offsets relaxed where the candidate falls short."""
        self._start.value = start
        self._target.value = target
        flat = candidate.reshape(-1, 2)  # rows i * N_p + k - 1
        if self._obs_face is not None:
            sc = self.scenario
            rel = flat[:, None, :] - sc.obstacle_centers  # (rows, K, 2)
            face = np.argmax(rel @ self._normals.T, axis=-1)  # (rows, K)
            h = self._normals[face]  # (rows, K, 2)
            table = polytope_offsets(sc.obstacle_centers, self._obstacle_rho, self._normals)  # (K, faces)
            offsets = table[np.arange(sc.n_obstacles), face]  # (rows, K): h . c + rho, selected faces
            offsets = np.minimum(offsets, np.einsum("rkd,rd->rk", h, flat))
            self._obs_face.value = h.reshape(-1, 2)
            self._obs_offset.value = offsets.reshape(-1)
        if self._pair_face is not None:
            i_rows, j_rows = self._pair_rows
            rel = flat[i_rows] - flat[j_rows]  # (m, 2)
            face = np.argmax(rel @ self._normals.T, axis=-1)
            h = self._normals[face]
            self._pair_face.value = h
            self._pair_offset.value = np.minimum(self._pair_rho, np.einsum("md,md->m", h, rel))

    def _solve(self) -> str:
        """Solve with the configured solver, then the other; the status of the last attempt."""
        order = [self.settings.solver] + [x for x in SOLVERS if x != self.settings.solver]
        status = "error"
        for solver in order:
            try:
                # cvxpy warns on OPTIMAL_INACCURATE, and numpy on the overflowing objective of
                # a solve that failed; the status below handles both, once per step they would
                # only be noise in a long closed loop.
                with warnings.catch_warnings():
                    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
                    warnings.filterwarnings("ignore", message="overflow encountered", category=RuntimeWarning)
                    if solver == "clarabel":
                        self.problem.solve(solver=cp.CLARABEL)
                    else:
                        self.problem.solve(solver=cp.OSQP, warm_start=True, eps_abs=1e-6, eps_rel=1e-6, polish=True)
            except cp.error.SolverError:
                status = "error"
                continue
            raw = self.problem.status
            if raw == cp.OPTIMAL:
                return "optimal"
            if raw == cp.OPTIMAL_INACCURATE and self._refs.value is not None:
                return "feasible"
            status = "infeasible" if raw in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE) else "error"
        return status


def _distance_to_path(point: np.ndarray, path: np.ndarray) -> float:
    """Distance from ``point`` to the polyline ``path`` ``(P, 2)`` (a single point when ``P = 1``)."""
    line = Point(path[0]) if len(path) == 1 else LineString(path)
    return float(line.distance(Point(point)))
