"""A safety shield over any controller or policy (SPEC section 10), on the switching engine.

Given the joint motion a controller proposes, the shield returns it unchanged when it is safe,
and otherwise the safe joint motion that overrides the fewest robots (ties: the higher policy
probability where the controller gives one, :meth:`probabilities`; else the lower one-step
nominal cost ``|p_i(1) - goal_i|^2``). The search is the switching engine's own, exact:
coupled groups, branch-and-bound with lazily added pair constraints, over a sequence table of
``M`` rows, "motion ``m`` now, then spin" (:meth:`_ShieldEngine.sequence_table`), with the cost
``BIG * [m != proposed] + tie-break``.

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
from typing import Any

import numpy as np

from baselines.strategies import BallMargin, BallPropagation, Margin, Propagation, StageCost
from baselines.switching import SwitchingMPC, SwitchingSettings, _per_motion
from swarm_env.evaluation.controller import APPLIED_STATUSES, SAFE_MOTION, Controller, Plan
from swarm_env.scenario import Scenario
from swarm_env.validation import check_per_motion

#: Cost of one override; the tie-breaks of a whole team stay far below it.
OVERRIDE_COST = 1e6
#: Smallest probability used in the ``-log p`` tie-break (keeps it finite and below OVERRIDE_COST).
MIN_PROBABILITY = 1e-12


@dataclass(frozen=True)
class ShieldSettings(SwitchingSettings):
    """Settings of the shield (``[controllers.shield]`` of a scenario)."""

    horizon: int = 1
    """Steps the check covers: the proposed motion, then spinning (1 suffices under multiplicative disturbance)."""
    disturbance_bound: float | tuple[float, ...] | None = None
    """D_M per step: None from the scenario's disturbance; a number for the fastest motion (scaled by speed);
    a list, one per motion."""

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "disturbance_bound", check_per_motion("disturbance_bound", self.disturbance_bound))


class _ShieldEngine(SwitchingMPC):
    """The switching engine over the sequences "motion m, then spin", with the robust margin (14)."""

    name = "shield"
    settings_class = ShieldSettings

    def strategies(self, scenario: Scenario, settings: ShieldSettings) -> tuple[Propagation, StageCost, Margin]:
        self.disturbance_bound = _per_motion("disturbance_bound", settings.disturbance_bound, scenario, 1)
        return BallPropagation(self.disturbance_bound), StageCost(), BallMargin()

    @staticmethod
    def sequence_table(n_motions: int, horizon: int, blocking: int) -> np.ndarray:
        """``(M, H)``: row ``m`` applies motion ``m`` at step 0 and spins afterwards."""
        table = np.full((n_motions, horizon), SAFE_MOTION, dtype=np.int64)
        table[:, 0] = np.arange(n_motions)
        return table

    def shield(
        self, poses: np.ndarray, proposed: np.ndarray, preference: np.ndarray | None
    ) -> tuple[np.ndarray, str, dict[str, Any]]:
        """The safe joint motion closest to ``proposed`` ``(N,)``: ``(motions (N,), status, info)``.

        Args:
            poses: ``(N, 3)`` current poses.
            proposed: ``(N,)`` the controller's motions.
            preference: ``(N, M)`` the policy's probabilities, or ``None``.
        """
        n = len(poses)
        positions = self.predict(poses)  # (N, M, H, 2)
        feasible = self.obstacle_feasible(poses, positions)  # (N, M)
        if self.disturbance_bound[SAFE_MOTION] == 0.0:
            feasible[:, SAFE_MOTION] = True  # spinning is never displaced: always safe (multiplicative)
        if preference is None:
            tie = ((positions[:, :, 0, :] - self.scenario.goals[:, None, :]) ** 2).sum(axis=-1)
        else:
            tie = -np.log(np.clip(preference, MIN_PROBABILITY, 1.0))
        costs = OVERRIDE_COST * (np.arange(self.scenario.robot.n_motions)[None, :] != proposed[:, None]) + tie
        outcome = self.solve(
            positions, costs, feasible, time.perf_counter() + self.settings.time_limit, "no safe motion"
        )
        if isinstance(outcome, Plan):
            return np.full(n, SAFE_MOTION), outcome.status, outcome.info
        choice, status, info = outcome
        return self.sequences[choice, 0], status, info


class ShieldedController(Controller):
    """Any controller behind the shield: its proposals pass unchanged when safe (SPEC section 10).

    ``swarm-eval --shield`` wraps the chosen controllers with this class (entry point group
    ``swarm_env.wrappers``). The plan's ``info["overridden"]`` marks the robots whose motion
    was replaced; the evaluator counts them.

    Args:
        controller: the controller or policy to shield.
        **settings: :class:`ShieldSettings` (also from the scenario's ``[controllers.shield]``).
    """

    settings_class = ShieldSettings

    def __init__(self, controller: Controller, **settings: Any) -> None:
        super().__init__(controller.scenario)
        self.inner = controller
        self.name = f"{controller.name}+shield"
        self.engine = _ShieldEngine(controller.scenario, **settings)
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
        """The inner controller's plan, its first motions shielded."""
        proposal = self.inner.plan(poses)
        if proposal.status not in APPLIED_STATUSES:
            return proposal  # the evaluator spins every robot, which the shield would allow anyway
        probabilities = getattr(self.inner, "probabilities", None)
        preference = probabilities(poses) if callable(probabilities) else None
        proposed = proposal.motions[:, 0]
        start = time.perf_counter()
        motions, status, search = self.engine.shield(poses, proposed, preference)
        self.shield_ms.append((time.perf_counter() - start) * 1e3)
        info = {**proposal.info, "overridden": motions != proposed, "shield_status": status}
        if status not in APPLIED_STATUSES:
            return Plan.fallback(len(poses), status=status, **info, **search)
        if not info["overridden"].any():
            return dataclasses.replace(proposal, info=info)
        return Plan(motions[:, None].astype(np.int64), proposal.cost, "feasible", info=info)
