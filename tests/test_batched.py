"""The batched simulator: bit-identical to the ParallelEnv, per-episode auto-reset, seeding, errors."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_env import parking_v0
from swarm_env.batched import NOISE_BLOCK, BatchedParking
from swarm_env.geometry import obstacle_clearances, robot_clearances
from swarm_env.scenario import load_scenario, scenario_from_dict
from swarm_env.task import EPISODES_INNER, Measurements, Task, TaskSettings
from swarm_env.task.step import _any_last, _min_last

THESIS = load_scenario("thesis")

CASES = [
    ("thesis", {"disturbance": "multiplicative", "distribution": "gaussian", "max_steps": NOISE_BLOCK + 7}),
    ("thesis", {"disturbance": "additive", "distribution": "bounded", "heading": 0.3, "max_steps": 50}),
    # Random layouts with collisions ending episodes at different steps (desynchronised resets).
    (
        "random:N=6,obstacles=3,seed=2,arena=1.5,spacing=0.02",
        {"disturbance": "additive", "distribution": "gaussian", "magnitude": 1.5, "max_steps": 90},
    ),
]


@pytest.mark.parametrize(
    ("scenario", "kwargs", "n_envs", "n_steps"),
    [c + (4, 300) for c in CASES]
    + [
        # Past EPISODES_INNER the clearances are computed in another memory order, and numpy's
        # loops run full SIMD widths: the bits must not change.
        CASES[0] + (EPISODES_INNER + 21, 80),
        CASES[2] + (EPISODES_INNER + 3, 100),
    ],
)
def test_batched_is_bit_identical_to_parallel_env_across_auto_resets(
    scenario: str, kwargs: dict, n_envs: int, n_steps: int
) -> None:
    seed = 11
    sim = BatchedParking(scenario, n_envs, **kwargs)
    envs = [parking_v0.parallel_env(scenario, **kwargs) for _ in range(n_envs)]
    obs, _ = sim.reset(seed=seed)
    for b, env in enumerate(envs):
        env_obs, _ = env.reset(seed=seed + b)
        np.testing.assert_array_equal(obs[b], np.stack(list(env_obs.values())))
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(n_steps):
        actions = rng.integers(0, sim.scenario.robot.n_motions, (n_envs, sim.n_robots))
        obs, rewards, terminated, truncated, infos = sim.step(actions)
        for b, env in enumerate(envs):
            env_obs, env_rew, env_term, env_trunc, env_info = env.step(
                dict(zip(env.possible_agents, actions[b].tolist(), strict=True))
            )
            agents = env.possible_agents
            np.testing.assert_array_equal(rewards[b], [env_rew[a] for a in agents])
            np.testing.assert_array_equal(infos["pose"][b], np.stack([env_info[a]["pose"] for a in agents]))
            np.testing.assert_array_equal(infos["collided"][b], [env_info[a]["collided"] for a in agents])
            assert terminated[b] == env_term["robot_0"] and truncated[b] == env_trunc["robot_0"]
            env_obs = np.stack(list(env_obs.values()))
            if terminated[b] or truncated[b]:
                ends += 1
                assert infos["_final_obs"][b]
                np.testing.assert_array_equal(infos["final_obs"][b], env_obs)
                env_obs = np.stack(list(env.reset()[0].values()))  # no seed: the generator goes on
            np.testing.assert_array_equal(obs[b], env_obs)
            np.testing.assert_array_equal(sim.poses[b], env.poses)
    assert ends >= n_envs  # every slot has ended at least one episode


def test_collisions_do_end_episodes_in_the_crowded_case() -> None:
    scenario, kwargs = CASES[2]
    sim = BatchedParking(scenario, 8, **kwargs)
    sim.reset(seed=0)
    rng = np.random.default_rng(0)
    terminated_any = False
    for _ in range(90):
        _, _, terminated, _, infos = sim.step(rng.integers(0, 2, (8, sim.n_robots)))
        terminated_any |= bool((terminated & infos["collided"].any(axis=1)).any())
    assert terminated_any


def test_auto_reset_restarts_only_the_ended_episode() -> None:
    raw = load_scenario("thesis").to_dict()
    raw["robots"] = [{"start": [0.0, 0.0, 0.0], "goal": [0.0, 0.0]}]  # parked at the start
    raw["goal_tolerance"] = 0.005  # one step of motion 1 (0.017 m) leaves it
    sim = BatchedParking(scenario_from_dict(raw, "<test>"), 3, max_steps=4)
    sim.reset(seed=0)
    # Episode 1 spins, so it is still parked after the step: it ends; the others drive away.
    obs, rewards, terminated, truncated, infos = sim.step(np.array([[1], [0], [1]]))
    assert terminated.tolist() == [False, True, False]
    assert infos["_final_obs"].tolist() == [False, True, False]
    np.testing.assert_array_equal(sim.episode_steps, [1, 0, 1])
    np.testing.assert_array_equal(sim.poses[1], sim.scenario.starts)
    assert not np.array_equal(sim.poses[0], sim.scenario.starts)
    np.testing.assert_array_equal(infos["final_obs"][0], 0.0)
    np.testing.assert_array_equal(infos["pose"][1, 0, :2], [0.0, 0.0])  # the step taken, before the reset
    assert infos["pose"][1, 0, 2] != 0.0
    # Truncation at max_steps for the others, reset within the same call.
    for _ in range(3):
        obs, rewards, terminated, truncated, infos = sim.step(np.array([[1], [1], [1]]))
    assert truncated.tolist() == [True, False, True]
    assert not terminated.any()
    np.testing.assert_array_equal(sim.episode_steps, [0, 3, 0])
    np.testing.assert_array_equal(sim.poses[[0, 2]], np.broadcast_to(sim.scenario.starts, (2, 1, 3)))
    np.testing.assert_array_equal(obs[0], obs[2])  # both are fresh first observations
    np.testing.assert_array_equal(infos["final_obs"][0], infos["final_obs"][2])
    assert not np.array_equal(infos["final_obs"][0], obs[0])


def test_seeds_per_episode() -> None:
    kwargs = {"disturbance": "multiplicative", "distribution": "bounded"}
    a = BatchedParking("thesis", 3, **kwargs)
    b = BatchedParking("thesis", 3, **kwargs)
    a.reset(seed=5)
    b.reset(seed=[5, 6, 7])
    ones = np.ones((3, 3), dtype=np.int64)
    a.step(ones)
    b.step(ones)
    np.testing.assert_array_equal(a.poses, b.poses)
    assert not np.array_equal(a.poses[0], a.poses[1])  # episodes have their own noise
    with pytest.raises(ValueError, match="seed"):
        a.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="seed"):
        a.reset(seed=-1)


@pytest.mark.parametrize(
    ("actions", "match"),
    [
        (np.zeros((2, 2), dtype=np.int64), "shape"),
        (np.zeros((2, 3)), "integer"),
        (np.array([[0, 0, 0], [0, 2, 0]]), r"actions\[1, 1\] \(robot_1\).*2"),
        (np.array([[0, -1, 0], [0, 0, 0]]), r"robot_1.*-1"),
    ],
)
def test_invalid_actions_raise(actions: np.ndarray, match: str) -> None:
    sim = BatchedParking("thesis", 2)
    sim.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        sim.step(actions)


def test_without_auto_reset_an_ended_episode_must_be_reset() -> None:
    sim = BatchedParking("thesis", 2, autoreset=False, max_steps=1)
    sim.reset(seed=0)
    _, _, _, truncated, infos = sim.step(np.zeros((2, 3), dtype=np.int64))
    assert truncated.all() and "final_obs" not in infos
    with pytest.raises(ValueError, match="reset"):
        sim.step(np.zeros((2, 3), dtype=np.int64))


def test_bad_construction_raises() -> None:
    with pytest.raises(ValueError, match="num_envs"):
        BatchedParking("thesis", 0)
    with pytest.raises(ValueError, match="unknown argument 'foo'"):
        BatchedParking("thesis", 2, foo=1)


def test_spaces_and_memory_scale_with_the_batch() -> None:
    small = BatchedParking("thesis", 10, disturbance="additive")
    large = BatchedParking("thesis", 1000, disturbance="additive")
    assert large.observation_space.shape == (1000, 3, 29)
    assert large.single_action_space.nvec.tolist() == [2, 2, 2]
    obs, _ = large.reset(seed=0)
    assert obs.shape == (1000, 3, 29) and obs.dtype == np.float32
    per_robot = large.memory_bytes() / (1000 * 3)
    assert per_robot == pytest.approx(small.memory_bytes() / 30, rel=0.01)
    assert per_robot >= NOISE_BLOCK * 3 * 8  # at least the noise block


@pytest.mark.parametrize("shape", [(5, 3, 4), (2000, 3, 5), (40, 2, 20)])
def test_min_last_is_the_minimum(shape: tuple[int, ...]) -> None:
    values = np.random.default_rng(0).normal(size=shape)
    np.testing.assert_array_equal(_min_last(values), values.min(axis=-1))


@pytest.mark.parametrize("collision", ["terminate", "continue"])
@pytest.mark.parametrize("fill", [None, False, True])
def test_episode_end_matches_numpy_reductions(fill: bool | None, collision: str) -> None:
    # The counts that settle the usual cases must give what all/any over the robots give.
    rng = np.random.default_rng(1)
    task = Task(THESIS, TaskSettings(collision=collision), 7)
    for steps in (np.full(7, 3), np.arange(7)):
        parked, collided = rng.random((7, 3)) < 0.5, rng.random((7, 3)) < 0.2
        if fill is not None:
            parked[...] = fill
        m = Measurements(np.zeros((2, 7, 3)), np.zeros((7, 3)), np.zeros((7, 3, 5)), parked, collided)
        terminated, truncated, ended = task.episode_end(m, steps, np.array(5))
        expected = parked.all(axis=-1) | (collided.any(axis=-1) if collision == "terminate" else False)
        np.testing.assert_array_equal(terminated, expected)
        np.testing.assert_array_equal(truncated, (steps >= 5) & ~expected)
        assert ended == bool((terminated | truncated).any())
    assert not _any_last(np.zeros((3, 0), dtype=bool)).any()
    np.testing.assert_array_equal(_any_last(collided), collided.any(axis=-1))


@pytest.mark.parametrize("num_envs", [1, EPISODES_INNER + 5])
def test_one_clearance_table_is_bit_identical_to_the_geometry_functions(num_envs: int) -> None:
    # The task computes robot and obstacle clearances in one call; the bits must be those of
    # robot_clearances and obstacle_clearances (collisions and observations depend on them).
    scenario = load_scenario("random:N=5,obstacles=3,seed=7")
    task = Task(scenario, BatchedParking(scenario).settings, num_envs)
    rng = np.random.default_rng(3)
    poses = np.concatenate([rng.uniform(-2, 2, (num_envs, 5, 2)), rng.uniform(-3, 3, (num_envs, 5, 1))], axis=-1)
    m = task.measure(poses)
    r = scenario.robot.radius
    np.testing.assert_array_equal(m.robot_clearance, robot_clearances(poses[..., :2], r))
    centers, radii = scenario.obstacle_centers, scenario.obstacle_radii
    np.testing.assert_array_equal(m.obstacle_clearance, obstacle_clearances(poses[..., :2], centers, radii, r))
    np.testing.assert_array_equal(m.to_goal, scenario.goals - poses[..., :2])
    np.testing.assert_array_equal(m.collided, (m.clearance < 0).any(axis=-1))


def test_partial_reset_restarts_only_the_masked_episodes() -> None:
    kwargs = {"disturbance": "multiplicative", "distribution": "gaussian", "max_steps": 50}
    sim = BatchedParking("thesis", 3, autoreset=False, **kwargs)
    sim.reset(seed=[1, None, 3])  # None: episode 1 continues its (fresh) generator
    ones = np.ones((3, 3), dtype=np.int64)
    for _ in range(4):
        sim.step(ones)
    running = sim.poses[1].copy()
    mask = np.array([True, False, True])
    obs, infos = sim.reset(seed=10, mask=mask)  # episode 1's seed (11) is not used
    np.testing.assert_array_equal(sim.episode_steps, [0, 4, 0])
    np.testing.assert_array_equal(sim.poses[1], running)
    np.testing.assert_array_equal(sim.poses[[0, 2]], np.broadcast_to(sim.scenario.starts, (2, 3, 3)))
    # The restarted episodes are those of a fresh simulator seeded 10 and 12.
    fresh = BatchedParking("thesis", 2, autoreset=False, **kwargs)
    fresh_obs, _ = fresh.reset(seed=[10, 12])
    np.testing.assert_array_equal(obs[[0, 2]], fresh_obs)
    for _ in range(3):
        stepped = sim.step(ones)[0]
        np.testing.assert_array_equal(stepped[[0, 2]], fresh.step(ones[:2])[0])
    with pytest.raises(ValueError, match="mask: expected 3 booleans"):
        sim.reset(mask=np.array([1, 0, 1]))
    with pytest.raises(ValueError, match="seed"):
        sim.reset(seed=[1, -2, None])


@pytest.mark.parametrize("autoreset", [False, True])
def test_restart_and_step_restarts_some_and_steps_the_others_bit_for_bit(autoreset: bool) -> None:
    kwargs = {"disturbance": "additive", "distribution": "gaussian", "max_steps": NOISE_BLOCK, "action_mask": True}
    sim = BatchedParking("thesis", 2, autoreset=autoreset, **kwargs)
    envs = [parking_v0.parallel_env("thesis", **kwargs) for _ in range(2)]
    sim.reset(seed=4)
    for b, env in enumerate(envs):
        env.reset(seed=4 + b)
    rng = np.random.default_rng(3)

    def env_step(env, actions):
        return env.step(dict(zip(env.possible_agents, actions.tolist(), strict=True)))

    for _ in range(NOISE_BLOCK - 1):  # episode 0 runs out of its noise block at the next step
        actions = rng.integers(0, 2, (2, 3))
        sim.step(actions)
        for env, a in zip(envs, actions, strict=True):
            env_step(env, a)
    sim.episode_steps[1] -= 10  # episode 1 truncates later
    envs[1].max_steps = NOISE_BLOCK + 10
    actions = rng.integers(0, 2, (2, 3))
    _, _, _, truncated, _ = sim.step(actions)
    assert truncated[0] and not truncated[1]
    for env, a in zip(envs, actions, strict=True):
        env_step(env, a)
    restart = np.array([True, False])
    actions = rng.integers(0, 2, (2, 3))
    obs, rewards, terminated, truncated, infos = sim.restart_and_step(actions, restart)
    env_obs, env_infos = envs[0].reset()  # no seed: the generator continues
    agents = envs[0].possible_agents
    np.testing.assert_array_equal(obs[0], np.stack([env_obs[a] for a in agents]))
    assert rewards[0].tolist() == [0.0] * 3 and not terminated[0] and not truncated[0]
    np.testing.assert_array_equal(infos["pose"][0], sim.scenario.starts)
    np.testing.assert_array_equal(infos["action_mask"][0], np.stack([env_infos[a]["action_mask"] for a in agents]))
    step = env_step(envs[1], actions[1])
    np.testing.assert_array_equal(obs[1], np.stack([step[0][a] for a in agents]))
    np.testing.assert_array_equal(rewards[1], [step[1][a] for a in agents])
    assert sim.episode_steps.tolist() == [0, NOISE_BLOCK - 10 + 1]
    # The restarted episode's next steps are those of the reset env (its generator was not drawn from).
    for _ in range(5):
        actions = rng.integers(0, 2, (2, 3))
        obs = sim.step(actions)[0]
        for b, env in enumerate(envs):
            np.testing.assert_array_equal(obs[b], np.stack([o for o in env_step(env, actions[b])[0].values()]))
    with pytest.raises(ValueError, match="restart: expected 2 booleans"):
        sim.restart_and_step(actions, [True])
