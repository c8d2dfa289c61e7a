"""Discrete-time safety barrier certificates for finite motions (SPEC section 12).

After Wang, Ames, Egerstedt 2017 (the seed's ref. [5]), with the motion set finite: per step
the joint motion minimising ``sum_i DeltaV_{sigma_i}(z_i)``, the auxiliary law's one-step
variation of ``V = |z|^2`` towards the goal (eqs. 20-23, :mod:`baselines.auxiliary`), subject to

``h(x+) >= (1 - gamma) h(x)``

for every robot-obstacle and robot-robot pair. ``h`` is the polytope clearance of eq. (10)
(``max_f h_f . (p - c) - rho``) less the cushion ``margin``, and ``h(x+)`` is taken at the
nominal next position less the disturbance bound ``D_M`` of the chosen motions (of both robots
for a pair): the true next clearance then keeps ``h(x+) >= (1 - gamma) h(x) >= 0``.

The joint problem is a :class:`~baselines.problem.SwitchingProblem` with a one-step table
(row ``m``: motion ``m``), the cost ``DeltaV``, and the barrier condition as a state-dependent
right-hand side (the ``pair_offsets`` of :func:`baselines.search.solve`), so coupled robots are
solved jointly and exactly by the engine's coupled-group search. Spinning keeps
``h(x+) = h(x)``, feasible whenever ``h(x) >= 0``: under no or multiplicative disturbance the
all-spin motion is always a certificate, and the fallback. Robots that block each other spin
forever (no liveness): a deadlock, counted as a time-out by the evaluator.

What it guarantees, by disturbance (the safety table of the site's safety page; collisions at
the sampling instants): none and bounded multiplicative, holds; bounded additive, not
guaranteed (spinning drifts: at additive 0.2, 2/5 crowd episodes collide); Gaussian
multiplicative, holds within 3 sigma; Gaussian additive, not guaranteed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.auxiliary import SwitchedAffine, rotated_coordinates
from baselines.mpc import group_solver
from baselines.problem import PRUNE_TOL, SwitchingProblem, first_motion_table
from baselines.search import solve
from baselines.settings import SwitchingSettings
from baselines.strategies import BallMargin, BallPropagation, StageCost, Strategies, per_motion
from swarm_env.evaluation.controller import Controller, Plan, build_settings
from swarm_env.geometry import polytope_margin
from swarm_env.scenario import Scenario
from swarm_env.validation import check_number


@dataclass(frozen=True)
class CBFSettings(SwitchingSettings):
    """Barrier certificate settings (``[controllers.cbf]``)."""

    horizon: int = 1
    """One step: the certificate constrains the next state only."""
    gamma: float = 0.2
    """Decay rate ``gamma`` in ``(0, 1]`` of ``h(x+) >= (1 - gamma) h(x)``: smaller keeps robots farther apart."""
    margin: float = 0.0
    """Cushion subtracted from every clearance (m), on top of the disturbance bound."""
    disturbance_bound: float | None = None
    """D_M of the most displaced motion, spread as the disturbance kind says: None from the scenario's disturbance."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.horizon != 1:
            raise ValueError(f"horizon: the certificate is one step; expected 1, got {self.horizon!r}")
        check_number("gamma", self.gamma, positive=True)
        if self.gamma > 1:
            raise ValueError(f"gamma: expected a rate in (0, 1], got {self.gamma!r}")
        check_number("margin", self.margin)
        if self.disturbance_bound is not None:
            check_number("disturbance_bound", self.disturbance_bound)


