"""A safety shield over any controller or policy (SPEC section 10), on the switching engine.

Given the joint motion a controller proposes, the shield returns it unchanged when it is safe,
and otherwise the safe joint motion that overrides the fewest robots (ties: the higher policy
probability where the controller gives one, :meth:`probabilities`; else the lower one-step
nominal cost ``|p_i(1) - goal_i|^2``). The search is the switching engine's own, exact:
coupled groups, branch-and-bound with lazily added pair constraints, over a sequence table of
``M`` rows, "motion ``m`` now, then spin" (:func:`baselines.problem.first_motion_table`), with
the cost ``BIG * [m != proposed] + tie-break``: :class:`Shield`.

Safe means: the next nominal positions satisfy the polytope constraints (10) with the robust
margin (14) of the disturbance bound, ``D_M(m)`` per robot and ``D_M(m_i) + D_M(m_j)`` per pair,
so the true positions stay outside every polytope (hence outside every disc: no collision).

**What is guaranteed.**

- *Multiplicative disturbance* (bounded): spinning never displaces a robot (``D_M(spin) = 0``),
  so spinning is always allowed and the all-spin joint motion is always safe: from any state
  outside every polytope, the shield keeps every later state outside every polytope, forever
  (one-step safety is recursively feasible). Collisions cannot happen, whatever the policy.
- *Additive disturbance* (bounded, ``D_d`` per step in every motion): spinning drifts, so no
  one-step rule is recursively feasible. With ``horizon = H`` the shield checks the proposed
  motion followed by ``H - 1`` steps of spinning, with the error ball growing by ``D_d`` every
  step (eq. 12): whenever a safe joint motion exists, no collision can occur within the next
  ``H`` steps. When none exists (a robot within ``H D_d`` of a polytope), every robot spins and
  the step is counted as ``infeasible`` (a fallback); no guarantee holds from there.
- *Gaussian disturbances* have no bound; the shield uses the 3-sigma value as ``D_M`` (the
  scenario's ``displacement_bound``): a guarantee only on the event that the noise stays
  within 3 sigma.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.mpc import group_solver
from baselines.problem import SwitchingProblem, first_motion_table
from baselines.search import solve
from baselines.settings import SwitchingSettings
from baselines.strategies import BallMargin, BallPropagation, StageCost, Strategies, per_motion
from swarm_env.evaluation.controller import APPLIED_STATUSES, SAFE_MOTION, Controller, Metric, Plan, build_settings
from swarm_env.scenario import Scenario, load_scenario
from swarm_env.validation import check_per_motion

#: Cost of one override; the tie-breaks of a whole team stay far below it.
OVERRIDE_COST = 1e6
#: Smallest probability used in the ``-log p`` tie-break (keeps it finite and below OVERRIDE_COST).
MIN_PROBABILITY = 1e-12


@dataclass(frozen=True)
class ShieldSettings(SwitchingSettings):
    """Settings of the shield (``[controllers.shield]`` of a scenario)."""

    horizon: int = 1
    """Steps H the check covers: the proposed motion, then H - 1 steps of spinning (1 suffices under multiplicative
    disturbance)."""
    disturbance_bound: float | tuple[float, ...] | None = None
    """D_M per step: None from the scenario's disturbance; a number for the most displaced motion, spread as the
    disturbance kind says (scaled by speed when multiplicative, the same in every motion when additive); a list,
    one per motion."""

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "disturbance_bound", check_per_motion("disturbance_bound", self.disturbance_bound))


class Shield:
    """The shield's search: the switching engine over the sequences "motion m, then spin", margin (14).

    Args:
        scenario: the task whose robots are shielded.
        **settings: :class:`ShieldSettings` overrides (over the scenario's ``[controllers.shield]``).

    Attributes:
        settings: the :class:`ShieldSettings`.
        disturbance_bound: ``(M,)`` the ``D_M`` of each motion.
        problem: the program of ``M`` rows, "motion ``m`` now, then spin".
        group_solver: the solver of the coupled groups (from ``settings.solver``).
    """

    name = "shield"

    def __init__(self, scenario: Scenario | str | Path, **settings: Any) -> None:
        self.scenario = load_scenario(scenario)
        sc = self.scenario
        self.settings = build_settings(ShieldSettings, self.name, sc, settings)
        self.disturbance_bound = per_motion("disturbance_bound", self.settings.disturbance_bound, sc, 1)
        design = Strategies(BallPropagation(self.disturbance_bound), StageCost(), BallMargin())
        table = first_motion_table(sc.robot.n_motions, self.settings.horizon)
        self.problem = SwitchingProblem(sc, self.settings, design, table)
        self.group_solver = group_solver(self.settings.solver)

    def shield(
        self, poses: np.ndarray, proposed: np.ndarray, preference: np.ndarray | None
    ) -> tuple[np.ndarray, str, dict[str, Any]]:
        """The safe joint motion closest to ``proposed`` ``(N,)``: ``(motions (N,), status, info)``.

        Args:
            poses: ``(N, 3)`` current poses.
            proposed: ``(N,)`` the controller's motions.
            preference: ``(N, M)`` the policy's probabilities, or ``None``.
        """
        n, problem = len(poses), self.problem
        positions = problem.predict(poses)  # (N, M, H, 2)
        feasible = problem.obstacle_feasible(poses, positions)  # (N, M)
        if self.disturbance_bound[SAFE_MOTION] == 0.0:
            feasible[:, SAFE_MOTION] = True  # spinning is never displaced: always safe (multiplicative)
        if preference is None:
            tie = ((positions[:, :, 0, :] - self.scenario.goals[:, None, :]) ** 2).sum(axis=-1)
        else:
            tie = -np.log(np.clip(preference, MIN_PROBABILITY, 1.0))
        costs = OVERRIDE_COST * (np.arange(self.scenario.robot.n_motions)[None, :] != proposed[:, None]) + tie
        deadline = time.perf_counter() + self.settings.time_limit
        reason = "no safe motion"
        solution = solve(
            problem, positions, costs, feasible, deadline, group_solver=self.group_solver, infeasible_reason=reason
        )
        if solution.choice is None:
            return np.full(n, SAFE_MOTION), solution.status, solution.info
        return problem.sequences[solution.choice, 0], solution.status, solution.info


class ShieldedController(Controller):
    """Any controller behind the shield: its proposals pass unchanged when safe (SPEC section 10).

    ``swarm-eval --shield`` wraps the chosen controllers with this class (entry point group
    ``swarm_env.wrappers``). The plan's ``info["overridden"]`` marks the robots whose motion
    was replaced, and its metrics ``overridden_robot_steps`` and ``override_rate`` (their share
    of the episode's robot-steps) go into the episode record, beside the inner controller's.

    Args:
        controller: the controller or policy to shield.
        **settings: :class:`ShieldSettings` (also from the scenario's ``[controllers.shield]``).
    """

    settings_class = ShieldSettings

    def __init__(self, controller: Controller, **settings: Any) -> None:
        super().__init__(controller.scenario)
        self.inner = controller
        self.name = f"{controller.name}+shield"
        self.engine = Shield(controller.scenario, **settings)
        self.faces = self.engine.settings.faces
        self.settings = self.engine.settings
        self.shield_ms: list[float] = []  # the shield's own time per step of the episode

    @property
    def settings_dict(self) -> dict[str, Any]:
        return {**self.inner.settings_dict, "shield": dataclasses.asdict(self.settings)}

    def reset(self) -> None:
        super().reset()
        self.inner.reset()
        self.shield_ms = []

    def seed(self, seed: int) -> None:
        self.inner.seed(seed)

    def plan(self, poses: np.ndarray) -> Plan:
        """The inner controller's plan, its first motions shielded.

        A proposal that failed (a status that is not applied, or an exception) is applied as every
        robot spinning, and that joint motion is shielded like any other: under additive noise
        spinning drifts and may be unsafe while a safe joint motion exists. When the shield keeps
        the all-spin, the inner plan is returned (its status counts the fallback); when it
        overrides it, the plan is ``"feasible"`` and ``info["inner_status"]`` keeps the failure.
        """
        try:
            proposal = self.inner.plan(poses)
        except Exception as err:  # noqa: BLE001 - a failed proposal is shielded, not passed through
            self.stats.errors.append(f"{type(err).__name__}: {err}")
            proposal = Plan.fallback(len(poses), status="error")
        failed = proposal.status not in APPLIED_STATUSES
        probabilities = getattr(self.inner, "probabilities", None)
        preference = probabilities(poses) if callable(probabilities) and not failed else None
        proposed = np.full(len(poses), SAFE_MOTION, dtype=np.int64) if failed else proposal.motions[:, 0]
        start = time.perf_counter()
        motions, status, search = self.engine.shield(poses, proposed, preference)
        self.shield_ms.append((time.perf_counter() - start) * 1e3)
        overridden = motions != proposed
        count = int(np.count_nonzero(overridden))
        metrics = {
            **proposal.info.get("metrics", {}),
            "overridden_robot_steps": Metric(count, "sum", digits=None),
            "override_rate": Metric(count, "rate", digits=5),
        }
        info = {**proposal.info, "overridden": overridden, "shield_status": status, "metrics": metrics}
        if failed:
            info["inner_status"] = proposal.status
        if status not in APPLIED_STATUSES:
            return dataclasses.replace(Plan.fallback(len(poses), status=status), info={**info, **search})
        if not count:
            return dataclasses.replace(proposal, info=info)
        return Plan(motions[:, None].astype(np.int64), proposal.cost, "feasible", info=info)
