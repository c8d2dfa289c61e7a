"""The switching MPCs of SPEC 5.1-5.3 (sections 3.1-3.3): controllers on the switching engine.

Each controller builds one :class:`~baselines.problem.SwitchingProblem` from its settings and
its design (:meth:`SwitchingMPC.strategies`) and, every step, takes the exact joint optimum of
:func:`baselines.search.solve`. The three differ only by their strategies
(:mod:`baselines.strategies`):

| controller | propagation | stage cost | margin |
|---|---|---|---|
| :class:`NominalMPC` | none | eq. (9) | none |
| :class:`RobustMPC` | ball radius ``R_t``, eq. (11)-(12) | worst case, eq. (13) | ``R_t``, eq. (14) |
| :class:`StochasticMPC` | variance ``Sigma``, eq. (15) | expectation, eq. (16) | chance, eq. (18)-(19) |

A new design is a subclass with a ``name``, a ``settings_class`` and :meth:`SwitchingMPC.strategies`.

What each guarantees, by disturbance (the safety table of the site's safety page, each cell
tried by the test named there; collisions at the sampling instants):

| controller | none | bounded multiplicative | bounded additive | Gaussian multiplicative | Gaussian additive |
|---|---|---|---|---|---|
| nominal | holds | not guaranteed | not guaranteed | not guaranteed | not guaranteed |
| robust | holds | holds | not guaranteed | holds within 3 sigma | not guaranteed |
| stochastic | holds | chance constraints | not guaranteed | chance constraints | not guaranteed |

"Holds" rests on the all-spin sequence adding no uncertainty (spinning is never displaced
without disturbance or under multiplicative noise), so it is always feasible; under additive
noise spinning drifts and recursive feasibility is lost.
"""

from __future__ import annotations

import time
from abc import abstractmethod
from pathlib import Path
from typing import Any

import numpy as np

from baselines.branch_and_bound import GroupSearch
from baselines.problem import SwitchingProblem
from baselines.search import GroupSolverFactory, solve
from baselines.settings import RobustSettings, StochasticSettings, SwitchingSettings
from baselines.strategies import (
    BallMargin,
    BallPropagation,
    ChanceMargin,
    ExpectedCost,
    Margin,
    Propagation,
    StageCost,
    Strategies,
    VariancePropagation,
    WorstCaseCost,
    per_motion,
)
from swarm_env.evaluation.controller import Controller, Plan, build_settings
from swarm_env.scenario import Scenario


def group_solver(solver: str) -> GroupSolverFactory:
    """The coupled-group solver named by :attr:`SwitchingSettings.solver`.

    Raises:
        ValueError: an unknown name.
    """
    if solver == "enumeration":
        return GroupSearch
    if solver == "milp":
        from baselines.milp import MILPGroupSearch  # cvxpy loads only when the MILP is asked for

        return MILPGroupSearch
    raise ValueError(f"solver: expected 'enumeration' or 'milp', got {solver!r}")