class CBFController(Controller):
    """Safety barrier certificates over the finite motions, solved jointly on the switching engine.

    Args:
        scenario: a :class:`Scenario`, a built-in name or a path.
        settings: :class:`CBFSettings` overrides.

    Attributes:
        problem: the one-step program: row ``m`` of its table is motion ``m``.
        disturbance_bound: ``(M,)`` the ``D_M`` of each motion.
        group_solver: the solver of the coupled groups (from ``settings.solver``).
    """

    name = "cbf"
    settings_class = CBFSettings

    def __init__(self, scenario: Scenario | str | Path, **settings: Any) -> None:
        super().__init__(scenario)
        sc = self.scenario
        self.settings = build_settings(self.settings_class, self.name, sc, settings)
        self.faces = self.settings.faces
        # The disturbance bound of the chosen motion tightens h(x+) (eq. 14 for one step).
        self.disturbance_bound = per_motion("disturbance_bound", self.settings.disturbance_bound, sc, 1)
        design = Strategies(BallPropagation(self.disturbance_bound), StageCost(), BallMargin())
        self.problem = SwitchingProblem(sc, self.settings, design, first_motion_table(sc.robot.n_motions, 1))
        self.group_solver = group_solver(self.settings.solver)
        self.system = SwitchedAffine.from_robot(sc.robot, sc.dt)

    def clearances(self, poses: np.ndarray) -> np.ndarray:
        """``h`` of every robot pair at ``poses``, ``(N, N)`` (the polytope clearance less ``margin``)."""
        problem = self.problem
        p = poses[:, :2]
        h = polytope_margin(p[:, None], p[None, :], problem.pair_rho, problem.normals)
        if not problem.symmetric:
            h = np.minimum(h, h.T)
        return h - self.settings.margin

    def obstacle_feasible(self, poses: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """Motions of each robot that keep ``h(x+) >= (1 - gamma) h(x)`` for every obstacle, ``(N, M)``."""
        sc, problem = self.scenario, self.problem
        if sc.n_obstacles == 0:
            return np.ones(positions.shape[:2], dtype=bool)
        normals = problem.normals
        centres, rho = sc.obstacle_centers[None, None], problem.obstacle_rho[None, None]
        now = polytope_margin(poses[:, None, :2], centres[0], rho[0], normals) - self.settings.margin  # (N, K)
        nxt = polytope_margin(positions[:, :, 0, None, :], centres, rho, normals) - self.settings.margin
        nxt = nxt - problem.single_margin[None, :, 0, None]  # (N, M, K), less D_M of the motion
        return (nxt >= (1.0 - self.settings.gamma) * now[:, None, :]).all(axis=-1)

    def coupled_pairs(self, clearances: np.ndarray) -> list[tuple[int, int]]:
        """Pairs whose barrier condition some motions could break: ``gamma h < 2 (reach + D_M)``.

        ``h`` is 1-Lipschitz in the offset of the two positions, which moves by at most
        ``2 reach`` in one step, so a pair with ``gamma h(x) >= 2 reach + 2 max D_M`` keeps the
        condition whatever the two robots do.

        Args:
            clearances: ``(N, N)`` the pairs' ``h`` at the current poses (:meth:`clearances`).
        """
        i, j = np.triu_indices(len(clearances), k=1)
        reach = self.problem.reach + self.problem.single_max
        keep = self.settings.gamma * clearances[i, j] < 2.0 * reach + PRUNE_TOL
        return list(zip(i[keep].tolist(), j[keep].tolist(), strict=True))

    def plan(self, poses: np.ndarray) -> Plan:
        """The joint motion of least ``sum DeltaV`` keeping every barrier condition; spin when none."""
        poses = np.asarray(poses, dtype=np.float64)
        n = len(poses)
        h = self.clearances(poses)
        # The pair row asks polytope_margin(x+) >= D_M(a) + D_M(b) + offset, i.e. h(x+) >= (1 - gamma) h(x).
        offsets = self.settings.margin + (1.0 - self.settings.gamma) * h
        positions = self.problem.predict(poses)  # (N, M, 1, 2)
        costs = self.system.delta_v(rotated_coordinates(poses, self.scenario.goals))  # (N, M)
        feasible = self.obstacle_feasible(poses, positions)
        deadline = time.perf_counter() + self.settings.time_limit
        solution = solve(
            self.problem,
            positions,
            costs,
            feasible,
            deadline,
            node_limit=self.settings.node_limit,
            group_solver=self.group_solver,
            pairs=self.coupled_pairs(h),
            pair_offsets=offsets,
            infeasible_reason="no motion keeping its obstacle certificates",
        )
        if solution.choice is None:
            return Plan.fallback(n, self.settings.horizon, status=solution.status, **solution.info)
        cost = float(costs[np.arange(n), solution.choice].sum())
        return Plan(self.problem.sequences[solution.choice], cost, solution.status, info=solution.info)
