"""Distributed switching MPC (SPEC section 12): no collision on layouts no other test uses."""

from __future__ import annotations

import time

import numpy as np
import pytest

from baselines.distributed import DistributedMPC
from baselines.standoff import StallDetector, Standoffs, solve_jointly, standoff_group
from swarm_env.evaluation.runner import run_episode
from swarm_env.scenario import load_scenario, scenario_from_dict


@pytest.mark.parametrize("rounds", ["sequential", "jacobi"])
def test_distributed_never_collides_on_fresh_layouts(rounds):
    sc = load_scenario("random:N=12,obstacles=8,arena=5.66,seed=103")
    episode = run_episode(DistributedMPC(sc, rounds=rounds), sc, 0, max_steps=400)
    assert episode.record["collisions"] == 0


def test_robust_strategy_never_collides_under_bounded_disturbance():
    sc = load_scenario("random:N=12,obstacles=8,arena=5.66,seed=104").with_overrides(
        disturbance="multiplicative", distribution="bounded", magnitude=0.4
    )
    episode = run_episode(DistributedMPC(sc, strategy="robust"), sc, 0, max_steps=400)
    assert episode.record["collisions"] == 0


@pytest.mark.slow
def test_96_robots_without_collision():
    # the step time against T = 100 ms is measured by benchmarks/scaling.py, not asserted here
    sc = load_scenario("random:N=96,obstacles=8,arena=16,seed=105")
    episode = run_episode(DistributedMPC(sc), sc, 0, max_steps=300)
    assert episode.record["collisions"] == 0 and episode.record["min_robot_clearance"] >= 0


@pytest.mark.slow
def test_96_robots_on_the_generators_default_arena_without_collision():
    # The name as it stands: the default arena grows with the team (16 m for 96 robots).
    sc = load_scenario("random:N=96,obstacles=8,seed=7")
    episode = run_episode(DistributedMPC(sc), sc, 0, max_steps=200)
    assert episode.record["collisions"] == 0


def test_each_robot_takes_the_cheapest_sequence_that_keeps_its_constraints():
    # The chunked search against the full table: argmin of the cost over every sequence that is
    # obstacle-feasible and pair-feasible against every neighbour's plan (row 0 if none is).
    sc = load_scenario("random:N=24,obstacles=2,seed=11")
    ctrl = DistributedMPC(sc)
    problem, poses = ctrl.problem, sc.starts.copy()
    poses[1::2, :2] = poses[0::2, :2] + [0.13, 0.0]  # pairs 0.13 m apart: outside the 0.119 m n-gon, but crowded
    rng = np.random.default_rng(0)
    positions = problem.predict(poses)
    costs, feasible = problem.sequence_costs(positions), problem.obstacle_feasible(poses, positions)
    plans = problem.sequences[rng.integers(len(problem.sequences), size=len(poses))]
    plan_positions = positions[
        np.arange(len(poses)), [int(np.flatnonzero((problem.sequences == p).all(1))[0]) for p in plans]
    ]
    checked = 0
    for i in range(len(poses)):
        others = np.flatnonzero(np.arange(len(poses)) != i)
        unc = problem.propagation.propagate(plans[others])
        ok = feasible[i] & problem.pair_feasible(
            positions[i][:, None], problem.uncertainty[:, None], plan_positions[others][None], unc[None]
        ).all(axis=1)
        expected = int(np.argmin(np.where(ok, costs[i], np.inf))) if ok.any() else 0
        assert ctrl._solve_one(i, others, positions, costs, feasible, plans, plan_positions) == expected
        checked += bool(ok.any()) and not ok[np.argmin(np.where(feasible[i], costs[i], np.inf))]
    assert checked > 0  # some robot's cheapest sequence was ruled out by a neighbour


@pytest.mark.parametrize(
    "settings,field",
    [
        ({"rounds": "gauss"}, "rounds"),
        ({"strategy": "tube"}, "strategy"),
        ({"stall_steps": -1}, "stall_steps"),
        ({"stall_steps": 2.5}, "stall_steps"),
        ({"stall_steps": True}, "stall_steps"),
        ({"stall_tolerance": -0.1}, "stall_tolerance"),
        ({"stall_tolerance": float("nan")}, "stall_tolerance"),
        ({"joint_steps": 0}, "joint_steps"),
        ({"joint_steps": "20"}, "joint_steps"),
        ({"node_limit": 0}, "node_limit"),
        ({"time_limit": 0.0}, "time_limit"),
    ],
)
def test_bad_settings_name_the_field(settings, field):
    with pytest.raises(ValueError, match=field):
        DistributedMPC("thesis", **settings)


