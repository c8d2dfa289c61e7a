"""Thesis-like layouts: the seed's robots with obstacles drawn near their paths (generator thesis_like)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Point

from swarm_env.scenario import expand_scenarios, load_scenario, scenario_from_dict, thesis_like_scenario

THESIS = load_scenario("thesis")


def _path_distance(center, scenario) -> float:
    """Distance from a point to the nearest straight start-goal path (shapely, independent of the generator)."""
    return min(
        LineString([s[:2], g]).distance(Point(center)) for s, g in zip(scenario.starts, scenario.goals, strict=True)
    )


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), k=st.integers(0, 3))
def test_layouts_keep_the_thesis_robots_and_draw_obstacles_near_the_paths(seed, k):
    s = thesis_like_scenario(seed, n_obstacles=k)
    np.testing.assert_array_equal(s.starts, THESIS.starts)
    np.testing.assert_array_equal(s.goals, THESIS.goals)
    assert s.robot == THESIS.robot and s.dt == THESIS.dt and s.max_steps == THESIS.max_steps
    assert s.controllers == THESIS.controllers and s.arena == THESIS.arena
    assert s.n_obstacles == k and np.all(s.obstacle_radii == 0.15)
    r_rob = s.robot.radius
    points = np.concatenate([s.starts[:, :2], s.goals])
    for c in s.obstacle_centers:
        assert _path_distance(c, s) <= 0.2 + 1e-12
        # every start and goal clear of the obstacle by the robot radius and the 5 cm spacing
        assert np.min(np.linalg.norm(points - c, axis=1)) >= 0.15 + r_rob + 0.05 - 1e-12
    for a in range(k):
        for b in range(a + 1, k):
            gap = np.linalg.norm(s.obstacle_centers[a] - s.obstacle_centers[b]) - 0.3
            assert gap >= 2 * (r_rob + 0.05) - 1e-12
    # the validator accepts it as a file would be read
    again = scenario_from_dict(s.to_dict(), source="round trip")
    np.testing.assert_array_equal(again.obstacle_centers, s.obstacle_centers)


def test_layouts_are_seeded_and_differ_between_seeds():
    a, b = thesis_like_scenario(7), thesis_like_scenario(7)
    np.testing.assert_array_equal(a.obstacle_centers, b.obstacle_centers)
    centers = {tuple(thesis_like_scenario(s).obstacle_centers.ravel()) for s in range(100)}
    assert len(centers) == 100


def test_layouts_load_by_name_and_ranges_expand():
    s = load_scenario("thesis_like:seed=7")
    assert s.name == "thesis_like:seed=7"
    np.testing.assert_array_equal(s.obstacle_centers, thesis_like_scenario(7).obstacle_centers)
    custom = load_scenario("thesis_like:seed=3,obstacles=3,radius=0.1,offset=0.1")
    assert custom.n_obstacles == 3 and np.all(custom.obstacle_radii == 0.1)
    assert all(_path_distance(c, custom) <= 0.1 + 1e-12 for c in custom.obstacle_centers)
    # a layout's name loads the same layout again (the sweep's workers load tasks by name)
    np.testing.assert_array_equal(load_scenario(custom.name).obstacle_centers, custom.obstacle_centers)
    names = expand_scenarios("thesis_like:seed=0..99")
    assert len(names) == 100 and names[0] == "thesis_like:seed=0" and names[-1] == "thesis_like:seed=99"
    assert expand_scenarios("thesis_like:obstacles=1..2,seed=4") == [
        "thesis_like:obstacles=1,seed=4",
        "thesis_like:obstacles=2,seed=4",
    ]
    for name in names:
        load_scenario(name)  # every one validates


@pytest.mark.parametrize(
    ("name", "match"),
    [
        ("thesis_like:N=3", r"'N=3': expected key=value with key in \['obstacles', 'offset', 'radius', 'seed'\]"),
        ("thesis_like:seed=2.5", r"seed: expected an integer, got '2.5'"),
        ("thesis_like:radius=0", r"radius: must be > 0"),
        ("thesis_like:radius=0.1..0.2", r"radius: a range A..B needs an integer field \(seed, obstacles\)"),
        ("thesis_like:seed=0..3", r"seed: '0..3' is a range of 4 scenarios; expand the name first"),
        ("thesis_like:obstacles=40", r"could not place obstacle \d+ of 40"),
    ],
)
def test_bad_layout_names_are_value_errors(name, match):
    with pytest.raises(ValueError, match=match):
        if name.endswith("..0.2"):
            expand_scenarios(name)
        else:
            load_scenario(name)


def test_bad_generator_arguments_name_the_field():
    with pytest.raises(ValueError, match="thesis_like_scenario: max_offset: must be >= 0"):
        thesis_like_scenario(0, max_offset=-0.1)
    with pytest.raises(ValueError, match="thesis_like_scenario: seed: expected an integer"):
        thesis_like_scenario(1.5)
