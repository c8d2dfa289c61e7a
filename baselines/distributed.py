"""Distributed switching MPC after Farina, Perizzato, Scattolini 2015 (the seed's ref. [3]), SPEC section 12.

:class:`DistributedMPC`: one small problem per robot against its neighbours' plans, and a joint
sub-problem of the exact engine for the robots of a standoff (:mod:`baselines.standoff`).

No collision (the last check of *Guarantees*, which the joint sub-problem passes too), the safety page's row:

| | no disturbance | bounded multiplicative | bounded additive | Gaussian, multiplicative | Gaussian, additive |
|---|---|---|---|---|---|
| ``distributed``, robust strategy | holds | holds | not guaranteed | holds within 3 sigma | not guaranteed |

Each cell holds at the sampling instants; without disturbance also along the arcs between them (the last check
tests the planned arcs, :mod:`baselines.swept_check`). Additive noise displaces spinning robots: ``swarm-eval
--controller distributed --strategy robust --scenario thesis crowd --disturbance additive --magnitude 0.2 --seeds 0..4
--workers 1`` collides in 1/5 crowd episodes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.mpc import NominalMPC, RobustMPC, StochasticMPC, SwitchingMPC
from baselines.problem import MAX_SEQUENCES, SwitchingProblem
from baselines.settings import StochasticSettings
from baselines.standoff import GuidedCosts, Standoffs, solve_jointly
from baselines.swept_check import ArcCheck
from swarm_env.dynamics import step
from swarm_env.evaluation.controller import SAFE_MOTION, Controller, Metric, Plan, build_settings
from swarm_env.scenario import Scenario
from swarm_env.validation import check_bool, check_choice, check_int, check_number

#: The per-robot problem's strategy (the switching MPC whose cost and constraints each robot uses).
STRATEGIES = {"nominal": NominalMPC, "robust": RobustMPC, "stochastic": StochasticMPC}
ROUNDS = ("sequential", "jacobi")
#: Chunk sizes of a robot's cost-sorted candidates checked against its neighbours, the last one
#: large enough for the whole table.
_CHUNKS = (8, 64, MAX_SEQUENCES)
#: Defaults of :attr:`DistributedSettings.stall_steps` (results/distributed, its own layouts: K = 30, 100 and 300
#: all succeed on 20/20, the protocol alone 18/20; 30 starts twice the phases, 300 parks later) and ``joint_steps``
#: (1.7 m of travel at full speed, past any generated obstacle).
STALL_STEPS, JOINT_STEPS = 100, 100


@dataclass(frozen=True)
class DistributedSettings(StochasticSettings):
    """Distributed switching MPC settings: the switching settings of the chosen strategy, and the protocol."""

    strategy: str = "nominal"
    """Each robot's problem: "nominal" (9)-(10), "robust" (11)-(14) or "stochastic" (15)-(19)."""
    rounds: str = "sequential"
    """"sequential": robots solve in priority order, each seeing the plans solved before it this step;
    "jacobi": all solve at once against last step's plans, then conflicting robots re-solve in priority order."""
    communication_radius: float | None = None
    """Robots farther apart ignore each other (m); None: the smallest radius that keeps every pair that can meet
    within the horizon in contact (the guarantee holds only then)."""
    disturbance_bound: float | None = None
    """D_M of the robust strategy: None from the scenario's disturbance; a number is the bound of the most displaced
    motion, spread as the disturbance kind says."""
    stall_steps: int = STALL_STEPS
    """``K``: a robot not parked whose distance to its goal has not decreased for this many steps is stalled, and
    solved jointly with its neighbours; 0: never (the protocol alone)."""
    stall_tolerance: float = 1e-4
    """Progress is a distance to the goal more than this below the distance at the robot's last progress (m)."""
    joint_steps: int = JOINT_STEPS
    """The longest a stalled robot and its neighbours stay in their joint sub-problem (steps); sooner once each
    stalled robot of it has made progress."""
    stall_terminal_cost: bool = True
    """The joint sub-problem adds the geodesic terminal cost (terminal_weight, guide_inflation), which has no
    minimum behind an obstacle, and a stalled robot without neighbours is a sub-problem of its own; False: the
    per-robot costs alone, and only stalled robots with neighbours."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_int("stall_steps", self.stall_steps, 0)
        check_number("stall_tolerance", self.stall_tolerance)
        check_int("joint_steps", self.joint_steps, 1)
        check_bool("stall_terminal_cost", self.stall_terminal_cost)
        check_choice("strategy", self.strategy, tuple(STRATEGIES))
        check_choice("rounds", self.rounds, ROUNDS)
        if self.communication_radius is not None:
            check_number("communication_radius", self.communication_radius, positive=True)
        if self.disturbance_bound is not None:
            check_number("disturbance_bound", self.disturbance_bound)
        if self.solver != "enumeration":
            raise ValueError(f"solver: each robot's problem is one argmin; expected 'enumeration', got {self.solver!r}")
        check_int("horizon", self.horizon, 2)


class DistributedMPC(Controller):
    """Distributed switching MPC: one small problem per robot, neighbours' plans as constraints.

    **Per robot.** Robot ``i`` enumerates its own ``M^N_p`` switching sequences (the engine's
    table, rotated and shifted, one broadcast for the whole team), with the chosen strategy's
    stage cost and obstacle constraints, and keeps those whose predicted positions satisfy the
    pair constraint (10) (tightened as the strategy says) against the predicted plan of every
    neighbour within ``communication_radius``; it takes the cheapest. A neighbour's plan is its
    latest communicated sequence: the one it solved earlier this step (sequential rounds) or
    last step's, **shifted one step with a spinning tail** and rolled out from its current
    pose. The work of robot ``i`` depends on its neighbours and obstacles nearby, not on ``N``.

    **Rounds.** ``sequential``: robots solve one after the other in priority order, each seeing
    the new plans of those before it. ``jacobi``: every robot solves against last step's shifted
    plans at once (parallel in principle), then every robot whose new plan conflicts with a
    neighbour's new plan re-solves against the current plans, in priority order; each re-solve
    removes that robot's conflicts without creating others, so the repair ends.

    **Stalls.** Shifted plans keep robots from freezing for want of a plan (recursive
    feasibility, below), and the priority order ages (robots longest without progress solve
    first). Neither leaves a *standoff*, where given the others' plans each robot's best move is
    to spin in any order (two robots 1 cm apart beside an obstacle in
    ``random:N=24,obstacles=6,seed=2``, steps 199 to 1,500), nor a robot alone in a local minimum
    of its cost behind an obstacle. So a robot not parked whose distance to its goal has not
    fallen by more than ``stall_tolerance`` for ``stall_steps`` steps (``K``) is *stalled*; it
    and its neighbours are solved **jointly** by the exact engine
    (:func:`baselines.standoff.solve_jointly`), first in the step, against the other
    neighbours' shifted plans, with the geodesic terminal cost added (``stall_terminal_cost``),
    until each stalled robot has made progress or for ``joint_steps`` steps at most; the other
    robots then solve against the joint plan. The joint problem has every constraint of the
    per-robot problems (obstacles; pairs among the group and against the fixed plans, tightened
    alike). Its search spends at most ``node_limit`` nodes and stops at the ``time_limit`` guard
    (the per-robot problems are one argmin each, nothing to bound): a budget that ends it gives
    the best plan found and names the step's status; no plan at all leaves the step to the
    protocol. ``stall_steps = 0`` is the protocol alone, step for step; a run without a stall is
    the same with the detector on. Records count ``standoffs`` (detections), ``standoff_steps``
    and ``standoff_robots_max``. The defaults are measured in results/distributed
    (``python -m baselines.experiments.deadlock``).

    **Where it still fails.** Progress is not guaranteed. The joint problem sees ``N_p`` steps
    and the terminal cost ignores the other robots: a group whose optimum is to wait (a passage
    held by robots outside it) waits, and once the phase ends the protocol can return to the
    same stall (a livelock, detected again ``K`` steps later). Without the terminal cost the
    joint optimum itself can be to spin: the two robots above, started where they stand, under
    bounded multiplicative noise 0.4 and the robust tightening, never move with
    ``stall_terminal_cost = False`` and leave with it
    (``tests/test_distributed.py::test_a_tight_standoff_under_the_robust_tightening_needs_the_terminal_cost``).
    Time-outs count what remains.

    **Guarantees.** (i) *No collision, ever*, under no or bounded multiplicative disturbance
    with the robust strategy, when the robots start outside each other's polytopes and the
    communication radius is the default: after the rounds, a last check spins every robot whose
    next position breaks an obstacle or pair constraint against the others' next positions, or
    whose planned arc to it meets another's or an obstacle (:mod:`baselines.swept_check`), to a
    fixpoint; spinning robots are never displaced, every moving robot keeps every (tightened)
    constraint at the next step and, without disturbance, no two arcs meet between the instants.
    The check runs after the joint sub-problem too, and does not depend on how the plans were
    found. (ii) *Recursive feasibility* of each robot's problem in sequential rounds without
    disturbance and with ``blocking = 1``: shifted plans are jointly feasible, so each robot's
    shifted plan is a candidate, and the group's shifted plans are a feasible point of the joint
    sub-problem. (iii) No optimality: the joint plan is a Nash-like point of the priority order
    (a standoff's group: the joint optimum of the group, given the others' plans), not the
    centralised optimum; no guarantee of reaching the goals.

    Args:
        scenario: a :class:`Scenario`, a built-in name or a path.
        settings: :class:`DistributedSettings` overrides.

    Attributes:
        problem: each robot's switching problem (the chosen strategy's), solved one robot at a time.
        communication_radius: robots farther apart ignore each other (m).
        standoffs: the standoff detector and its joint phases (``None`` with ``stall_steps = 0``).
    """

    name = "distributed"
    settings_class = DistributedSettings

    def __init__(self, scenario: Scenario | str | Path, **settings: Any) -> None:
        super().__init__(scenario)
        self.settings = build_settings(self.settings_class, self.name, self.scenario, settings)
        self.faces = self.settings.faces
        self.problem: SwitchingProblem = self._strategy(self.settings).problem
        problem = self.problem
        # Two robots can meet within the horizon only when their reachable discs, grown by the
        # n-gon's circumradius and the largest pair margin, overlap; one more step of motion on
        # each side keeps every such pair in contact one step before it can meet.
        step_reach = float(np.linalg.norm(problem.offsets[:, 0], axis=-1).max())
        contact = 2 * (problem.reach + step_reach) + problem.pair_rho / problem.cos_half + float(problem.pair_max.max())
        radius = self.settings.communication_radius
        self.communication_radius = contact if radius is None else radius
        self._guided = GuidedCosts(self.scenario, problem, self.settings)
        self._arcs = ArcCheck(self.scenario)
        steps = self.settings.stall_steps
        self.standoffs = (
            Standoffs(
                self.scenario.goals,
                self.scenario.goal_tolerance,
                steps,
                self.settings.stall_tolerance,
                self.settings.joint_steps,
                alone=self.settings.stall_terminal_cost,
            )
            if steps
            else None
        )
        self.reset()

    def _strategy(self, settings: DistributedSettings) -> SwitchingMPC:
        """The switching MPC of the chosen strategy (its scenario table included), whose problem each robot solves."""
        shared = {
            k: getattr(settings, k)
            for k in ("horizon", "faces", "blocking", "prune", "terminal_cost", "terminal_weight", "guide_inflation")
        }
        if settings.strategy == "robust":
            shared["disturbance_bound"] = settings.disturbance_bound
        elif settings.strategy == "stochastic":
            shared.update(
                epsilon=settings.epsilon,
                quantile=settings.quantile,
                initial_variance=settings.initial_variance,
                variance=settings.variance,
            )
        return STRATEGIES[settings.strategy](self.scenario, **shared)

    def reset(self) -> None:
        super().reset()
        n, horizon = self.scenario.n_robots, self.settings.horizon
        self._plans = np.full((n, horizon), SAFE_MOTION, dtype=np.int64)  # latest communicated sequences
        self._best_distance = np.full(n, np.inf)
        self._waiting = np.zeros(n, dtype=np.int64)
        if self.standoffs is not None:
            self.standoffs.reset()

    def _priority(self, poses: np.ndarray) -> np.ndarray:
        """Robots in solving order: longest without progress first (deadlock breaking), then by index."""
        distance = np.linalg.norm(poses[:, :2] - self.scenario.goals, axis=-1)
        progressed = distance < self._best_distance - 1e-4
        self._waiting = np.where(progressed, 0, self._waiting + 1)
        self._best_distance = np.minimum(self._best_distance, distance)
        return np.lexsort((np.arange(len(poses)), -self._waiting))

    def _roll_out(self, poses: np.ndarray, sequences: np.ndarray) -> np.ndarray:
        """Positions ``(N, N_p, 2)`` of sequences ``(N, N_p)`` from ``poses``, eq. (8)."""
        robot, out = self.scenario.robot, np.empty((*sequences.shape, 2))
        current = poses
        for k in range(sequences.shape[1]):
            current = step(current, robot.v[sequences[:, k]], robot.omega[sequences[:, k]], self.scenario.dt)
            out[:, k] = current[:, :2]
        return out

    def plan(self, poses: np.ndarray) -> Plan:
        """One step of the protocol.

        Returns:
            :class:`Plan` with status ``"feasible"`` (``"node_limit"`` or ``"time_limit"`` when that budget
            ended the joint sub-problem's search); ``info`` holds the rounds' re-solves (``resolved``), the
            robots spun by the last check (``spun``), the priority ``order``, the robots solved jointly
            (``standoff``) and, with standoffs detected (``stall_steps > 0``), the ``metrics`` of the episode record.
        """
        start = time.perf_counter()
        poses = np.asarray(poses, dtype=np.float64)
        problem = self.problem
        positions = problem.predict(poses)  # (N, S, N_p, 2)
        costs = problem.sequence_costs(positions)  # (N, S)
        feasible = problem.obstacle_feasible(poses, positions)  # (N, S)
        shifted = np.concatenate([self._plans[:, 1:], np.full((len(poses), 1), SAFE_MOTION)], axis=1)
        plans = shifted.copy()
        plan_positions = self._roll_out(poses, plans)
        gap = np.linalg.norm(poses[:, None, :2] - poses[None, :, :2], axis=-1)
        near = (gap <= self.communication_radius) & ~np.eye(len(poses), dtype=bool)
        neighbours = [np.flatnonzero(row) for row in near]
        order = self._priority(poses)
        choice = np.zeros(len(poses), dtype=np.int64)
        group, detected = self.standoffs.step(poses[:, :2], near) if self.standoffs else (np.zeros(0, int), False)
        status, rounds_order = "feasible", order
        if len(group):
            # The group goes first, as one robot: its joint plan keeps the neighbours' shifted plans,
            # and every other robot then solves against it in the rounds below.
            ingroup = np.zeros(len(poses), dtype=bool)
            ingroup[group] = True
            fixed = np.flatnonzero(near[group].any(axis=0) & ~ingroup)
            deadline = start + self.settings.time_limit
            solution = solve_jointly(
                problem,
                group,
                positions,
                self._guided(positions, costs, group) if self.settings.stall_terminal_cost else costs,
                feasible,
                plans[fixed],
                plan_positions[fixed],
                deadline,
                self.settings.node_limit,
            )
            if solution.choice is None:
                group = group[:0]  # no joint plan within the budget: this step is the protocol's alone
            else:
                choice[group] = solution.choice
                plans[group], plan_positions[group] = (
                    problem.sequences[solution.choice],
                    positions[group, solution.choice],
                )
                rounds_order = order[~ingroup[order]]
                if solution.status != "optimal":
                    status = solution.status  # "node_limit" or "time_limit": the best joint plan found

        def solve(i: int) -> int:
            return self._solve_one(i, neighbours[i], positions, costs, feasible, plans, plan_positions)

        resolved = 0
        if self.settings.rounds == "sequential":
            for i in rounds_order.tolist():
                choice[i] = solve(i)
                plans[i], plan_positions[i] = problem.sequences[choice[i]], positions[i, choice[i]]
        else:
            for i in rounds_order.tolist():
                choice[i] = solve(i)  # every robot sees last step's shifted plans only (and a standoff's joint plan)
            plans, plan_positions = problem.sequences[choice], positions[np.arange(len(poses)), choice]
            for i in rounds_order.tolist():
                if not self._consistent(i, neighbours[i], plans, plan_positions):
                    choice[i] = solve(i)
                    plans[i], plan_positions[i] = problem.sequences[choice[i]], positions[i, choice[i]]
                    resolved += 1
        spun = self._spin_unsafe(poses, plans, plan_positions, feasible, choice, neighbours, order)
        self._plans = plans
        cost = float(costs[np.arange(len(poses)), choice].sum())
        info: dict[str, Any] = {"resolved": resolved, "spun": spun, "order": order, "standoff": group.tolist()}
        if self.standoffs is not None:
            info["metrics"] = {
                "standoffs": Metric(int(detected), "sum", None),
                "standoff_steps": Metric(int(len(group) > 0), "sum", None),
                "standoff_robots_max": Metric(len(group), "max", None),
            }
        return Plan(plans.copy(), cost, status, info=info)

    def _solve_one(
        self,
        i: int,
        neighbours: np.ndarray,
        positions: np.ndarray,
        costs: np.ndarray,
        feasible: np.ndarray,
        plans: np.ndarray,
        plan_positions: np.ndarray,
    ) -> int:
        """Robot ``i``'s cheapest sequence that keeps its constraints against the neighbours' plans; spin if none."""
        problem = self.problem
        candidates = np.flatnonzero(feasible[i])
        if not len(neighbours):
            return int(candidates[np.argmin(costs[i, candidates])]) if len(candidates) else 0
        # Cheapest first, in chunks: the pair check usually accepts one of the first few, so the
        # rest of the table is never checked. The stable sort keeps argmin's lowest-index tie rule.
        candidates = candidates[np.argsort(costs[i, candidates], kind="stable")]
        unc = problem.propagation.propagate(plans[neighbours])[None]  # (1, J, N_p)
        others = plan_positions[neighbours][None]  # (1, J, N_p, 2)
        start = 0
        for size in _CHUNKS:
            chunk = candidates[start : start + size]
            if not len(chunk):
                break
            ok = problem.pair_feasible(positions[i, chunk][:, None], problem.uncertainty[chunk][:, None], others, unc)
            hit = np.flatnonzero(ok.all(axis=1))
            if len(hit):
                return int(chunk[hit[0]])
            start += size
        return 0  # row 0 spins throughout

    def _consistent(self, i: int, neighbours: np.ndarray, plans: np.ndarray, plan_positions: np.ndarray) -> bool:
        problem = self.problem
        if not len(neighbours):
            return True
        unc = problem.propagation.propagate(plans[np.r_[i, neighbours]])
        ok = problem.pair_feasible(plan_positions[i][None], unc[:1], plan_positions[neighbours], unc[1:])
        return bool(ok.all())

    def _spin_unsafe(
        self,
        poses: np.ndarray,
        plans: np.ndarray,
        plan_positions: np.ndarray,
        feasible: np.ndarray,
        choice: np.ndarray,
        neighbours: list[np.ndarray],
        order: np.ndarray,
    ) -> list[int]:
        """Spin every robot whose next step breaks a constraint, or whose arc meets another's, until none does."""
        problem, spun, rank = self.problem, [], np.argsort(order)

        def spin(i: int) -> None:
            plans[i], plan_positions[i], choice[i] = SAFE_MOTION, poses[i, :2], 0
            spun.append(i)

        changed = True
        while changed:
            count = len(spun)
            unc, nxt = problem.propagation.propagate(plans[:, :1]), plan_positions[:, :1]  # (N, 1) at the next step
            for i in range(len(poses)):
                if plans[i, 0] == SAFE_MOTION:
                    continue  # not displaced at the next step: the moving robots check against it
                nb, ok = neighbours[i], feasible[i, choice[i]]
                if ok and len(nb):
                    ok = problem.pair_feasible(nxt[i, None], unc[i, None], nxt[nb], unc[nb])
                if not np.all(ok):
                    spin(i)
            if len(spun) == count:  # every next position keeps its constraints: now along the arcs to them
                for i in self._arcs.dipping(poses, plans[:, 0], plan_positions[:, 0], rank).tolist():
                    spin(i)
            changed = len(spun) > count
        return spun
