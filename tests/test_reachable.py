"""Tests of the disturbance reachable set (eq. 24-25): SPEC values and closed-loop simulation."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.auxiliary import SwitchedAffine
from baselines.reachable import ReachableSet, outward_escape, reachable_set, switching_regions
from swarm_env.scenario import load_scenario

THESIS = load_scenario("thesis")
SYSTEM = SwitchedAffine.from_robot(THESIS.robot, THESIS.dt)


def _three_motion_scenario():
    raw = THESIS.to_dict()
    raw["robot"]["motions"] = [[1.0, -1.0], [-0.7, -1.0], [-1.0, -0.7]]
    from swarm_env.scenario import scenario_from_dict

    return scenario_from_dict(raw)


@pytest.mark.parametrize(("bound", "expected"), [(0.0034, 0.40), (0.0068, 0.512)])
def test_radius_matches_spec_reference_values(bound, expected):
    result = reachable_set(THESIS, bound)
    assert isinstance(result, ReachableSet)
    assert result.bound == bound
    assert result.radius == pytest.approx(expected, rel=0.05)
    assert result.polygon.contains(result.polygon.centroid) and result.contains(np.zeros(2))


def test_unbounded_set_raises_clear_error():
    with pytest.raises(ValueError, match=r"disturbance_bound = 0\.0102.*not bounded within 2\.0 m"):
        reachable_set(THESIS, 0.0102)
    # The same conclusion without the outward-push shortcut: the set iteration itself leaves 1 m.
    from baselines.reachable import _iterate

    with pytest.raises(ValueError, match="not bounded within 1.0 m"):
        _iterate(SYSTEM, 0.0102, 1.0)


def test_cache_returns_the_same_object_per_motion_set_and_bound():
    assert reachable_set(THESIS, 0.0068) is reachable_set("thesis", 0.0068)
    assert reachable_set(THESIS.with_overrides(max_steps=10), 0.0068) is reachable_set(THESIS, 0.0068)


def _simulate(system: SwitchedAffine, bound: float, steps: int, rng: np.random.Generator) -> np.ndarray:
    """Closed loop (24) from z = 0 under several disturbance strategies on the disc boundary.

    Strategies (one trajectory each): uniformly random directions, always outward (greedy on
    |z|), always tangential (both senses), a fixed direction, and a direction rotating with the
    spin. Returns every visited state ``(steps, S, 2)``.
    """
    n_random = 64
    n_traj = n_random + 6
    z = np.zeros((n_traj, 2))
    fixed = np.array([np.cos(0.7), np.sin(0.7)])
    visited = np.empty((steps, n_traj, 2))
    for k in range(steps):
        nxt = system.step(z, system.law(z))
        angle = rng.uniform(0.0, 2.0 * np.pi, n_random)
        w = np.zeros_like(z)
        w[:n_random] = np.stack([np.cos(angle), np.sin(angle)], -1)
        radial = nxt[n_random:] / np.maximum(np.linalg.norm(nxt[n_random:], axis=1, keepdims=True), 1e-12)
        w[n_random] = radial[0]
        w[n_random + 1] = [-radial[1, 1], radial[1, 0]]
        w[n_random + 2] = [radial[2, 1], -radial[2, 0]]
        w[n_random + 3] = fixed
        w[n_random + 4] = [np.cos(-0.381 * k), np.sin(-0.381 * k)]
        w[n_random + 5] = -radial[5]
        z = nxt + bound * w
        visited[k] = z
    return visited


@pytest.mark.parametrize("bound", [0.0034, 0.0068])
def test_monte_carlo_closed_loop_never_leaves_the_set(bound):
    result = reachable_set(THESIS, bound)
    visited = _simulate(SYSTEM, bound, 1500, np.random.default_rng(1))
    assert np.all(result.contains(visited))
    assert np.linalg.norm(visited, axis=-1).max() <= result.radius


def _adversarial_cloud(system: SwitchedAffine, bound: float, cell: float, steps: int) -> np.ndarray:
    """Reachable states found by a beam search over disturbance sequences (an inner bound).

    Every step maps every kept state under the law and 8 disturbances on the disc boundary, and
    keeps the farthest-from-0 state per ``cell``-sized square: every kept point is truly reached
    from 0 by some admissible disturbance sequence.
    """
    angles = np.linspace(0.0, 2.0 * np.pi, 8, endpoint=False)
    directions = np.stack([np.cos(angles), np.sin(angles)], -1)
    kept = np.zeros((1, 2))
    for _ in range(steps):
        nxt = system.step(kept, system.law(kept))
        candidates = np.vstack([(nxt[:, None, :] + bound * directions).reshape(-1, 2), kept])
        order = np.argsort(-np.linalg.norm(candidates, axis=1))
        key = np.floor(candidates[order] / cell).astype(np.int64)
        _, first = np.unique(key[:, 0] * 1_000_003 + key[:, 1], return_index=True)
        kept = candidates[order[first]]
    return kept


@pytest.mark.parametrize(("bound", "cell", "steps"), [(0.0034, 0.004, 500), (0.0068, 0.008, 300)])
def test_adversarial_search_stays_inside_and_nearly_reaches_the_radius(bound, cell, steps):
    result = reachable_set(THESIS, bound)
    cloud = _adversarial_cloud(SYSTEM, bound, cell, steps)
    assert np.all(result.contains(cloud))
    reached = np.linalg.norm(cloud, axis=1).max()
    # The computed set is an outer bound, and a tight one: a search reaches over 90 % of R_M
    # (a finer search, 2 mm cells and 12 directions, reaches 0.395 and 0.507 m: within 1.5 %).
    assert 0.9 * result.radius <= reached <= result.radius


@pytest.mark.parametrize("bound", [0.0034, 0.0068])
def test_set_is_robustly_invariant(bound):
    """One more step from any point of the set, under any |w| = bound, stays in the set."""
    result = reachable_set(THESIS, bound)
    rng = np.random.default_rng(2)
    coords = np.asarray(result.polygon.exterior.coords)
    lo, hi = coords.min(axis=0), coords.max(axis=0)
    samples = rng.uniform(lo, hi, (4000, 2))
    points = np.vstack([coords, samples[result.contains(samples, tol=0.0)]])
    images = SYSTEM.step(points, SYSTEM.law(points))
    angles = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    pushed = images[:, None, :] + bound * np.stack([np.cos(angles), np.sin(angles)], -1)
    assert np.all(result.contains(pushed, tol=1e-6))


def test_regions_agree_with_the_auxiliary_law():
    regions = switching_regions(SYSTEM, 1.0)
    rng = np.random.default_rng(3)
    z = rng.uniform(-1.0, 1.0, (2000, 2))
    motions = SYSTEM.law(z)
    import shapely

    for sigma, region in enumerate(regions):
        inside = shapely.contains_xy(region.buffer(1e-12), z[:, 0], z[:, 1])
        assert np.all(inside[motions == sigma])
    assert sum(r.area for r in regions) == pytest.approx(4.0, rel=1e-9)


def test_any_motion_set_works_and_stays_inside():
    scenario = _three_motion_scenario()
    system = SwitchedAffine.from_robot(scenario.robot, scenario.dt)
    result = reachable_set(scenario, 0.0034)
    visited = _simulate(system, 0.0034, 800, np.random.default_rng(4))
    assert np.all(result.contains(visited))
    assert np.linalg.norm(visited, axis=-1).max() <= result.radius
    # R_M is a tight outer bound for this motion set too: states truly reached by an adversarial
    # search lie inside it and come within 10 % of it.
    cloud = _adversarial_cloud(system, 0.0034, 0.004, 500)
    assert np.all(result.contains(cloud))
    assert 0.9 * result.radius <= np.linalg.norm(cloud, axis=1).max() <= result.radius
    assert result is not reachable_set(THESIS, 0.0034)


def test_outward_escape_certifies_only_unbounded_bounds():
    assert outward_escape(SYSTEM, 0.0068, 2.0) is None
    assert outward_escape(SYSTEM, 0.0102, 2.0) is not None


@pytest.mark.parametrize("bad", [0.0, -0.001, float("nan"), "0.01", True])
def test_bad_bound_raises(bad):
    with pytest.raises(ValueError, match="disturbance_bound"):
        reachable_set(THESIS, bad)
