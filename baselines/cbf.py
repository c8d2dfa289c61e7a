"""Discrete-time safety barrier certificates for finite motions (SPEC section 12).

After Wang, Ames, Egerstedt 2017 (the seed's ref. [5]), with the motion set finite: per step
the joint motion minimising ``sum_i DeltaV_{sigma_i}(z_i)``, the auxiliary law's one-step
variation of ``V = |z|^2`` towards the goal (eqs. 20-23, :mod:`baselines.auxiliary`), subject to

``h(x+) >= (1 - gamma) h(x)``

for every robot-obstacle and robot-robot pair. ``h`` is the polytope clearance of eq. (10)
(``max_f h_f . (p - c) - rho``) less the cushion ``margin``, and ``h(x+)`` is taken at the
nominal next position less the disturbance bound ``D_M`` of the chosen motions (of both robots
for a pair): the true next clearance then keeps ``h(x+) >= (1 - gamma) h(x) >= 0``.

The joint problem is the switching engine's with a one-step table (row ``m``: motion ``m``),
the cost ``DeltaV``, and the barrier condition as a state-dependent right-hand side
(:meth:`SwitchingMPC.pair_offset`), so coupled robots are solved jointly and exactly by its
coupled-group search. Spinning keeps ``h(x+) = h(x)``, feasible whenever ``h(x) >= 0``:
under no or multiplicative disturbance the all-spin motion is always a certificate, and the
fallback. Robots that block each other spin forever (no liveness): a deadlock, counted as a
time-out by the evaluator.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from baselines.auxiliary import SwitchedAffine, rotated_coordinates
from baselines.strategies import BallMargin, BallPropagation, Margin, Propagation, StageCost
from baselines.switching import _PRUNE_TOL, SwitchingMPC, SwitchingSettings, _per_motion
from swarm_env.evaluation.controller import Plan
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
    """D_M of the fastest motion (scaled by speed): None from the scenario's disturbance."""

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


class CBFController(SwitchingMPC):
    """Safety barrier certificates over the finite motions, solved jointly on the switching engine.

    Args:
        scenario: a :class:`Scenario`, a built-in name or a path.
        settings: :class:`CBFSettings` overrides.
    """

    name = "cbf"
    settings_class = CBFSettings

    def strategies(self, scenario: Scenario, settings: CBFSettings) -> tuple[Propagation, StageCost, Margin]:
        """The disturbance bound of the chosen motion tightens ``h(x+)`` (eq. 14 for one step)."""
        self.disturbance_bound = _per_motion("disturbance_bound", settings.disturbance_bound, scenario, 1)
        self.system = SwitchedAffine.from_robot(scenario.robot, scenario.dt)
        self._offset = np.zeros((scenario.n_robots, scenario.n_robots))
        self._poses = np.zeros((scenario.n_robots, 3))  # the poses of the step being solved
        return BallPropagation(self.disturbance_bound), StageCost(), BallMargin()

    @staticmethod
    def sequence_table(n_motions: int, horizon: int, blocking: int) -> np.ndarray:
        """``(M, 1)``: one row per motion."""
        return np.arange(n_motions, dtype=np.int64)[:, None]

    def pair_offset(self, a: np.ndarray | int, b: np.ndarray | int) -> np.ndarray | float:
        """``margin + (1 - gamma) h_ab(x)`` of the current step (m)."""
        return self._offset[a, b]

    def _clearances(self, poses: np.ndarray) -> np.ndarray:
        """``h`` of every robot pair at ``poses``, ``(N, N)`` (the polytope clearance less ``margin``)."""
        p = poses[:, :2]
        h = polytope_margin(p[:, None], p[None, :], self._pair_rho, self._normals)
        if not self._symmetric:
            h = np.minimum(h, h.T)
        return h - self.settings.margin

    def obstacle_feasible(self, poses: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """Motions of each robot that keep ``h(x+) >= (1 - gamma) h(x)`` for every obstacle, ``(N, M)``."""
        sc = self.scenario
        if sc.n_obstacles == 0:
            return np.ones(positions.shape[:2], dtype=bool)
        centres, rho = sc.obstacle_centers[None, None], self._obstacle_rho[None, None]
        now = polytope_margin(poses[:, None, :2], centres[0], rho[0], self._normals) - self.settings.margin  # (N, K)
        nxt = polytope_margin(positions[:, :, 0, None, :], centres, rho, self._normals) - self.settings.margin
        nxt = nxt - self._single_margin[None, :, 0, None]  # (N, M, K), less D_M of the motion
        return (nxt >= (1.0 - self.settings.gamma) * now[:, None, :]).all(axis=-1)

    def coupled_pairs(self, positions: np.ndarray, feasible: np.ndarray) -> list[tuple[int, int]]:
        """Pairs whose barrier condition some motions could break: ``gamma h < 2 (reach + D_M)``.

        ``h`` is 1-Lipschitz in the offset of the two positions, which moves by at most
        ``2 reach`` in one step, so a pair with ``gamma h(x) >= 2 reach + 2 max D_M`` keeps the
        condition whatever the two robots do.
        """
        i, j = np.triu_indices(len(positions), k=1)
        h = self._clearances(self._poses)[i, j]
        keep = self.settings.gamma * h < 2.0 * (self._reach + self._single_max) + _PRUNE_TOL
        return list(zip(i[keep].tolist(), j[keep].tolist(), strict=True))

    def plan(self, poses: np.ndarray) -> Plan:
        """The joint motion of least ``sum DeltaV`` keeping every barrier condition; spin when none."""
        poses = np.asarray(poses, dtype=np.float64)
        n = len(poses)
        self._poses = poses
        h = self._clearances(poses)
        # The pair row asks polytope_margin(x+) >= D_M(a) + D_M(b) + offset, i.e. h(x+) >= (1 - gamma) h(x).
        self._offset = self.settings.margin + (1.0 - self.settings.gamma) * h
        positions = self.predict(poses)  # (N, M, 1, 2)
        costs = self.system.delta_v(rotated_coordinates(poses, self.scenario.goals))  # (N, M)
        feasible = self.obstacle_feasible(poses, positions)
        deadline = time.perf_counter() + self.settings.time_limit
        outcome = self.solve(positions, costs, feasible, deadline, "no motion keeping its obstacle certificates")
        if isinstance(outcome, Plan):
            return outcome
        choice, status, info = outcome
        cost = float(costs[np.arange(n), choice].sum())
        return Plan(self.sequences[choice], cost, status, info=info)
