"""A safety shield over any controller or policy (SPEC section 10), on the switching engine.

Given the joint motion a controller proposes, the shield returns it unchanged when it is safe,
and otherwise the safe joint motion that overrides the fewest robots (ties: the higher policy
probability where the controller gives one, :meth:`probabilities`; else the lower one-step
nominal cost ``|p_i(1) - goal_i|^2``). The search is the switching engine's own, exact:
coupled groups, branch-and-bound with lazily added pair constraints, over a sequence table of
``M`` rows, "motion ``m`` now, then spin" (:func:`baselines.problem.first_motion_table`), with
the cost ``BIG * [m != proposed] + tie-break``: :class:`Shield`.

Safe means, with ``horizon = H``: the nominal positions of "the proposal, then ``H - 1`` steps
of spinning" satisfy the polytope constraints (10) at each of those ``H`` steps, tightened by the
error ball of eq. (12), ``R(k) = D_M(m) + (k - 1) D_M(spin)`` per robot and the sum of both
balls per pair (eq. 14). Spinning does not move the nominal position, so the last step binds:
a margin of ``D_M(m) + (H - 1) D_M(spin)``. The true positions stay outside every polytope
grown by what is left of the ball, hence outside every disc: no collision. A failed proposal
(the inner plan infeasible or without a plan, or the inner controller raising) is applied as
every robot spinning, and is shielded like any other proposal.

**What is guaranteed**, for bounded noise (a robot's error after motion ``m`` at most
``D_M(m)``, in any direction):

- After every step at which the shield finds a safe joint motion, no robot collides, and from
  the true state spinning cannot collide for ``H - 1`` more steps whatever the noise (clearance
  ``>= (H - 1) D_M(spin)`` to obstacles, ``2 (H - 1) D_M(spin)`` between robots). Where it finds
  none, every robot spins (a fallback, counted), so a collision needs ``H`` consecutive steps
  without a safe joint motion.
- *No or multiplicative disturbance*: spinning is never displaced (``D_M(spin) = 0``), so the
  all-spin joint motion is always safe and every step has a safe joint motion: from any state
  outside every polytope, no collision ever happens, whatever the policy (one-step safety is
  recursively feasible; ``H = 1`` suffices and a larger ``H`` changes nothing).
- *Additive disturbance*: spinning drifts by ``D_d`` per step, so no ``H`` makes the rule
  recursively feasible: the guarantee lasts ``H`` steps after the last safe joint motion, not
  forever.
- *Gaussian disturbance*: no bound; ``D_M`` is the 3-sigma value (the scenario's
  ``displacement_bound``), so the above holds on the steps where every draw lies within 3 sigma
  (a 2-D draw leaves that disc with probability ``e^-4.5 = 1.1 %`` per robot-step).

| | none | bounded multiplicative | bounded additive | Gaussian |
|---|---|---|---|---|
| shield | holds | holds | for ``H`` steps after the last safe joint motion; not forever | holds within 3 sigma |

Tests that try to break each cell (``tests/test_safety_table.py``): random, seeking (each robot
the motion nearest to a collision), always-failing and greedy proposers, errors uniform,
Gaussian cut at 3 sigma and adversarial (full length towards the nearest obstacle or robot),
from fuzzed crowded states (hypothesis), every built-in scenario and generated layouts; every
approved step is checked against the clearance above, every collision against the ``H``
consecutive fallbacks. Counterexamples of "not forever" (additive 0.05 m/s is ``D_d = 5 mm``):
``swarm-eval --controller greedy --shield --scenario thesis --disturbance additive --magnitude 0.05
--seeds 3 --workers 1`` collides at step 126, after 2 steps without a safe joint motion
(``H = 1``, a test); with ``--shield-horizon 3`` the same command on ``--scenario thesis crowd
--seeds 0..4`` has none, but ``--scenario crowd --magnitude 0.15 --seeds 0`` (``H = 3``)
collides at step 148, after 18 such steps.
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
            problem,
            positions,
            costs,
            feasible,
            deadline,
            group_solver=self.group_solver,
            node_limit=self.settings.node_limit,
            infeasible_reason=reason,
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
