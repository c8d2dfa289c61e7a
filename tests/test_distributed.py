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
def test_96_robots_without_collision_under_the_time_budget():
    sc = load_scenario("random:N=96,obstacles=8,arena=16,seed=105")
    ctrl = DistributedMPC(sc)
    episode = run_episode(ctrl, sc, 0, max_steps=300)
    assert episode.record["collisions"] == 0
    assert np.percentile(ctrl.stats.solve_times_ms, 95) < 100.0


@pytest.mark.parametrize("settings,field", [({"rounds": "gauss"}, "rounds"), ({"strategy": "tube"}, "strategy")])
def test_bad_settings_name_the_field(settings, field):
    with pytest.raises(ValueError, match=field):
        DistributedMPC("thesis", **settings)
