"""The PettingZoo env: PettingZoo's own tests, determinism, errors, episode end, obs and reward."""

from __future__ import annotations

import functools
import math
import types

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from pettingzoo.test import max_cycles_test, parallel_api_test, parallel_seed_test, render_test  # noqa: E402

from swarm_env import parking_v0  # noqa: E402
from swarm_env.dynamics import step as exact_step  # noqa: E402
from swarm_env.scenario import builtin_scenarios, load_scenario, scenario_from_dict  # noqa: E402
from swarm_env.task import NEIGHBOR_FIELDS, OBSTACLE_FIELDS, OWN_FIELDS, STATE_FIELDS  # noqa: E402

DISTURBANCES = [
    {"disturbance": "none"},
    {"disturbance": "multiplicative", "distribution": "bounded"},
    {"disturbance": "multiplicative", "distribution": "gaussian"},
    {"disturbance": "additive", "distribution": "bounded"},
    {"disturbance": "additive", "distribution": "gaussian"},
]
SCENARIOS = ["random:N=1,obstacles=1,seed=1", "thesis", "random:N=6,obstacles=3,seed=2"]
IDS = ["none", "mult-bounded", "mult-gaussian", "add-bounded", "add-gaussian"]


def _random_actions(env, rng: np.random.Generator) -> dict[str, int]:
    return {a: int(rng.integers(env.action_space(a).n)) for a in env.agents}


def _tiny(robots: list[dict], obstacles: list[dict] | None = None, **top) -> object:
    """A thesis-robot scenario with the given robots and obstacles."""
    raw = load_scenario("thesis").to_dict()
    raw.update(robots=robots, obstacles=obstacles or [], controllers={}, **top)
    raw.pop("arena")
    return scenario_from_dict(raw, source="<test>")


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("kwargs", DISTURBANCES, ids=IDS)
def test_pettingzoo_parallel_api(scenario: str, kwargs: dict) -> None:
    parallel_api_test(parking_v0.parallel_env(scenario, **kwargs), num_cycles=200)


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("kwargs", DISTURBANCES, ids=IDS)
def test_pettingzoo_seed(scenario: str, kwargs: dict) -> None:
    parallel_seed_test(functools.partial(parking_v0.parallel_env, scenario, **kwargs), num_cycles=200)


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("kwargs", DISTURBANCES, ids=IDS)
def test_pettingzoo_max_cycles(scenario: str, kwargs: dict) -> None:
    module = types.SimpleNamespace(
        parallel_env=functools.partial(parking_v0.parallel_env, scenario, **kwargs),
        env=functools.partial(parking_v0.env, scenario, **kwargs),
    )
    max_cycles_test(module)


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("kwargs", [DISTURBANCES[0], DISTURBANCES[2], DISTURBANCES[3]], ids=IDS[:1] + IDS[2:4])
def test_pettingzoo_render(scenario: str, kwargs: dict) -> None:
    with pytest.warns(UserWarning, match="cannot open a window"):
        render_test(functools.partial(parking_v0.env, scenario, **kwargs))


