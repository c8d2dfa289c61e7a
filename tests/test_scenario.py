"""Scenario files: the built-in thesis scenario, validation of every bad input, the generator."""

import copy
import hashlib
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_env import builtin_scenarios, load_scenario, random_scenario
from swarm_env.evaluation.registry import controller_class, make_controller, wrap
from swarm_env.geometry import min_clearances
from swarm_env.scenario import expand_scenarios, scenario_from_dict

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


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a TOML basic string
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    return "[" + ", ".join(_toml_value(v) for v in value) + "]"


def _toml(raw: dict) -> str:
    """A TOML text that tomllib reads back as ``raw`` (the standard library has no writer)."""
    lines, tables = [], []
    for key, value in raw.items():
        if isinstance(value, dict):
            tables.append(f"[{key}]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in value.items()))
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            for item in value:
                tables.append(f"[[{key}]]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in item.items()))
        else:
            lines.append(f"{key} = {_toml_value(value)}\n")
    return "".join(lines) + "\n".join(tables)


def test_the_toml_writer_of_these_tests_is_faithful():
    raw = _raw()
    raw["controllers"]["robust"] = {"horizon": 5, "disturbance_bound": [0.0, 0.0068], "prune": False}
    assert tomllib.loads(_toml(raw)) == raw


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
    (("controllers", "lqr"), 3, "controllers.lqr", "expected a table of settings"),
    (("robot", "motions"), [], "robot.motions", "non-empty"),
    (("robot", "motions"), [[-0.7, -1.0], [1.0, -1.0]], r"robot.motions\[0\]", "safe fallback"),
    (("robot", "motions", 1), [-1.7, -1.0], r"robot.motions\[1\]", r"\[-1, 1\]"),
    (("arena",), [1.0, -1.0, 0.0, 1.0], "arena", "xmin < xmax"),
]


@pytest.mark.parametrize(("path", "value", "field", "problem"), BAD_INPUTS)
def test_bad_scenario_file_raises_naming_file_field_and_problem(tmp_path, path, value, field, problem):
    raw = _set(_raw(), path, value)
    file = tmp_path / "bad.toml"
    file.write_text(_toml(raw))
    message = rf"bad.toml: {field}: .*{problem}"
    # The same message from a real file and from the dict validator behind it.
    with pytest.raises(ValueError, match=message):
        load_scenario(file)
    with pytest.raises(ValueError, match=message):
        scenario_from_dict(raw, source=str(file))


def test_a_controller_table_is_checked_where_controllers_are_built(tmp_path):
    file = tmp_path / "bad.toml"
    file.write_text(_toml(_set(_raw(), ("controllers", "lqr"), {"horizon": 3})))
    # The file alone is valid: which controllers exist is not the scenario's business.
    assert load_scenario(file).controller_settings("lqr") == {"horizon": 3}
    message = r"bad.toml: controllers.lqr: unknown key; allowed keys are \[.*'nominal'.*'shield'"
    with pytest.raises(ValueError, match=message):
        make_controller("greedy", file)
    with pytest.raises(ValueError, match=message):
        make_controller("nominal", load_scenario(file))
    with pytest.raises(ValueError, match=message):
        wrap(controller_class("greedy")(file), "shield")  # built without the registry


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
    # 40 discs of radius 0.055 + 0.3 / 2 in the 1 - 0.11 m square grown by that radius: at most 11 by area
    with pytest.raises(
        ValueError, match=r"n_robots: 40 do not fit a 1 m arena with spacing 0.3 m \(at most 11 by area\)"
    ):
        random_scenario(40, 4, seed=0, arena_size=1.0)
    with pytest.raises(ValueError, match="could not place 8 robots and 4 obstacles in a 2.0 m arena"):
        random_scenario(8, 4, seed=0, arena_size=2.0)  # room by area (36 robots), but sampling finds none
    with pytest.raises(ValueError, match="n_robots: at most 2000"):
        load_scenario("random:N=10000000")
    with pytest.raises(ValueError, match="n_robots"):
        random_scenario(0)


def _same(a, b) -> None:
    assert a.to_dict() == b.to_dict()
    assert a.robot == b.robot and a.disturbance == b.disturbance and a.arena == b.arena
    for name in ("starts", "goals", "obstacle_centers", "obstacle_radii"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        assert getattr(a, name).dtype == getattr(b, name).dtype


@pytest.mark.parametrize(
    "name", [*builtin_scenarios(), "random:N=1,obstacles=0,seed=3", "random:N=6,obstacles=3,seed=4,arena=5"]
)
def test_to_dict_round_trips_through_the_validator_and_a_toml_file(tmp_path, name):
    s = load_scenario(name)
    _same(scenario_from_dict(s.to_dict(), source="copy"), s)
    file = tmp_path / "copy.toml"
    file.write_text(_toml(s.to_dict()))
    _same(load_scenario(file), s)


@settings(max_examples=20, deadline=None)
@given(n=st.integers(1, 6), k=st.integers(0, 3), seed=st.integers(0, 10_000))
def test_random_scenarios_round_trip(n, k, seed):
    s = random_scenario(n, k, seed=seed).with_overrides(disturbance="additive", distribution="gaussian", heading=0.1)
    _same(scenario_from_dict(s.to_dict()), s)


def test_a_directory_or_an_empty_name_is_a_value_error_naming_it(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match=rf"scenario '{tmp_path}': {tmp_path} is a directory"):
        load_scenario(tmp_path)
    with pytest.raises(ValueError, match=r"scenario '': empty name; expected a built-in name \(.*thesis"):
        load_scenario("")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "docs").mkdir()
    with pytest.raises(ValueError, match=r"scenario 'docs': docs is a directory"):
        load_scenario("docs")
    (tmp_path / "thesis").mkdir()  # a built-in name wins over a folder of the same name
    assert load_scenario("thesis").source.endswith("thesis.toml")


@pytest.mark.parametrize(
    ("name", "field", "value"),
    [
        ("random:N=3.7,obstacles=1,seed=2", "N", "3.7"),
        ("random:N=3,obstacles=1.9,seed=2", "obstacles", "1.9"),
        ("random:N=3,obstacles=1,seed=2.5", "seed", "2.5"),
        ("random:N=3.7,obstacles=1.9,seed=2.5", "N", "3.7"),
    ],
)
def test_generator_counts_and_seeds_are_never_truncated(name, field, value):
    with pytest.raises(ValueError, match=rf"scenario '{name}': {field}: expected an integer, got '{value}'"):
        load_scenario(name)


def test_generator_reals_and_bounds_are_checked():
    assert load_scenario("random:N=2,obstacles=1,seed=0,arena=5.5").arena == (-2.75, 2.75, -2.75, 2.75)
    with pytest.raises(ValueError, match="arena: must be > 0, got 0.0"):
        load_scenario("random:N=2,arena=0")
    with pytest.raises(ValueError, match="N: must be > 0, got 0"):
        load_scenario("random:N=0")
    with pytest.raises(ValueError, match="random_scenario: n_robots: expected an integer, got float 3.7"):
        random_scenario(3.7)
    with pytest.raises(ValueError, match="random_scenario: min_spacing: must be >= 0"):
        random_scenario(2, min_spacing=-0.1)


def test_a_range_in_a_generator_name_expands_to_one_name_per_value():
    names = expand_scenarios("random:N=3,obstacles=2,seed=0..99")
    assert len(names) == 100 and len(set(names)) == 100
    assert names[0] == "random:N=3,obstacles=2,seed=0" and names[-1] == "random:N=3,obstacles=2,seed=99"
    for k in (0, 57, 99):
        np.testing.assert_array_equal(load_scenario(names[k]).starts, random_scenario(3, 2, seed=k).starts)
    assert expand_scenarios("random:N=1..3,seed=5") == ["random:N=1,seed=5", "random:N=2,seed=5", "random:N=3,seed=5"]
    assert expand_scenarios("random:N=3,seed=4") == ["random:N=3,seed=4"]
    assert expand_scenarios("thesis") == ["thesis"]


@pytest.mark.parametrize(
    ("name", "problem"),
    [
        ("random:N=3,seed=5..2", r"seed: empty range, the start 5 is above the end 2"),
        ("random:N=3,seed=1..", r"seed: expected a range A..B with both ends, got '1..'"),
        ("random:N=3,seed=a..4", r"seed: expected an integer, got 'a'"),
        ("random:N=0..2,seed=1", r"N: must be > 0, got 0"),
        ("random:N=1..2,seed=0..3", r"N, seed: only one field may carry a range"),
        ("random:N=3,arena=3..5", r"arena: a range A..B needs an integer field"),
        ("random:N=3.5,seed=0..3", r"N: expected an integer, got '3.5'"),
        ("random:size=3,seed=0..3", r"'size=3': expected key=value"),
    ],
)
def test_bad_ranges_are_value_errors(name, problem):
    with pytest.raises(ValueError, match=problem):
        expand_scenarios(name)


def test_loading_a_name_with_a_range_says_to_expand_it():
    with pytest.raises(ValueError, match=r"seed: '0..99' is a range of 100 scenarios; expand the name first"):
        load_scenario("random:N=3,obstacles=2,seed=0..99")


def test_default_arena_keeps_small_layouts_and_grows_with_the_team():
    # Digest of these layouts as drawn before the arena grew with N (fixed 4 m arena).
    digest = hashlib.sha256()
    for n in range(1, 9):
        for k in (0, 2, 3):
            for seed in range(5):
                digest.update(json.dumps(random_scenario(n, k, seed=seed).to_dict(), sort_keys=True).encode())
    assert digest.hexdigest() == "a6f077440dc028535bfe7d86a0e0f75168dd3a5ae0f32659676cbb5f07633c02"
    big = load_scenario("random:N=96,obstacles=8,seed=7")
    assert big.n_robots == 96 and big.n_obstacles == 8
    assert big.arena == pytest.approx((-8.0, 8.0, -8.0, 8.0))  # 4 sqrt(96 / 6) = 16 m
    assert load_scenario("random:N=24,obstacles=4,seed=0").arena[1] == pytest.approx(4.0)
    assert load_scenario("random:N=24,obstacles=4,arena=5,seed=0").arena[1] == pytest.approx(2.5)
