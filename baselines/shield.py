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

**In continuous time.** Safe also asks that the first step keeps every disc clearance
``>= 0`` all along the arcs of eq. (8), whatever the error (held over the step, it grows as
``tau D_M(m)``): :func:`swarm_env.swept.chord_lower_bound` of the relative chord, both arcs'
deviation from their chords and the growing error, per robot and motion against the obstacles
(:meth:`Shield.swept_obstacle_safe`, into the feasible motions) and per pair and joint motion
(:meth:`Shield.swept_pair_safe`). The engine's optimum is checked against the pair condition;
where it breaks it, the groups joined to the breach are solved again exactly with the condition
in the branch-and-bound's pair test (:class:`SweptGroupSearch`), so the result is still the
fewest overrides. Pairs already in collision are not checked. The ``H - 1`` spinning steps
need nothing more: the nominal position stays and the error balls only grow, so the
constraint at step ``H`` covers them. At ``T = 0.1 s`` the condition rarely binds; at ``T = 1 s``
it refuses two robots driving through each other between two clear instants
(``tests/test_continuous_time.py``).

| | no disturbance | bounded multiplicative | bounded additive | Gaussian, multiplicative | Gaussian, additive |
|---|---|---|---|---|---|
| shield | holds | holds | for H steps (--shield-horizon H), not forever [a] | holds within 3 sigma | not guaranteed |

Each cell is a claim at the sampling instants and along the arcs between them ([a]: the
counterexamples below; "holds within 3 sigma": on the steps where every draw lies within the
3-sigma disc).

Tests that try to break each cell (``tests/test_safety_table.py``): random, seeking (each robot
the motion nearest to a collision), always-failing and greedy proposers, errors uniform,
Gaussian cut at 3 sigma and adversarial (full length towards the nearest obstacle or robot),
from fuzzed crowded states (hypothesis), every built-in scenario and generated layouts; every
approved step is checked against the clearance above, every collision against the ``H``
consecutive fallbacks. Counterexamples of "not forever" [a] (additive 0.05 m/s is ``D_d = 5 mm``):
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

