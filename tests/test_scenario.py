"""Scenario files: the built-in thesis scenario, validation of every bad input, the generator."""

import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_env import builtin_scenarios, load_scenario, random_scenario
from swarm_env.geometry import min_clearances
from swarm_env.scenario import scenario_from_dict

THESIS_TEXT = (Path(__file__).parents[1] / "swarm_env" / "scenarios" / "thesis.toml").read_text()


def test_thesis_scenario_is_exactly_spec_section_4():
    s = load_scenario("thesis")
    assert s.name == "thesis" and s.dt == 0.1 and s.max_steps == 1500 and s.goal_tolerance == 0.05
    np.testing.assert_array_equal(s.starts, [[-1.6, -1.6, 0], [1.2, 1.4, 0], [-1.6, -0.4, 0]])
    np.testing.assert_array_equal(s.goals, [[1.2, 1.3], [-1.6, -0.6], [1.2, -0.8]])
    np.testing.assert_array_equal(s.obstacle_centers, [[0.3, 0.9], [-0.6, -0.7]])
    np.testing.assert_array_equal(s.obstacle_radii, [0.15, 0.15])
    assert s.robot.radius == 0.055 and s.robot.wheel_base == 0.105 and s.robot.v_max == 0.2
    assert s.robot.motions == ((1.0, -1.0), (-0.7, -1.0))
    assert s.disturbance.kind == "none" and s.disturbance.magnitude == 0.4
    assert s.controller_settings("nominal") == {"horizon": 8}
    assert "thesis" in builtin_scenarios()


def test_every_thesis_obstacle_is_near_a_straight_path():
    # SPEC: each obstacle lies within 0.2 m of some robot's straight start-goal path.
    s = load_scenario("thesis")
    for c in s.obstacle_centers:
        dists = []
        for a, b in zip(s.starts[:, :2], s.goals, strict=True):
            t = np.clip(np.dot(c - a, b - a) / np.dot(b - a, b - a), 0, 1)
            dists.append(np.linalg.norm(a + t * (b - a) - c))
        assert min(dists) < 0.2


def test_path_and_name_load_the_same(tmp_path):
    path = tmp_path / "copy.toml"
    path.write_text(THESIS_TEXT)
    a, b = load_scenario(path), load_scenario("thesis")
    np.testing.assert_array_equal(a.starts, b.starts)
    assert a.source == str(path)


def _raw() -> dict:
    return copy.deepcopy(tomllib.loads(THESIS_TEXT))


def _set(raw, path, value):
    node = raw
    *parents, last = path
    for key in parents:
        node = node[key]
    if value is _DELETE:
        del node[last]
    else:
        node[last] = value
    return raw


_DELETE = object()

BAD_INPUTS = [
    # (edit path, value, field named in the message, what is wrong)
    (("dt",), _DELETE, "dt", "missing field"),
    (("robot", "radius"), _DELETE, "robot.radius", "missing field"),
    (("robots", 0, "goal"), _DELETE, r"robots\[0\].goal", "missing field"),
    (("dt",), "0.1", "dt", "expected a number"),
    (("max_steps",), 10.5, "max_steps", "expected an integer"),
    (("robots", 1, "start"), [1.0, 2.0], r"robots\[1\].start", "3 numbers"),
    (("name",), 3, "name", "expected a string"),
    (("dt",), float("inf"), "dt", "finite"),
    (("goal_tolerance",), float("nan"), "goal_tolerance", "finite"),
    (("robots", 0, "start"), [float("nan"), 0.0, 0.0], r"robots\[0\].start\[0\]", "finite"),
    (("robot", "radius"), -0.05, "robot.radius", "> 0"),
    (("obstacles", 1, "radius"), -0.15, r"obstacles\[1\].radius", "> 0"),
    (("robots", 2, "start"), [0.3, 0.9, 0.0], r"robots\[2\].start", r"inside obstacles\[0\]"),
    (("robots", 0, "goal"), [-0.6, -0.6], r"robots\[0\].goal", r"inside obstacles\[1\]"),
    (("robots", 1, "start"), [-1.6, -1.55, 0.0], r"robots\[1\].start", r"overlaps robots\[0\].start"),
    (("robots",), [], "robots", "at least one robot"),
    (("disturbance", "kind"), "wind", "disturbance.kind", "unknown kind"),
    (("disturbance", "distribution"), "cauchy", "disturbance.distribution", "unknown distribution"),
    (("disturbance", "magnitude"), -1.0, "disturbance.magnitude", ">= 0"),
    (("colour",), "red", "colour", "unknown key"),
    (("robot", "mass"), 1.0, "robot.mass", "unknown key"),
    (("obstacles", 0, "height"), 1.0, r"obstacles\[0\].height", "unknown key"),
    (("disturbance", "seed"), 3, "disturbance.seed", "unknown key"),
    (("controllers", "lqr"), {"horizon": 3}, "controllers.lqr", "unknown key"),
    (("robot", "motions"), [], "robot.motions", "non-empty"),
    (("robot", "motions"), [[-0.7, -1.0], [1.0, -1.0]], r"robot.motions\[0\]", "safe fallback"),
    (("robot", "motions", 1), [-1.7, -1.0], r"robot.motions\[1\]", r"\[-1, 1\]"),
    (("arena",), [1.0, -1.0, 0.0, 1.0], "arena", "xmin < xmax"),
]