# -- standoffs ---------------------------------------------------------------------------------

#: Robots 4 and 15 of ``random:N=24,obstacles=6,seed=2`` at step 250 of the protocol alone, with the
#: obstacle beside them: 0.12 m apart and 0.064 m from it, each one's best answer to the other's plan is to spin.
STANDOFF_ROBOTS = [
    {"start": [-2.0281, -1.9002, 2.168], "goal": [1.6856, -2.4254]},
    {"start": [-1.9413, -1.983, 0.6498], "goal": [1.6609, 1.8813]},
]


def standoff_scenario(**overrides):
    raw = load_scenario("random:N=24,obstacles=6,seed=2").to_dict()
    raw.pop("arena")
    raw.update(name="standoff", robots=STANDOFF_ROBOTS, obstacles=raw["obstacles"][:1])
    scenario = scenario_from_dict(raw)
    return scenario.with_overrides(**overrides) if overrides else scenario


def test_the_detector_counts_the_steps_since_the_last_progress_by_hand():
    detector = StallDetector(steps=3, tolerance=0.01)
    detector.reset(2)
    free = np.zeros(2, dtype=bool)
    # Robot 0 creeps 0.004 m a step: no single step is progress, but every third one passes the tolerance
    # (1.0 -> 0.988 is 0.012 below the reference). Robot 1 goes back and forth: never progress after the first.
    steps = [([1.0, 2.0], 0, 0), ([0.996, 2.05], 1, 1), ([0.992, 2.0], 2, 2), ([0.988, 2.05], 0, 3)]
    for distance, waiting_0, waiting_1 in steps:
        stalled = detector.update(np.array(distance), free)
        assert detector.waiting.tolist() == [waiting_0, waiting_1]
        assert stalled.tolist() == [waiting_0 >= 3, waiting_1 >= 3]
    assert detector.reference.tolist() == [0.988, 2.0]
    # Parked: not counted; pushed out, it starts afresh from where it is.
    detector.update(np.array([0.04, 2.0]), np.array([True, False]))
    assert detector.waiting.tolist() == [0, 4] and detector.reference[0] == np.inf
    detector.update(np.array([0.3, 2.0]), free)
    assert detector.waiting.tolist() == [0, 5] and detector.reference[0] == 0.3
    detector.forgive(np.array([1]), np.array([0.3, 1.9]))
    assert detector.waiting.tolist() == [0, 0] and detector.reference[1] == 1.9


def test_the_standoff_group_is_the_stalled_robots_with_a_neighbour_and_those_neighbours():
    near = np.zeros((6, 6), dtype=bool)
    for a, b in [(0, 1), (1, 2), (3, 4)]:
        near[a, b] = near[b, a] = True
    stalled = np.array([True, False, False, False, False, True])  # robot 5 has no neighbour: alone, left out
    assert standoff_group(stalled, near).tolist() == [0, 1]  # robot 2 is a neighbour's neighbour only
    assert standoff_group(np.array([False, True, False, True, False, False]), near).tolist() == [0, 1, 2, 3, 4]
    assert standoff_group(np.zeros(6, dtype=bool), near).tolist() == []
    assert standoff_group(stalled, near, alone=True).tolist() == [0, 1, 5]  # with the terminal cost, 5 on its own


