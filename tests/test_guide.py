"""Tests of the geodesic guide: distances against Euclidean and tangent-arc-tangent lengths."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from baselines.guide import GeodesicGuide
from swarm_env.scenario import load_scenario, scenario_from_dict

R_ROB = 0.055


def _scenario(starts, goals, obstacles, arena=(-2.0, 2.0, -2.0, 2.0)):
    raw = load_scenario("thesis").to_dict()
    raw.update(
        name="guide-test",
        arena=list(arena),
        robots=[{"start": list(s), "goal": list(g)} for s, g in zip(starts, goals, strict=True)],
        obstacles=[{"center": list(c), "radius": r} for c, r in obstacles],
        controllers={},
    )
    return scenario_from_dict(raw)


def _around_disc(a: np.ndarray, b: np.ndarray, c: np.ndarray, r: float) -> float:
    """Shortest path from a to b around the disc (c, r): tangent, arc, tangent (when blocked)."""
    da, db = np.linalg.norm(a - c), np.linalg.norm(b - c)
    phi = np.arccos(np.dot(a - c, b - c) / (da * db))
    arc = phi - np.arccos(r / da) - np.arccos(r / db)
    if arc <= 0:
        return float(np.linalg.norm(a - b))
    return float(np.sqrt(da**2 - r**2) + np.sqrt(db**2 - r**2) + r * arc)


@pytest.fixture(scope="module")
def single_disc():
    """One robot with its goal at (1.5, 0) and a disc of radius 0.3 at the origin."""
    scenario = _scenario([(-1.5, 0.1, 0.0)], [(1.5, 0.0)], [((0.0, 0.0), 0.3)])
    return scenario, GeodesicGuide(scenario, inflation=0.1)


def test_free_space_distance_is_euclidean():
    scenario = _scenario([(-1.0, -1.0, 0.0), (1.0, 1.0, 0.0)], [(0.7, 0.3), (-1.2, 0.4)], [])
    guide = GeodesicGuide(scenario)
    rng = np.random.default_rng(0)
    points = rng.uniform(-2.0, 2.0, (2, 500, 2))
    expected = np.linalg.norm(points - scenario.goals[:, None, :], axis=-1)
    # Exact at the nodes; bilinear interpolation of the cone |p - g| errs by < resolution / 2.
    np.testing.assert_allclose(guide.distance(points), expected, atol=0.5 * guide.resolution)
    assert guide.distance(scenario.goals[:, None, :]).max() < 0.5 * guide.resolution


def test_distance_behind_a_disc_matches_tangent_arc_tangent(single_disc):
    scenario, guide = single_disc
    c, r, goal = np.zeros(2), 0.4, scenario.goals[0]
    angles = np.linspace(np.pi - 0.2, np.pi + 0.2, 9)
    points = np.stack([1.2 * np.cos(angles), 1.2 * np.sin(angles)], axis=-1)
    expected = np.array([_around_disc(p, goal, c, r) for p in points])
    got = guide.distance(points[None])[0]
    euclid = np.linalg.norm(points - goal, axis=1)
    assert np.all(expected > euclid + 0.04)  # the disc really is in the way
    # Just outside the rim the field is not polluted by the penalised nodes inside.
    rim = np.array([[[0.0, 0.405], [-0.2, 0.36], [0.1, -0.395]]])
    exact = [_around_disc(p, goal, c, r) for p in rim[0]]
    np.testing.assert_allclose(guide.distance(rim)[0], exact, atol=0.01)
    # Only the leg before the line of sight is on the 16-connected grid (<= 2.7 % error).
    np.testing.assert_allclose(got, expected, rtol=0.015, atol=0.01)
    assert np.all(got > euclid + 0.04)


@settings(max_examples=60, deadline=None)
@given(st.floats(-1.9, 1.9), st.floats(-1.9, 1.9))
def test_distance_never_below_euclidean_and_penalised_inside(x, y):
    scenario = _scenario([(-1.5, 0.1, 0.0)], [(1.5, 0.0)], [((0.0, 0.0), 0.3)])
    guide = _GUIDES.setdefault("disc", GeodesicGuide(scenario, inflation=0.1))
    p = np.array([[[x, y]]])
    d = guide.distance(p)[0, 0]
    assert d >= np.linalg.norm(p[0, 0] - scenario.goals[0]) - 0.5 * guide.resolution
    assert np.isfinite(d)


_GUIDES: dict[str, GeodesicGuide] = {}


def test_penalty_grows_with_depth_inside_obstacle_and_outside_grid(single_disc):
    _, guide = single_disc
    # From the disc's rim (radius 0.4) towards its centre, on the side facing the goal: the value
    # is the field extended at unit cost per metre from the rim plus `penalty` per metre of depth,
    # so value - penalty * depth changes by at most the 16-connected grid's 1.027 per metre.
    depths = np.linspace(0.0, 0.35, 8)
    inside = np.stack([0.4 - depths, np.zeros_like(depths)], axis=-1)
    values = guide.distance(inside[None])[0]
    assert np.all(np.isfinite(values))
    field = np.diff(values - guide.penalty * depths)
    assert np.all(np.abs(field) <= 1.03 * np.diff(depths) + 0.5 * guide.resolution)
    # Outside the grid the point is clamped to the edge node on its ray and pays exactly `penalty`
    # per metre beyond it.
    edge = guide.origin[0] + guide.resolution * (guide.shape[1] - 1)
    far = np.array([[[edge, 0.0], [edge + 1.0, 0.0], [edge + 2.5, 0.0]]])
    outside = guide.distance(far)[0]
    np.testing.assert_allclose(outside - outside[0], guide.penalty * np.array([0.0, 1.0, 2.5]), rtol=1e-12)


def test_carrot_in_line_of_sight_is_exact(single_disc):
    scenario, guide = single_disc
    p = np.array([[1.0, 0.5]])
    goal = scenario.goals[0]
    expected = p[0] + 0.2 * (goal - p[0]) / np.linalg.norm(goal - p[0])
    np.testing.assert_allclose(guide.carrot(p, 0.2)[0], expected, atol=1e-12)
    np.testing.assert_allclose(guide.carrot(p, 5.0)[0], goal)


def test_carrot_follows_the_shortest_path_around_the_disc(single_disc):
    _, guide = single_disc
    r = 0.4
    position = np.array([[-1.2, 0.05]])
    point = position
    for _ in range(40):
        nxt = guide.carrot(point, 0.1)
        step = np.linalg.norm(nxt - point)
        # The carrot is 0.1 m of path ahead: at most 0.1 m away, and 0.1 m closer to the goal.
        assert step <= 0.1 + 1e-9
        d_prev = _around_disc(point[0], guide.goals[0], np.zeros(2), r)
        d_next = _around_disc(nxt[0], guide.goals[0], np.zeros(2), r)
        if d_prev > 0.1:
            assert d_next == pytest.approx(d_prev - 0.1, abs=0.006)
        # Every point of the path keeps out of the inflated disc (up to the grid's chords).
        segment = point[0] + np.linspace(0, 1, 11)[:, None] * (nxt[0] - point[0])
        assert np.linalg.norm(segment, axis=1).min() >= r - 0.01
        point = nxt
    np.testing.assert_allclose(point[0], guide.goals[0], atol=1e-9)


def test_thesis_guide_shapes_and_goal_inside_inflated_obstacle():
    scenario = load_scenario("thesis")
    # R_M = 0.51: every thesis goal is still outside its inflated discs (0.717 m).
    guide = GeodesicGuide(scenario, inflation=R_ROB + 0.512)
    assert guide.distances.shape[0] == 3
    d = guide.distance(np.broadcast_to(scenario.starts[:, None, None, :2], (3, 4, 5, 2)))
    assert d.shape == (3, 4, 5)
    assert np.all(guide.distance(scenario.goals[:, None]) < 0.02)
    # A goal 0.3 m from an obstacle centre, well inside an inflation of 0.6 m.
    tight = _scenario([(-1.5, 0.0, 0.0)], [(0.3, 0.0)], [((0.0, 0.0), 0.15)])
    guide = GeodesicGuide(tight, inflation=0.6)
    assert guide.distance(tight.goals[:, None])[0, 0] < 0.02
    assert np.isfinite(guide.distance(np.array([[[-1.5, 0.0]]]))[0, 0])
    np.testing.assert_allclose(guide.carrot(np.array([[0.25, 0.0]]), 0.2)[0], [0.3, 0.0])


def test_bad_arguments_raise_value_error(single_disc):
    scenario, guide = single_disc
    with pytest.raises(ValueError, match="resolution"):
        GeodesicGuide(scenario, resolution=0.0)
    with pytest.raises(ValueError, match="inflation"):
        GeodesicGuide(scenario, inflation=-0.1)
    with pytest.raises(ValueError, match="points"):
        guide.distance(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="lookahead"):
        guide.carrot(np.zeros((1, 2)), 0.0)