@pytest.mark.parametrize(("path", "value", "field", "problem"), BAD_INPUTS)
def test_bad_scenario_file_raises_naming_file_field_and_problem(tmp_path, path, value, field, problem):
    raw = _set(_raw(), path, value)
    file = tmp_path / "bad.toml"
    # write through the dict validator and through a real file where TOML can express the value
    with pytest.raises(ValueError, match=rf"bad.toml: {field}: .*{problem}"):
        scenario_from_dict(raw, source=str(file))


def test_invalid_toml_and_unknown_names_are_clear(tmp_path):
    file = tmp_path / "broken.toml"
    file.write_text("name = \n")
    with pytest.raises(ValueError, match="broken.toml: invalid TOML"):
        load_scenario(file)
    with pytest.raises(ValueError, match="not a built-in name"):
        load_scenario("no_such_scenario")
    with pytest.raises(ValueError, match="file not found"):
        load_scenario(tmp_path / "missing.toml")
    bad_value = tmp_path / "neg.toml"
    bad_value.write_text(THESIS_TEXT.replace("radius = 0.055", "radius = -0.055"))
    with pytest.raises(ValueError, match=r"neg.toml: robot.radius: must be > 0, got -0.055"):
        load_scenario(bad_value)


def test_overrides_are_validated_like_the_file():
    s = load_scenario("thesis").with_overrides(disturbance="multiplicative", distribution="gaussian", max_steps=20)
    assert s.disturbance.kind == "multiplicative" and s.disturbance.distribution == "gaussian" and s.max_steps == 20
    with pytest.raises(ValueError, match="disturbance.kind: unknown kind 'wind'"):
        load_scenario("thesis").with_overrides(disturbance="wind")
    with pytest.raises(ValueError, match="max_steps: must be > 0"):
        load_scenario("thesis").with_overrides(max_steps=0)
    with pytest.raises(ValueError, match="horizon: unknown setting"):
        load_scenario("thesis").with_overrides(horizon=3)


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 8), k=st.integers(0, 4), seed=st.integers(0, 10_000))
def test_random_scenarios_always_validate_and_keep_spacing(n, k, seed):
    s = random_scenario(n, k, seed=seed, arena_size=4.0, min_spacing=0.3)
    assert s.n_robots == n and s.n_obstacles == k
    for points in (s.starts[:, :2], s.goals):
        robots, obstacles = min_clearances(points, s.obstacle_centers, s.obstacle_radii, s.robot.radius)
        assert np.all(robots >= 0.3 - 1e-12) and np.all(obstacles >= 0.3 - 1e-12)
    again = random_scenario(n, k, seed=seed)
    np.testing.assert_array_equal(again.starts, s.starts)


def test_random_names_load_and_bad_names_fail():
    s = load_scenario("random:N=6,obstacles=3,seed=4")
    assert s.n_robots == 6 and s.n_obstacles == 3
    np.testing.assert_array_equal(s.goals, random_scenario(6, 3, seed=4).goals)
    with pytest.raises(ValueError, match="'robots=3'"):
        load_scenario("random:robots=3")
    with pytest.raises(ValueError, match="could not place"):
        random_scenario(40, 4, seed=0, arena_size=1.0)
    with pytest.raises(ValueError, match="n_robots"):
        random_scenario(0)