def _trajectory(seed: int, kind: str, n_steps: int = 1000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    env = parking_v0.parallel_env(
        "thesis", disturbance=kind, distribution="gaussian", collision="continue", max_steps=n_steps
    )
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    poses, observations, rewards = [env.poses], [np.stack(list(obs.values()))], []
    for _ in range(n_steps):
        obs, rew, _, _, _ = env.step(_random_actions(env, rng))
        poses.append(env.poses)
        observations.append(np.stack(list(obs.values())))
        rewards.append(list(rew.values()))
    assert not env.agents  # truncated exactly at max_steps
    return np.array(poses), np.array(observations), np.array(rewards)


@pytest.mark.parametrize("kind", ["multiplicative", "additive"])
def test_same_seed_bit_identical_for_1000_steps_different_seed_differs(kind: str) -> None:
    first, second, other = _trajectory(7, kind), _trajectory(7, kind), _trajectory(8, kind)
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(first[0], other[0])
    # The noise acts from the first step: the trajectories part at once.
    assert not np.array_equal(first[0][1], other[0][1])


def test_reset_without_seed_continues_the_generator() -> None:
    env = parking_v0.parallel_env("thesis", disturbance="additive", distribution="gaussian")
    env.reset(seed=3)
    env.step(dict.fromkeys(env.agents, 1))
    first = env.poses
    env.reset()
    env.step(dict.fromkeys(env.agents, 1))
    assert not np.array_equal(first, env.poses)
    env.reset(seed=3)
    env.step(dict.fromkeys(env.agents, 1))
    np.testing.assert_array_equal(first, env.poses)


def test_spaces_agents_and_state() -> None:
    env = parking_v0.parallel_env("thesis")
    assert env.possible_agents == ["robot_0", "robot_1", "robot_2"]
    assert env.action_space("robot_1").n == 2
    assert env.action_space("robot_0") is env.action_space("robot_2")
    assert env.observation_space("robot_0").shape == (29,)
    assert env.observation_space("robot_0").dtype == np.float32
    obs, infos = env.reset(seed=0)
    assert env.agents == env.possible_agents
    state = env.poses
    assert state.shape == (3, 3) and state.dtype == np.float64
    np.testing.assert_array_equal(state, env.scenario.starts)
    state[:] = 99.0  # a copy: the env is untouched
    np.testing.assert_array_equal(env.poses, env.scenario.starts)
    for agent in env.agents:
        assert env.observation_space(agent).contains(obs[agent])
        info = infos[agent]
        assert set(info) == {"pose", "goal", "distance", "parked", "collided"}
        assert info["pose"].shape == (3,) and info["goal"].shape == (2,)
        assert isinstance(info["distance"], float)
        assert isinstance(info["parked"], bool) and isinstance(info["collided"], bool)
    with pytest.raises(ValueError, match="robot_7"):
        env.action_space("robot_7")


def test_motion_table_drives_the_env() -> None:
    env = parking_v0.parallel_env("thesis")
    env.reset(seed=0)
    env.step({"robot_0": 0, "robot_1": 1, "robot_2": 1})
    state = env.poses
    starts = env.scenario.starts
    # Motion 0 spins on the spot: dtheta = T * (-2 v_max / d_iw) = -0.1 * 0.4 / 0.105.
    np.testing.assert_array_equal(state[0, :2], starts[0, :2])
    assert state[0, 2] == pytest.approx(-0.4 / 0.105 * 0.1, abs=1e-12)
    # Motion 1: backward arc, chord 2 r sin(dtheta / 2) with r = 0.17 / (0.06 / 0.105) = 0.2975 m.
    chord = 2 * 0.2975 * math.sin(0.06 / 0.105 * 0.1 / 2)
    assert np.linalg.norm(state[1, :2] - starts[1, :2]) == pytest.approx(chord, abs=1e-12)


def test_observation_layout_by_hand() -> None:
    raw = load_scenario("thesis").to_dict()
    raw["robots"][0]["start"] = [-1.6, -1.6, math.pi / 2]  # facing +y: robot frame (x, y) = (dy, -dx)
    env = parking_v0.parallel_env(scenario_from_dict(raw, "<test>"))
    obs, _ = env.reset(seed=0)
    o = obs["robot_0"].astype(np.float64)
    r2 = 2 * 0.055
    ro = 0.15 + 0.055
    expected = [
        0.0,
        1.0,
        2.9,
        -2.8,
        math.hypot(2.8, 2.9),  # heading, goal (dx, dy) = (2.8, 2.9), distance
        1.2,
        0.0,
        1.2 - r2,
        1.0,  # nearest robot: robot_2 at (0, +1.2)
        3.0,
        -2.8,
        math.hypot(2.8, 3.0) - r2,
        1.0,  # then robot_1 at (+2.8, +3.0)
        0.0,
        0.0,
        0.0,
        0.0,  # padding: only two other robots
        0.9,
        -1.0,
        math.hypot(1.0, 0.9) - ro,
        1.0,  # nearest obstacle (-0.6, -0.7): (+1.0, +0.9)
        2.5,
        -1.9,
        math.hypot(1.9, 2.5) - ro,
        1.0,  # then (0.3, 0.9): (+1.9, +2.5)
        0.0,
        0.0,
        0.0,
        0.0,
    ]
    np.testing.assert_allclose(o, expected, atol=1e-6)


def test_observation_settings_change_the_size() -> None:
    env = parking_v0.parallel_env("random:N=6,obstacles=3,seed=2", n_neighbors=5, n_obstacles_observed=0)
    obs, _ = env.reset(seed=0)
    assert env.observation_space("robot_0").shape == (5 + 4 * 5,)
    assert obs["robot_3"].shape == (25,)
    flags = obs["robot_3"][8::4]
    np.testing.assert_array_equal(flags, np.ones(5))
    clearances = obs["robot_3"][7::4]
    assert np.all(np.diff(clearances) >= 0)  # nearest first


@pytest.mark.parametrize(
    ("actions", "match"),
    [
        ({"robot_0": 2, "robot_1": 0, "robot_2": 0}, "robot_0.*2"),
        ({"robot_0": 0, "robot_1": -1, "robot_2": 0}, "robot_1.*-1"),
        ({"robot_0": 0, "robot_1": 0, "robot_2": 1.0}, "robot_2.*1.0"),
        ({"robot_0": True, "robot_1": 0, "robot_2": 0}, "robot_0.*True"),
        ({"robot_0": "spin", "robot_1": 0, "robot_2": 0}, "robot_0.*spin"),
        ({"robot_0": 0, "robot_1": 0}, "missing.*robot_2"),
        ({"robot_0": 0, "robot_1": 0, "robot_2": 0, "robot_9": 1}, "unknown agent 'robot_9'"),
        ([0, 0, 0], "expected a dict"),
    ],
)
def test_invalid_actions_raise(actions: object, match: str) -> None:
    env = parking_v0.parallel_env("thesis")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(actions)


def test_numpy_integer_actions_are_accepted() -> None:
    env = parking_v0.parallel_env("thesis")
    env.reset(seed=0)
    env.step({"robot_0": np.int64(1), "robot_1": np.array(1), "robot_2": np.uint8(0)})
    assert env.agents


def test_step_before_reset_and_after_end_raises() -> None:
    env = parking_v0.parallel_env("thesis", max_steps=1)
    with pytest.raises(ValueError, match="reset"):
        env.step({"robot_0": 0, "robot_1": 0, "robot_2": 0})
    env.reset(seed=0)
    env.step({"robot_0": 0, "robot_1": 0, "robot_2": 0})
    with pytest.raises(ValueError, match="reset"):
        env.step({})


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"speed": 3}, "unknown argument 'speed'"),
        ({"max_steps": 10, "max_cycles": 10}, "max_steps or its alias max_cycles"),
        ({"max_steps": 0}, "max_steps"),
        ({"max_cycles": 2.5}, "max_steps"),
        ({"collision": "bounce"}, "collision.*bounce"),
        ({"disturbance": "wind"}, "disturbance.kind.*wind"),
        ({"distribution": "cauchy"}, "distribution.*cauchy"),
        ({"magnitude": -0.1}, "magnitude"),
        ({"heading": float("nan")}, "heading"),
        ({"dt": 0.0}, "dt"),
        ({"goal_tolerance": -1.0}, "goal_tolerance"),
        ({"n_neighbors": -1}, "n_neighbors"),
        ({"n_obstacles_observed": 1.5}, "n_obstacles_observed"),
        ({"park_bonus": float("inf")}, "park_bonus"),
        ({"collision_penalty": -1.0}, "collision_penalty"),
        ({"render_mode": "ansi"}, "render_mode.*ansi"),
    ],
)
def test_invalid_arguments_raise(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        parking_v0.parallel_env("thesis", **kwargs)


def test_overrides_are_kept_in_env_scenario() -> None:
    env = parking_v0.parallel_env("thesis", max_cycles=77, disturbance="additive", magnitude=0.2, goal_tolerance=0.1)
    assert env.scenario.max_steps == 77 == env.max_cycles == env.max_steps
    assert env.scenario.disturbance.kind == "additive"
    assert env.scenario.disturbance.magnitude == 0.2
    assert env.scenario.goal_tolerance == 0.1


def test_truncation_at_max_steps() -> None:
    env = parking_v0.parallel_env("thesis", max_steps=5)
    env.reset(seed=0)
    for k in range(5):
        assert env.agents
        _, _, terminated, truncated, _ = env.step(dict.fromkeys(env.agents, 0))
        assert not any(terminated.values())
        assert all(truncated.values()) == (k == 4)
    assert env.agents == []


def test_terminated_when_all_parked_and_spinning_keeps_reward_zero() -> None:
    # A robot starting within the tolerance, spinning: parked before and after, no motion.
    env = parking_v0.parallel_env(_tiny([{"start": [0.01, 0.0, 0.3], "goal": [0.0, 0.0]}]))
    env.reset(seed=0)
    _, rewards, terminated, truncated, infos = env.step({"robot_0": 0})
    assert terminated == {"robot_0": True} and truncated == {"robot_0": False}
    assert infos["robot_0"]["parked"] and infos["robot_0"]["distance"] == pytest.approx(0.01)
    assert rewards["robot_0"] == 0.0
    assert env.agents == []


def test_parking_bonus_and_progress_by_hand() -> None:
    start = np.array([0.0, 0.0, 0.0])
    after = exact_step(start, -0.17, -0.06 / 0.105, 0.1)  # motion 1 of the thesis robot
    robots = [{"start": start.tolist(), "goal": after[:2].tolist()}]
    env = parking_v0.parallel_env(_tiny(robots, goal_tolerance=0.005))
    obs, infos = env.reset(seed=0)
    assert not infos["robot_0"]["parked"]
    _, rewards, terminated, _, infos = env.step({"robot_0": 1})
    chord = 2 * 0.2975 * math.sin(0.06 / 0.105 * 0.1 / 2)
    # Progress (d_prev - d) / (a_1 T) with d = 0, plus the bonus; no time penalty once parked.
    assert rewards["robot_0"] == pytest.approx(chord / (0.17 * 0.1) + 10.0, abs=1e-9)
    assert terminated["robot_0"] and infos["robot_0"]["parked"]


def test_leaving_the_tolerance_takes_the_bonus_back() -> None:
    env = parking_v0.parallel_env(
        _tiny([{"start": [0.0, 0.0, 0.0], "goal": [0.0, 0.0]}, {"start": [1.0, 1.0, 0.0], "goal": [-1.0, -1.0]}]),
        goal_tolerance=0.005,
    )
    env.reset(seed=0)
    _, rewards, terminated, _, infos = env.step({"robot_0": 1, "robot_1": 0})
    d = infos["robot_0"]["distance"]
    assert d > 0.005 and not terminated["robot_0"]
    assert rewards["robot_0"] == pytest.approx(-d / 0.017 - 10.0 - 0.01, abs=1e-9)
    assert rewards["robot_1"] == pytest.approx(-0.01, abs=1e-12)  # spinning, far away: time penalty only


def _colliding_pair(**kwargs):
    # robot_0 drives backward (towards -x) into robot_1, 0.005 m of clearance away.
    robots = [{"start": [0.0, 0.0, 0.0], "goal": [1.0, 1.0]}, {"start": [-0.115, 0.0, 0.0], "goal": [-1.0, 1.0]}]
    return parking_v0.parallel_env(_tiny(robots), **kwargs)


def test_collision_terminates_by_default() -> None:
    env = _colliding_pair()
    _, infos = env.reset(seed=0)
    assert not infos["robot_0"]["collided"]
    _, rewards, terminated, _, infos = env.step({"robot_0": 1, "robot_1": 0})
    assert terminated == {"robot_0": True, "robot_1": True}
    assert infos["robot_0"]["collided"] and infos["robot_1"]["collided"]
    assert rewards["robot_1"] == pytest.approx(-20.0 - 0.01, abs=1e-12)
    assert env.agents == []


def test_collision_continue_keeps_going_and_penalising() -> None:
    env = _colliding_pair(collision="continue", collision_penalty=5.0)
    env.reset(seed=0)
    for _ in range(2):
        _, rewards, terminated, _, infos = env.step({"robot_0": 1, "robot_1": 0})
        assert not any(terminated.values())
        assert infos["robot_1"]["collided"]
        assert rewards["robot_1"] == pytest.approx(-5.0 - 0.01, abs=1e-12)
    assert env.agents == ["robot_0", "robot_1"]


def test_obstacle_collision_is_detected() -> None:
    robots = [{"start": [0.0, 0.0, 0.0], "goal": [1.0, 1.0]}]
    obstacles = [{"center": [-0.3, 0.0], "radius": 0.24}]  # clearance 0.3 - 0.24 - 0.055 = 0.005
    env = parking_v0.parallel_env(_tiny(robots, obstacles))
    env.reset(seed=0)
    _, _, terminated, _, infos = env.step({"robot_0": 1})
    assert infos["robot_0"]["collided"] and terminated["robot_0"]


def test_rgb_array_render_and_none_mode() -> None:
    env = parking_v0.parallel_env("thesis", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(dict.fromkeys(env.agents, 1))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 20  # not blank
    env.close()
    quiet = parking_v0.parallel_env("thesis")
    quiet.reset(seed=0)
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert quiet.render() is None


def test_state_is_the_flat_float32_global_state_and_poses_the_float64_poses() -> None:
    env = parking_v0.parallel_env("thesis")
    env.reset(seed=0)
    state = env.state()
    assert state.shape == (18,) == env.state_space.shape and state.dtype == np.float32
    assert env.state_space.contains(state)
    # Robot 0 starts at (-1.6, -1.6) heading 0, goal (1.2, 1.3); robot 2 at (-1.6, -0.4), goal (1.2, -0.8).
    np.testing.assert_array_equal(state[:6], np.float32([1.0, 0.0, -1.6, -1.6, 1.2, 1.3]))
    np.testing.assert_array_equal(state[12:], np.float32([1.0, 0.0, -1.6, -0.4, 1.2, -0.8]))
    env.step({"robot_0": 0, "robot_1": 1, "robot_2": 1})
    poses = env.poses
    assert poses.shape == (3, 3) and poses.dtype == np.float64
    state = env.state()
    np.testing.assert_allclose(state.reshape(3, 6)[:, 0], np.cos(poses[:, 2]), atol=1e-7)
    np.testing.assert_allclose(state.reshape(3, 6)[:, 1], np.sin(poses[:, 2]), atol=1e-7)
    np.testing.assert_array_equal(state.reshape(3, 6)[:, 2:4], poses[:, :2].astype(np.float32))
    poses[:] = 99.0  # a copy: the env is untouched
    assert not np.any(env.poses == 99.0)


def test_bounds_of_the_thesis_scenario_by_hand() -> None:
    env = parking_v0.parallel_env("thesis", max_steps=10)
    # Arena (-2.1, 1.7, -2.1, 1.9); 10 steps of at most |v| T = 0.017 m: margin 0.17 m, plus
    # 1 mm and 0.1 % of the grown extent (4.0 + 0.34 m): 0.17534 m on every side.
    grow = 0.17 + 1e-3 + 1e-3 * 4.34
    bounds = env.observation_bounds
    np.testing.assert_allclose(
        [bounds.x_lo, bounds.x_hi, bounds.y_lo, bounds.y_hi], [-2.1 - grow, 1.7 + grow, -2.1 - grow, 1.9 + grow]
    )
    big = math.hypot(3.8 + 2 * grow, 4.0 + 2 * grow)
    space = env.observation_space("robot_0")
    np.testing.assert_allclose(space.high[[2, 3, 4, 5, 7]], big, rtol=1e-6)
    np.testing.assert_allclose(space.low[[0, 1, 2, 4, 7, 8, 23]], [-1, -1, -big, 0, -0.11, 0, -0.205], rtol=1e-6)
    assert space.high[8] == 1.0 and np.isfinite(space.low).all() and np.isfinite(space.high).all()
    np.testing.assert_allclose(env.state_space.low[:6], [-1, -1, -2.1 - grow, -2.1 - grow, -2.1 - grow, -2.1 - grow])
    # The bounds follow max_steps, which PettingZoo may set after construction.
    env.max_cycles = 20
    assert env.observation_space("robot_0").high[2] > big + 0.3


def _rollout_inside_bounds(env, seed: int, steps: int) -> None:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    space = env.observation_space("robot_0")
    for _ in range(steps):
        for agent, o in obs.items():
            assert space.contains(o), (agent, o[(o < space.low) | (o > space.high)])
        assert env.state_space.contains(env.state())
        if not env.agents:
            break
        obs, _, _, _, _ = env.step(_random_actions(env, rng))


@settings(max_examples=25, deadline=None)
@given(
    n=st.integers(1, 5),
    obstacles=st.integers(0, 4),
    seed=st.integers(0, 10_000),
    disturbance=st.sampled_from(DISTURBANCES),
    magnitude=st.floats(0.0, 1.5),
    max_steps=st.integers(1, 60),
)
def test_observations_and_state_stay_inside_their_bounds_on_random_layouts(
    n: int, obstacles: int, seed: int, disturbance: dict, magnitude: float, max_steps: int
) -> None:
    # Short episodes keep the margin small (max_steps * step reach), so a bound that forgot
    # a term would be crossed; "continue" keeps robots moving through collisions.
    env = parking_v0.parallel_env(
        f"random:N={n},obstacles={obstacles},seed={seed}",
        collision="continue",
        max_steps=max_steps,
        magnitude=magnitude,
        **disturbance,
    )
    _rollout_inside_bounds(env, seed, max_steps + 1)


@pytest.mark.parametrize("name", builtin_scenarios())
def test_observations_stay_inside_their_bounds_on_builtin_scenarios(name: str) -> None:
    env = parking_v0.parallel_env(name, collision="continue", max_steps=150, disturbance="additive", magnitude=0.5)
    _rollout_inside_bounds(env, 0, 151)


def test_render_accepts_a_mode_and_infos_hold_fresh_writable_arrays() -> None:
    env = parking_v0.parallel_env("thesis", render_mode="rgb_array")
    _, infos = env.reset(seed=0)
    frame = env.render("rgb_array")  # RLlib's call
    assert frame.dtype == np.uint8 and frame.ndim == 3
    _, _, _, _, later = env.step(dict.fromkeys(env.agents, 1))
    for info in (infos["robot_0"], later["robot_0"]):
        assert info["pose"].flags.writeable and info["goal"].flags.writeable
    later["robot_0"]["goal"][:] = 0.0  # the caller's copy: the next infos are untouched
    _, _, _, _, after = env.step(dict.fromkeys(env.agents, 1))
    np.testing.assert_array_equal(after["robot_0"]["goal"], [1.2, 1.3])
    env.close()


def test_the_documentation_table_lists_every_observation_field() -> None:
    doc = parking_v0.ParkingEnv.__doc__
    for field in OWN_FIELDS + NEIGHBOR_FIELDS + OBSTACLE_FIELDS + STATE_FIELDS:
        assert field.meaning in doc
    assert "{" + "observation_table}" not in doc
    assert "| 5 + 4j |" in doc and "| 8 + D + 4k |" in doc


def test_documentation_command_of_the_readme_works() -> None:
    import swarm_env.env as module

    assert module.ParkingEnv is parking_v0.ParkingEnv
