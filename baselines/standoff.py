"""Stalled robots of the distributed MPC: who is stuck (:class:`StallDetector`), the way out (:func:`solve_jointly`).

Two ways to be stuck. A *standoff* is a Nash point of the per-robot problems: given the others'
plans each robot's best sequence makes no progress, although a joint plan of the robots
concerned would; priority reordering cannot leave it (each robot's answer to the others' plans
is the same in any order). A robot *alone* behind an obstacle sits in a local minimum of its own
cost. Both are left the same way: the robots concerned are solved as one problem by the exact
engine (:func:`baselines.search.solve`), with the geodesic cost-to-go as terminal cost (which
has no minimum behind an obstacle), the robots around them held to their plans.

1. **Detection.** A robot is *stalled* once its distance to its goal has not fallen by more
   than ``tolerance`` below its distance at its last progress for ``steps`` steps while not
   parked (:class:`StallDetector`): slow but steady progress is progress, back and forth is not.
2. **The group.** The stalled robots and their neighbours (:func:`standoff_group`). Without
   the terminal cost, only the stalled robots that have a neighbour: solving a robot alone on
   its own cost leaves its minimum as it is.
3. **The phase.** The group stays together (:class:`Standoffs`) until each of its stalled
   robots has made progress (come closer than where it stalled) or ``joint_steps`` steps have
   passed; then those still stalled count afresh.
4. **The joint sub-problem.** The group's sequences are filtered by the pair constraints (10)
   (tightened as the strategy says) against the neighbours' plans, then the group's joint
   optimum under its own pair constraints and the obstacle constraints is the exact engine's
   (:func:`solve_jointly`), on the robots' costs plus the terminal cost (:class:`GuidedCosts`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from baselines.problem import SwitchingProblem
from baselines.search import Solution, solve
from baselines.settings import SwitchingSettings
from baselines.strategies import Strategies
from swarm_env.scenario import Scenario, scenario_from_dict
from swarm_env.validation import check_int, check_number


class StallDetector:
    """Steps since each robot last made progress towards its goal, counted only while it is not parked.

    Progress is a distance to the goal more than ``tolerance`` below the distance at the robot's
    last progress (its *reference*); a parked robot has none (it starts afresh once pushed out).

    Args:
        steps: ``K``, the steps without progress after which a robot is stalled (>= 1).
        tolerance: the least decrease of the distance that counts as progress (m).

    Attributes:
        waiting: ``(N,)`` steps since each robot's last progress (0 while parked).
        reference: ``(N,)`` each robot's distance at its last progress (``inf`` while parked).
    """

    def __init__(self, steps: int, tolerance: float) -> None:
        self.steps = check_int("stall_steps", steps, 1)
        self.tolerance = check_number("stall_tolerance", tolerance)
        self.waiting = np.zeros(0, dtype=np.int64)
        self.reference = np.zeros(0)

    def reset(self, n_robots: int) -> None:
        """Forget everything: ``n_robots`` robots, none stalled."""
        self.waiting = np.zeros(n_robots, dtype=np.int64)
        self.reference = np.full(n_robots, np.inf)

    def update(self, distance: np.ndarray, parked: np.ndarray) -> np.ndarray:
        """Count one step at goal distances ``distance`` ``(N,)``; ``(N,)`` whether each robot is stalled."""
        progressed = distance < self.reference - self.tolerance
        self.waiting = np.where(progressed | parked, 0, self.waiting + 1)
        self.reference = np.where(parked, np.inf, np.where(progressed, distance, self.reference))
        return self.waiting >= self.steps

    def forgive(self, robots: np.ndarray, distance: np.ndarray) -> None:
        """Start counting ``robots`` afresh from their current ``distance`` (``(N,)``), as if they had progressed."""
        self.waiting[robots] = 0
        self.reference[robots] = distance[robots]


@dataclass
class Phase:
    """One detected standoff (or lone stalled robot) being solved jointly.

    Attributes:
        members: ``(G,)`` the robots solved jointly.
        stalled: ``(A,)`` those that were stalled: the phase ends once each has made progress.
        remaining: steps left before it ends anyway.
        progressed: ``(A,)`` which of ``stalled`` have made progress (or parked) since it began.
    """

    members: np.ndarray
    stalled: np.ndarray
    remaining: int
    progressed: np.ndarray


class Standoffs:
    """The robots solved jointly at each step: the members of every :class:`Phase` under way.

    Args:
        goals: ``(N, 2)`` the robots' goals.
        goal_tolerance: a robot within this distance of its goal is parked (m).
        stall_steps: ``K`` of the :class:`StallDetector`.
        tolerance: its least progress (m).
        joint_steps: the longest a phase lasts (steps).
        alone: whether a stalled robot without neighbours makes a phase of its own.

    Attributes:
        detector: the :class:`StallDetector`.
        phases: the phases under way.
    """

    def __init__(
        self,
        goals: np.ndarray,
        goal_tolerance: float,
        stall_steps: int,
        tolerance: float,
        joint_steps: int,
        alone: bool,
    ) -> None:
        self.goals, self.goal_tolerance, self.alone = goals, goal_tolerance, alone
        self.detector = StallDetector(stall_steps, tolerance)
        self.joint_steps = check_int("joint_steps", joint_steps, 1)
        self.reset()

    def reset(self) -> None:
        """No robot stalled, no phase."""
        self.detector.reset(len(self.goals))
        self.phases: list[Phase] = []

    def step(self, positions: np.ndarray, near: np.ndarray) -> tuple[np.ndarray, bool]:
        """Count one step at ``positions`` ``(N, 2)`` with neighbourhood ``near`` ``(N, N)``.

        Returns:
            The robots to solve jointly this step ``(G,)`` (increasing), and whether a phase began now.
        """
        distance = np.linalg.norm(positions - self.goals, axis=-1)
        self.detector.update(distance, distance <= self.goal_tolerance)
        going: list[Phase] = []
        for phase in self.phases:
            phase.progressed |= self.detector.waiting[phase.stalled] == 0
            if phase.remaining > 0 and not phase.progressed.all():
                going.append(phase)
            else:
                # Over: those still without progress count afresh, K more steps detect them again.
                self.detector.forgive(phase.stalled[~phase.progressed], distance)
        stalled = self.detector.waiting >= self.detector.steps  # after the forgiving
        busy = np.zeros(len(distance), dtype=bool)
        for phase in going:
            busy[phase.members] = True
        fresh = stalled & ~busy
        members = standoff_group(fresh, near, self.alone)
        if len(members):
            engaged = fresh if self.alone else fresh & near.any(axis=1)
            stuck = np.flatnonzero(engaged)
            going.append(Phase(members, stuck, self.joint_steps, np.zeros(len(stuck), dtype=bool)))
        for phase in going:
            phase.remaining -= 1
        self.phases = going
        group = np.unique(np.concatenate([phase.members for phase in going])) if going else np.zeros(0, np.int64)
        return group, len(members) > 0


class GuidedCosts:
    """Costs of the joint sub-problem: each robot's, plus the geodesic terminal cost of its goal.

    One problem per robot, with the guide of its own goal alone (a Dijkstra per goal, as the team's guide
    computes it, so the same costs bit for bit), built the first time the robot stalls: the whole team's guide
    takes a minute at N = 96, one goal a fraction of a second.

    Args:
        scenario: the team's scenario.
        problem: the per-robot problem (its strategies and sequence table are reused).
        settings: its settings (``terminal_weight``, ``guide_inflation``); with ``terminal_cost`` on, the costs
            have the terminal cost already.
    """

    def __init__(self, scenario: Scenario, problem: SwitchingProblem, settings: SwitchingSettings) -> None:
        self.scenario, self.problem, self.settings = scenario, problem, settings
        self.problems: dict[int, SwitchingProblem] = {}

    def __call__(self, positions: np.ndarray, costs: np.ndarray, group: np.ndarray) -> np.ndarray:
        """``(N, S)``: ``costs`` with the terminal cost added for the robots of ``group``."""
        if self.settings.terminal_cost:
            return costs
        joint, problem = costs.copy(), self.problem
        for r in group.tolist():
            if r not in self.problems:
                raw = self.scenario.to_dict()
                raw["robots"] = raw["robots"][r : r + 1]
                settings = dataclasses.replace(self.settings, terminal_cost=True)
                strategies = Strategies(problem.propagation, problem.stage_cost, problem.margin)
                self.problems[r] = SwitchingProblem(scenario_from_dict(raw), settings, strategies, problem.sequences)
            joint[r] = self.problems[r].sequence_costs(positions[r : r + 1])[0]
        return joint


def standoff_group(stalled: np.ndarray, near: np.ndarray, alone: bool = False) -> np.ndarray:
    """The robots of the standoffs: stalled robots (with a neighbour, unless ``alone``) and their neighbours.

    Args:
        stalled: ``(N,)`` booleans.
        near: ``(N, N)`` symmetric neighbourhood (within the communication radius), ``False`` on the diagonal.
        alone: whether a stalled robot without neighbours counts (a group of one).

    Returns:
        ``(G,)`` robot indices, increasing (empty when no stalled robot counts).
    """
    engaged = stalled if alone else stalled & near.any(axis=1)
    return np.flatnonzero(engaged | near[engaged].any(axis=0))


def solve_jointly(
    problem: SwitchingProblem,
    group: np.ndarray,
    positions: np.ndarray,
    costs: np.ndarray,
    feasible: np.ndarray,
    fixed_plans: np.ndarray,
    fixed_positions: np.ndarray,
    deadline: float,
    node_limit: float = math.inf,
) -> Solution:
    """The group's joint optimum with the other robots' plans as constraints.

    Every constraint of the per-robot problems holds: the obstacle constraints (``feasible``,
    tightened by the strategy's margin), the pair constraints (10) between members and against
    every fixed plan, tightened by the strategy's pair margin of the two uncertainties.

    Args:
        problem: the per-robot switching problem (sequence table, uncertainty, margins).
        group: ``(G,)`` the robots solved jointly.
        positions, costs, feasible: the step's ``(N, S, N_p, 2)``, ``(N, S)``, ``(N, S)`` tables of every robot.
        fixed_plans: ``(J, N_p)`` switching sequences of the robots held fixed (the group's neighbours).
        fixed_positions: ``(J, N_p, 2)`` their predicted positions.
        deadline: ``time.perf_counter`` seconds: the wall-clock guard of the search.
        node_limit: branch-and-bound nodes the search may spend.

    Returns:
        The engine's :class:`~baselines.search.Solution` over the group: ``choice`` ``(G,)``
        rows of ``problem.sequences`` (``None`` without a plan, with the reason).
    """
    allowed = feasible[group].copy()  # (G, S)
    unc = problem.propagation.propagate(fixed_plans) if len(fixed_plans) else None  # (J, N_p)
    # One (member, fixed robot) pair at a time: each check is (S, N_p, n), small for any table.
    for g, robot in enumerate(group.tolist()):
        for j in range(len(fixed_plans)):
            allowed[g] &= problem.pair_feasible(positions[robot], problem.uncertainty, fixed_positions[j], unc[j])
    return solve(
        problem,
        positions[group],
        costs[group],
        allowed,
        deadline,
        node_limit=node_limit,
        infeasible_reason="no sequence keeps the neighbours' plans",
    )
