"""The random controller: uniform motions, reproducible per episode seed."""

import numpy as np
from scipy import stats

from baselines.random_policy import RandomController
from swarm_env.evaluation import run_episode


def _motions(controller, seed, steps=400):
    controller.reset()
    controller.seed(seed)
    poses = controller.scenario.starts
    return np.stack([controller.plan(poses).motions[:, 0] for _ in range(steps)])


def test_same_seed_same_motions_other_seed_other_motions():
    a, b = RandomController("three_motions"), RandomController("three_motions")
    np.testing.assert_array_equal(_motions(a, 4), _motions(b, 4))
    assert not np.array_equal(_motions(a, 4), _motions(a, 5))
    assert not np.array_equal(_motions(a, 4), _motions(RandomController("three_motions", seed_offset=1), 4))


def test_motions_are_uniform_over_the_motion_set():
    draws = _motions(RandomController("three_motions"), 0, steps=3000).ravel()  # 9,000 draws over M = 3
    counts = np.bincount(draws, minlength=3)
    assert counts.sum() == 9000 and len(counts) == 3
    assert stats.chisquare(counts).pvalue > 1e-3


def test_episodes_are_reproducible_through_the_runner():
    scenario = RandomController("thesis").scenario.with_overrides(max_steps=60)
    first = run_episode(RandomController(scenario), scenario, seed=3).trajectory
    again = run_episode(RandomController(scenario), scenario, seed=3).trajectory
    other = run_episode(RandomController(scenario), scenario, seed=4).trajectory
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)
