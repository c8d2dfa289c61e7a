"""Distributed switching MPC (SPEC section 12): no collision on layouts no other test uses."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.distributed import DistributedMPC
from swarm_env.evaluation.runner import run_episode
from swarm_env.scenario import load_scenario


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


@pytest.mark.parametrize("settings,field", [({"rounds": "gauss"}, "rounds"), ({"strategy": "tube"}, "strategy")])
def test_bad_settings_name_the_field(settings, field):
    with pytest.raises(ValueError, match=field):
        DistributedMPC("thesis", **settings)