from baselines.branch_and_bound import GroupSearch
from baselines.mpc import group_solver
from baselines.problem import SwitchingProblem, first_motion_table
from baselines.search import Solution, components, solve
from baselines.settings import SwitchingSettings
from baselines.strategies import BallMargin, BallPropagation, StageCost, Strategies, per_motion
from swarm_env.evaluation.controller import APPLIED_STATUSES, SAFE_MOTION, Controller, Metric, Plan, build_settings
from swarm_env.evaluation.runner import plan_problem
from swarm_env.scenario import Scenario, load_scenario
from swarm_env.swept import chord_lower_bound, deviation_bounds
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
        # Along the first step (swarm_env.swept): each motion's arc deviation trapezoid, and the
        # start clearance beyond which no step can come below zero (chord, error, deviation).
        robot = sc.robot
        self.slope, self.height = deviation_bounds(robot.v, robot.omega, sc.dt)  # (M,) each
        chord = np.linalg.norm(self.problem.offsets[:, 0], axis=-1)  # (M,): row m moves by motion m first
        self.swept_reach = float(np.max(chord + self.disturbance_bound + self.height))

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
        feasible = problem.obstacle_feasible(poses, positions) & self.swept_obstacle_safe(poses, positions)  # (N, M)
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
        if solution.choice is not None:
            pair_safe = self.swept_pair_safe(poses, positions)
            if pair_safe is not None:
                solution = self._swept_repair(solution, pair_safe, positions, costs, feasible, deadline)
        if solution.choice is None:
            return np.full(n, SAFE_MOTION), solution.status, solution.info
        return problem.sequences[solution.choice, 0], solution.status, solution.info

    def swept_obstacle_safe(self, poses: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """``(N, M)`` bool: the motions whose first step stays clear of every obstacle throughout (swept).

        The error grows as ``tau D_M(m)`` over the step, so the true path lies within the arc's
        deviation plus ``tau D_M(m)`` of the nominal chord (:func:`~swarm_env.swept.chord_lower_bound`).
        Obstacles the robot already touches, and those beyond a step's reach, are not checked;
        the spinning steps after the first keep the nominal position, inside error balls that
        only grow, which the constraint at step ``H`` covers.
        """
        sc = self.scenario
        ok = np.ones(positions.shape[:2], dtype=bool)
        if sc.n_obstacles == 0:
            return ok
        offset = poses[:, None, :2] - sc.obstacle_centers  # (N, K, 2)
        rho = sc.obstacle_radii + sc.robot.radius
        clear = np.hypot(offset[..., 0], offset[..., 1]) - rho
        i, k = np.nonzero((clear >= 0.0) & (clear < self.swept_reach))
        if len(i):
            delta = positions[i, :, 0] - poses[i, None, :2]  # (Q, M, 2)
            low = chord_lower_bound(offset[i, k][:, None], delta, self.disturbance_bound, self.slope, self.height)
            np.logical_and.at(ok, i, low >= rho[k][:, None])
        return ok

    def swept_pair_safe(self, poses: np.ndarray, positions: np.ndarray) -> np.ndarray | None:
        """``(N, N, M, M)`` bool: the joint first motions of each pair whose paths keep ``2 R_rob`` apart all along.

        The relative path lies within both arcs' deviations plus ``tau (D_M(m) + D_M(m'))`` of
        the relative chord (:func:`~swarm_env.swept.chord_lower_bound`). Pairs already in
        collision, and pairs farther apart than one step can close, are all ``True``; ``None``
        when every pair is.
        """
        n, m = positions.shape[:2]
        rel = poses[:, None, :2] - poses[None, :, :2]  # (N, N, 2)
        clear = np.hypot(rel[..., 0], rel[..., 1]) - self.problem.pair_rho
        i, j = np.nonzero(np.triu((clear >= 0.0) & (clear < 2.0 * self.swept_reach), k=1))
        if not len(i):
            return None
        delta = positions[:, :, 0] - poses[:, None, :2]  # (N, M, 2)
        bound, slope, height = self.disturbance_bound, self.slope, self.height
        low = chord_lower_bound(
            rel[i, j][:, None, None],
            delta[i][:, :, None] - delta[j][:, None, :],
            bound[:, None] + bound[None, :],
            slope[:, None] + slope[None, :],
            height[:, None] + height[None, :],
        )  # (Q, M, M)
        safe = low >= self.problem.pair_rho
        if safe.all():
            return None
        table = np.ones((n, n, m, m), dtype=bool)
        table[i, j], table[j, i] = safe, safe.transpose(0, 2, 1)
        return table

    def _swept_repair(
        self,
        solution: Solution,
        pair_safe: np.ndarray,
        positions: np.ndarray,
        costs: np.ndarray,
        feasible: np.ndarray,
        deadline: float,
    ) -> Solution:
        """The optimum with the pair conditions along the first step, from the engine's optimum without them.

        Where the engine's choice keeps them it is that optimum (an optimum of a relaxation
        that is feasible). Otherwise the robots joined to a breach by coupled pairs or by pairs
        with a condition are solved again, exactly, by the branch-and-bound with the condition
        in its pair test (:class:`SweptGroupSearch`); the other groups keep the engine's choice,
        which no constraint links to them.
        """
        choice = solution.choice.copy()
        breached = ~pair_safe[np.arange(len(choice))[:, None], np.arange(len(choice))[None, :], choice[:, None], choice]
        if not breached.any():
            return solution
        conditioned = np.argwhere(np.triu(~pair_safe.all(axis=(2, 3)), k=1))
        edges = np.array(sorted({*map(tuple, conditioned.tolist()), *self.problem.coupled_pairs(positions, feasible)}))
        touched = set(np.flatnonzero(breached.any(axis=1)).tolist())
        info = dict(solution.info)
        nodes = int(info.get("nodes", 0))
        for group in components(len(choice), edges):
            if not touched.intersection(group):
                continue
            members = set(group)
            group_edges = [(a, b) for a, b in edges.tolist() if a in members]
            search = SweptGroupSearch(pair_safe, self.problem, group, group_edges, positions, costs, feasible)
            picked, limit = search.run(deadline, self.settings.node_limit - nodes)
            nodes += search.nodes
            if picked is None:
                reason = "no joint motion keeps clear along the step" if limit is None else f"{limit} in the repair"
                return Solution(None, "infeasible" if limit is None else limit, {"reason": reason, "nodes": nodes})
            choice[group] = picked
        info.update(nodes=nodes, swept_repair=True)
        return Solution(choice, solution.status, info)


class SweptGroupSearch(GroupSearch):
    """The branch-and-bound of one coupled group, whose pair test also asks the first step's condition along the arcs.

    Args:
        pair_safe: ``(N, N, M, M)`` from :meth:`Shield.swept_pair_safe` (rows of the shield's
            table are its motions).
        *args: those of :class:`~baselines.branch_and_bound.GroupSearch`.
    """

    def __init__(self, pair_safe: np.ndarray, *args: Any) -> None:
        super().__init__(*args)
        self.pair_safe = pair_safe

    def rows(self, r: int, pos: np.ndarray, q: int, width: int) -> np.ndarray:
        """:meth:`GroupSearch.rows` and the condition along the first step."""
        sampled = super().rows(r, pos, q, width)
        return sampled & self.pair_safe[r, q][np.ix_(self.cand[r][pos], self.cand[q][:width])]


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
        problem = plan_problem(proposal, len(poses), self.scenario.robot.n_motions)
        if problem is not None:  # motions the env cannot apply are a failed proposal, recorded as one
            self.stats.errors.append(problem)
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
