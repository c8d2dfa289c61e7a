"""The switching engine's budget: a node count that ends the search deterministically, wall time a guard."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.branch_and_bound import GroupSearch
from baselines.mpc import NominalMPC, RobustMPC
from baselines.search import solve
from baselines.settings import NODE_LIMIT, SwitchingSettings
from swarm_env.scenario import load_scenario

CROWD = load_scenario("crowd")


def _cluster(spacing: float = 0.126) -> np.ndarray:
    """Six robots in a 2 x 3 cluster, ``spacing`` apart across and half that along, heading into each other.

    At 0.126 m (outside each other's 8-gons) the joint problem couples them all and its full
    search takes about a million nodes; at 0.14 m two groups take 716 nodes in two rounds.
    """
    x, y = np.meshgrid([-spacing, 0.0, spacing], [-spacing / 2, spacing / 2])
    return np.stack([x.ravel(), y.ravel(), np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])], axis=1)


def test_defaults_count_nodes_and_keep_wall_time_as_a_guard():
    settings = SwitchingSettings()
    assert settings.node_limit == NODE_LIMIT and isinstance(NODE_LIMIT, int)
    assert settings.time_limit == 10.0


@pytest.mark.parametrize("value", [0, -5, 2.5, True, "many", None])
def test_a_bad_node_limit_is_refused_naming_it(value):
    with pytest.raises(ValueError, match=rf"^node_limit: .*{value!r}"):
        SwitchingSettings(node_limit=value)


def test_the_limit_binds_exactly_at_the_count_the_search_reports():
    poses = _cluster(0.14)
    full = NominalMPC(CROWD).plan(poses)
    nodes = full.info["nodes"]
    assert full.status == "optimal" and nodes > 500 and full.info["rounds"] == 2  # the budget spans the rounds
    enough = NominalMPC(CROWD, node_limit=nodes).plan(poses)
    assert enough.status == "optimal" and enough.info["nodes"] == nodes
    np.testing.assert_array_equal(enough.motions, full.motions)
    short = NominalMPC(CROWD, node_limit=nodes - 1).plan(poses)
    assert short.status == "node_limit" and short.info["nodes"] <= nodes - 1
    assert short.cost >= full.cost - 1e-12


@pytest.mark.parametrize("limit", [1, 100, 5000])
def test_a_spent_node_budget_returns_the_same_feasible_plan_every_time(limit):
    poses = _cluster()
    plans = [NominalMPC(CROWD, node_limit=limit).plan(poses) for _ in range(2)]
    for plan in plans:
        assert plan.status == "node_limit"
        assert plan.info["nodes"] <= limit  # over every group and round of the step together
        assert math.isfinite(plan.cost)
    np.testing.assert_array_equal(plans[0].motions, plans[1].motions)
    a, b = (dict(p.info, sequence_index=p.info["sequence_index"].tolist()) for p in plans)
    assert plans[0].cost == plans[1].cost and a == b


def _tables(poses):
    problem = NominalMPC(CROWD).problem
    positions = problem.predict(poses)
    return problem, positions, problem.sequence_costs(positions), problem.obstacle_feasible(poses, positions)


def test_a_group_search_stopped_later_has_an_incumbent_no_worse():
    # one search in a fixed order: a larger budget runs a longer prefix of the same nodes
    problem, positions, costs, feasible = _tables(_cluster(0.14))
    group = list(range(6))
    edges = [(i, j) for i in group for j in group if i < j]  # every pair: about 20,000 nodes in all
    found = []
    for limit in (1, 100, 500, 5000):
        search = GroupSearch(problem, group, edges, positions, costs, feasible)
        picked, spent = search.run(math.inf, limit)
        assert spent == "node_limit" and picked is not None and search.nodes <= limit
        found.append(search.best_cost)
    assert found == sorted(found, reverse=True) and found[-1] < found[0]
    assert GroupSearch(problem, group, edges, positions, costs, feasible).run(0.0, math.inf)[1] == "time_limit"


def test_the_time_guard_is_reported_when_it_ends_the_search_first():
    plan = RobustMPC(CROWD, time_limit=1e-9).plan(_cluster())
    assert plan.status == "time_limit" and math.isfinite(plan.cost)


def test_no_plan_within_the_node_budget_says_so():
    # all-spin (sequence 0) struck out: the search has no incumbent before its first node
    problem, positions, costs, feasible = _tables(_cluster())
    feasible[:, 0] = False
    solution = solve(problem, positions, costs, feasible, math.inf, node_limit=0)
    assert solution.choice is None and solution.status == "out_of_nodes"
    assert solution.info["reason"].endswith("node limit before any feasible plan")
    timed = solve(problem, positions, costs, feasible, 0.0)
    assert timed.choice is None and timed.status == "timeout"