def test_a_phase_lasts_until_each_stalled_robot_progressed_or_joint_steps():
    goals = np.zeros((3, 2))
    near = np.zeros((3, 3), dtype=bool)
    near[0, 1] = near[1, 0] = True
    standoffs = Standoffs(goals, 0.05, stall_steps=2, tolerance=0.01, joint_steps=4, alone=False)
    positions = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    groups = [standoffs.step(positions, near) for _ in range(3)]  # steps 0, 1 (waiting 1), 2 (waiting 2: stalled)
    assert [g.tolist() for g, _ in groups] == [[], [], [0, 1]] and [new for _, new in groups] == [False, False, True]
    assert standoffs.phases[0].stalled.tolist() == [0, 1]  # robot 2 is stalled too, but alone
    positions[0, 0] = 0.9  # robot 0 progresses; robot 1 has not: the phase goes on
    assert standoffs.step(positions, near)[0].tolist() == [0, 1]
    positions[1, 0] = 1.9  # now both have: it ends, and nobody is stalled
    assert standoffs.step(positions, near)[0].tolist() == []
    # Without progress it ends after joint_steps steps, and the robots count afresh: K steps to detect them again.
    standoffs.reset()
    steps = [standoffs.step(positions, near)[0].tolist() for _ in range(10)]
    assert steps == [[], [], [0, 1], [0, 1], [0, 1], [0, 1], [], [], [0, 1], [0, 1]]


@pytest.mark.parametrize("rounds", ["sequential", "jacobi"])
def test_the_standoff_stays_without_detection_and_parks_with_it(rounds):
    scenario = standoff_scenario()
    start = np.linalg.norm(scenario.starts[:, :2] - scenario.goals, axis=1)
    alone = run_episode(DistributedMPC(scenario, rounds=rounds, stall_steps=0), scenario, 0, max_steps=300).record
    assert not alone["success"] and "standoffs" not in alone
    assert np.all(np.array(alone["final_distance"]) >= start - 1e-3)  # 300 steps and not a millimetre closer
    joint = run_episode(DistributedMPC(scenario, rounds=rounds), scenario, 0).record
    assert joint["success"] and joint["collisions"] == 0
    assert joint["standoffs"] >= 1 and joint["standoff_steps"] >= 1 and joint["standoff_robots_max"] == 2


@pytest.mark.slow
@pytest.mark.parametrize("seed", [2, 102])
def test_generated_layouts_that_stall_park(seed):
    # seed 2: a standoff of two robots; seed 102: a robot alone behind an obstacle (a group of one).
    scenario = load_scenario(f"random:N=24,obstacles=6,seed={seed}")
    alone = run_episode(DistributedMPC(scenario, stall_steps=0), scenario, 0).record
    record = run_episode(DistributedMPC(scenario), scenario, 0).record
    assert not alone["success"]
    assert record["success"] and record["collisions"] == 0 and record["standoffs"] >= 1


def test_without_a_standoff_the_detector_changes_nothing():
    scenario = load_scenario("random:N=12,obstacles=2,seed=1")
    default = run_episode(DistributedMPC(scenario), scenario, 0, max_steps=300)
    alone = run_episode(DistributedMPC(scenario, stall_steps=0), scenario, 0, max_steps=300)
    assert default.record["standoffs"] == 0
    np.testing.assert_array_equal(default.trajectory, alone.trajectory)


def test_the_joint_sub_problem_is_the_brute_force_optimum_of_every_constraint():
    # Robust strategy: tightened obstacle and pair constraints. Robots 0 and 1 of the standoff, solved jointly,
    # against a third robot held to a moving plan; the brute force runs over all S^2 joint sequences.
    raw = standoff_scenario().to_dict()
    raw["robots"] = [*STANDOFF_ROBOTS, {"start": [-2.1, -2.12, 0.3], "goal": [0.0, -3.0]}]
    scenario = scenario_from_dict(raw)
    ctrl = DistributedMPC(scenario, strategy="robust", disturbance_bound=0.001)
    problem, poses = ctrl.problem, scenario.starts.copy()
    poses[:2, 2] = -2.5  # headings from which the joint optimum moves
    positions = problem.predict(poses)
    costs, feasible = problem.sequence_costs(positions), problem.obstacle_feasible(poses, positions)
    fixed_row = 5
    fixed_positions = positions[2, fixed_row][None]
    solution = solve_jointly(
        problem, np.array([0, 1]), positions, costs, feasible, problem.sequences[[fixed_row]], fixed_positions, 1e18
    )
    unc = problem.uncertainty
    ok = feasible[0][:, None] & feasible[1][None, :]
    ok &= problem.pair_feasible(positions[0][:, None], unc[:, None], positions[1][None], unc[None])
    for robot, axis in ((0, 1), (1, 0)):
        alone = problem.pair_feasible(positions[robot], unc, fixed_positions[0], unc[fixed_row])
        ok &= np.expand_dims(alone, axis)
    total = np.where(ok, costs[0][:, None] + costs[1][None, :], np.inf)
    # The constraints bind: each robot's own cheapest obstacle-feasible sequence, together, breaks one.
    own = [int(np.argmin(np.where(feasible[r], costs[r], np.inf))) for r in (0, 1)]
    assert not ok[own[0], own[1]]
    a, b = solution.choice
    assert ok[a, b]
    assert total[a, b] == pytest.approx(total.min(), rel=1e-12)
    assert total.min() < total[0, 0]  # the optimum moves, not the all-spin plan


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_the_robust_strategy_with_standoffs_never_collides_under_bounded_disturbance(seed):
    # Crowded layouts and a detector that fires after 5 steps: the joint sub-problem plans often.
    scenario = load_scenario(f"random:N=10,obstacles=3,arena=2.6,seed={seed}").with_overrides(
        disturbance="multiplicative", distribution="bounded", magnitude=0.4
    )
    ctrl = DistributedMPC(scenario, strategy="robust", horizon=4, stall_steps=5, joint_steps=10)
    record = run_episode(ctrl, scenario, seed, max_steps=300).record
    assert record["standoff_steps"] > 0
    assert record["collisions"] == 0 and record["min_robot_clearance"] >= 0