class SwitchingMPC(Controller):
    """A switching MPC: the exact joint optimum of its :class:`SwitchingProblem` every step.

    Subclasses only pick the settings class and the three strategies (:meth:`strategies`).

    Args:
        scenario: a :class:`Scenario`, a built-in name or a path.
        settings: overrides of the scenario's ``[controllers.<name>]`` settings.

    Attributes:
        problem: the program: sequence table, per-step tables, pair constraints.
        group_solver: the solver of the coupled groups (from ``settings.solver``; a
            :class:`baselines.milp.MILPGroupSearch` subclass adds constraints).
    """

    settings_class: type[SwitchingSettings] = SwitchingSettings

    def __init__(self, scenario: Scenario | str | Path, **settings: Any) -> None:
        super().__init__(scenario)
        self.settings = build_settings(self.settings_class, self.name, self.scenario, settings)
        self.faces = self.settings.faces
        self.problem = SwitchingProblem(self.scenario, self.settings, self.strategies(self.scenario, self.settings))
        self.group_solver: GroupSolverFactory = group_solver(self.settings.solver)

    @abstractmethod
    def strategies(self, scenario: Scenario, settings: SwitchingSettings) -> Strategies:
        """The design: uncertainty propagation, stage cost and margin."""

    def plan(self, poses: np.ndarray) -> Plan:
        """Exact joint optimum of the switching integer program at ``poses`` (``(N, 3)``).

        Returns:
            :class:`Plan` with ``motions`` ``(N, N_p)``, ``cost`` (the objective), ``status``
            (``"optimal"``, ``"node_limit"`` or ``"time_limit"``; or a failure, see
            :class:`~baselines.search.Solution`) and ``predicted``
            ``(N, N_p + 1, 3)``; ``info`` holds the sizes of the groups solved jointly, the
            branch-and-bound node count, the rounds of constraint generation and
            ``sequence_index``, the row of ``problem.sequences`` chosen for each robot.
        """
        poses = np.asarray(poses, dtype=np.float64)
        deadline = time.perf_counter() + self.settings.time_limit
        problem = self.problem
        positions = problem.predict(poses)  # (N, S, N_p, 2)
        costs = problem.sequence_costs(positions)  # (N, S)
        feasible = problem.obstacle_feasible(poses, positions)  # (N, S)
        solution = solve(
            problem,
            positions,
            costs,
            feasible,
            deadline,
            node_limit=self.settings.node_limit,
            group_solver=self.group_solver,
        )
        choice = solution.choice
        if choice is None:
            return Plan.fallback(len(poses), self.settings.horizon, status=solution.status, **solution.info)
        cost = float(costs[np.arange(len(poses)), choice].sum())
        info = {**solution.info, "sequence_index": choice}
        predicted = problem.predicted_poses(poses, positions, choice)
        return Plan(problem.sequences[choice], cost, solution.status, predicted, info=info)


class NominalMPC(SwitchingMPC):
    """Nominal switching MPC, section 3.1: cost (9), untightened polytopes (10)."""

    name = "nominal"
    settings_class = SwitchingSettings

    def strategies(self, scenario: Scenario, settings: SwitchingSettings) -> Strategies:
        """No uncertainty, cost (9), no tightening."""
        return Strategies(Propagation(), StageCost(), Margin())


class RobustMPC(SwitchingMPC):
    """Robust switching MPC, section 3.2: error ball (11)-(12), worst-case cost (13), tightening (14).

    ``D_M`` per motion comes from the scenario's disturbance
    (:meth:`~swarm_env.dynamics.Disturbance.displacement_bound`) unless ``disturbance_bound``
    is given.

    Attributes:
        disturbance_bound: ``(M,)`` the ``D_M`` of each motion.
    """

    name = "robust"
    settings_class = RobustSettings

    def strategies(self, scenario: Scenario, settings: RobustSettings) -> Strategies:
        """Error ball radius ``R_t`` (12), worst-case cost (13), tightening by ``R_t`` (14).

        ``cost="nominal"`` swaps (13) for (9) and ``tightening=False`` swaps (14) for (10): the
        two halves of the robust design, each alone, for the ablation.
        """
        self.disturbance_bound = per_motion("disturbance_bound", settings.disturbance_bound, scenario, 1)
        cost = WorstCaseCost() if settings.cost == "worst_case" else StageCost()
        margin = BallMargin() if settings.tightening else Margin()
        return Strategies(BallPropagation(self.disturbance_bound), cost, margin)


class StochasticMPC(SwitchingMPC):
    """Stochastic switching MPC, section 3.3: variance (15), expected cost (16), chance constraints (18)-(19).

    ``Sigma_D`` per motion comes from the scenario's disturbance
    (:meth:`~swarm_env.dynamics.Disturbance.variance`) unless ``variance`` is given.

    Attributes:
        variance: ``(M,)`` the per-axis ``Sigma_D`` of each motion.
    """

    name = "stochastic"
    settings_class = StochasticSettings

    def strategies(self, scenario: Scenario, settings: StochasticSettings) -> Strategies:
        """Variance (15), expected cost (16), chance constraints (18)-(19)."""
        self.variance = per_motion("variance", settings.variance, scenario, 2)
        return Strategies(
            VariancePropagation(self.variance, settings.initial_variance),
            ExpectedCost(),
            ChanceMargin(settings.epsilon, settings.quantile),
        )