@pytest.mark.parametrize("terminal_cost", [False, True])
def test_a_tight_standoff_under_the_robust_tightening_needs_the_terminal_cost(terminal_cost):
    # 1 cm of room under the robust margins: the joint optimum of the robots' own costs is to spin (the docstring's
    # counterexample without stall_terminal_cost); the geodesic terminal cost makes a detour worth its cost.
    scenario = standoff_scenario(disturbance="multiplicative", distribution="bounded", magnitude=0.4)
    ctrl = DistributedMPC(scenario, strategy="robust", stall_steps=20, stall_terminal_cost=terminal_cost)
    record = run_episode(ctrl, scenario, 0, max_steps=300).record
    assert record["standoff_steps"] > 0 and record["collisions"] == 0
    stuck = record["final_distance"] == pytest.approx([3.7507, 5.2829], abs=1e-4)
    assert stuck != terminal_cost
    if terminal_cost:
        assert max(np.array([3.7507, 5.2829]) - record["final_distance"]) > 1.0


@pytest.mark.parametrize(
    ("settings", "status"), [({"node_limit": 1}, "node_limit"), ({"time_limit": 1e-9}, "time_limit")]
)
def test_the_budget_binds_the_joint_search(settings, status):
    scenario = standoff_scenario()
    record = run_episode(DistributedMPC(scenario, stall_steps=5, **settings), scenario, 0, max_steps=60).record
    assert record["statuses"].get(status, 0) > 0
    # At the standoff the two robots' own best sequences collide, so the search runs; its budget ends it at the
    # first node, with the all-spin incumbent.
    ctrl = DistributedMPC(scenario, **settings)
    problem, poses = ctrl.problem, scenario.starts
    positions = problem.predict(poses)
    costs, feasible = problem.sequence_costs(positions), problem.obstacle_feasible(poses, positions)
    deadline = time.perf_counter() + ctrl.settings.time_limit
    empty = np.zeros((0, problem.horizon), dtype=np.int64)
    args = (problem, np.array([0, 1]), positions, costs, feasible, empty, np.zeros((0, problem.horizon, 2)), deadline)
    limited = solve_jointly(*args, ctrl.settings.node_limit)
    assert limited.status == status and limited.choice.tolist() == [0, 0]
    assert solve_jointly(*args[:-1], time.perf_counter() + 10.0).status == "optimal"


def test_the_deadlock_sweeps_hold_out_their_layouts():
    from baselines.experiments import deadlock

    measured, chosen = deadlock.measurement_tasks(), deadlock.choice_tasks()
    assert len(measured) == 2 * 2 * 40 and len(chosen) == len(deadlock.CHOICES) * 2 * 10
    # The defaults are chosen on layouts the measurement never sees, and neither uses the scaling study's seeds.
    assert not {t.scenario for t in measured} & {t.scenario for t in chosen}
    seeds = {int(t.scenario.rsplit("=", 1)[1]) for t in measured + chosen}
    assert min(seeds) >= 100 and {t.settings.get("stall_steps") for t in measured} == {0, None}
