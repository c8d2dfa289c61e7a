"""The SB3 adapter: one sub-environment per robot, episode ends, seeding, curriculum."""

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from swarm_env.dynamics import step as exact_step
from swarm_env.dynamics import wrap_angle
from swarm_env.scenario import load_scenario, scenario_from_dict
from train.adapter import HELD_OUT_SEED_BASE, ParkingVecEnv, RandomScenarios, held_out_scenarios

THESIS = load_scenario("thesis")


def _spin_all(env: ParkingVecEnv) -> np.ndarray:
    return np.zeros(env.num_envs, dtype=np.int64)


def test_one_sub_environment_per_robot_and_hand_derived_first_observation():
    env = ParkingVecEnv("thesis", copies=4)
    assert env.num_envs == 4 * 3
    assert env.observation_space.shape == (5 + 4 * (3 + 3),)
    assert env.action_space.n == 2
    obs = env.reset()
    assert obs.shape == (12, env.observation_space.shape[0]) and obs.dtype == np.float32
    # Thesis starts have heading 0, so the robot frame is the world frame: the goal is goal - start.
    for c in range(4):
        for i in range(3):
            row = obs[c * 3 + i]
            offset = THESIS.goals[i] - THESIS.starts[i, :2]
            np.testing.assert_allclose(row[:5], [1.0, 0.0, *offset, np.hypot(*offset)], rtol=1e-6)
    # Neighbour slot of robot 0: its nearest other robot by clearance (robot 2, 1.2 m above), present.
    np.testing.assert_allclose(obs[0, 5:9], [0.0, 1.2, 1.2 - 0.11, 1.0], atol=1e-6)
    # Only two other robots exist: the third neighbour slot is zero padding, presence 0.
    np.testing.assert_array_equal(obs[0, 13:17], 0.0)


def test_rows_match_the_simulators_per_robot_observations_and_poses_follow_eq_8():
    env = ParkingVecEnv("thesis", copies=2)
    env.seed(0)
    env.reset()
    rng = np.random.default_rng(1)
    poses = np.broadcast_to(THESIS.starts, (2, 3, 3)).copy()
    v, omega = THESIS.robot.v, THESIS.robot.omega
    for _ in range(40):
        actions = rng.integers(0, 2, env.num_envs)
        obs, _rewards, dones, infos = env.step(actions)
        a = actions.reshape(2, 3)
        poses = exact_step(poses, v[a], omega[a], THESIS.dt)
        poses[..., 2] = wrap_angle(poses[..., 2])
        assert not dones.any()
        for k in range(env.num_envs):
            c, i = divmod(k, 3)
            np.testing.assert_allclose(infos[k]["pose"][:2], poses[c, i, :2], atol=1e-12)
            assert abs(wrap_angle(infos[k]["pose"][2] - poses[c, i, 2])) < 1e-12  # same heading, either side of pi
            np.testing.assert_array_equal(infos[k]["goal"], THESIS.goals[i])
            # Independent check of the observation: goal in the robot frame and its distance.
            cos, sin = np.cos(poses[c, i, 2]), np.sin(poses[c, i, 2])
            g = THESIS.goals[i] - poses[c, i, :2]
            expected = [cos, sin, cos * g[0] + sin * g[1], cos * g[1] - sin * g[0], np.hypot(*g)]
            np.testing.assert_allclose(obs[k, :5], expected, rtol=1e-5, atol=1e-6)
    # The simulator the adapter wraps gives the same rows in (copy, robot) order.
    sim_obs = env.sims[0].task.observe(env.sims[0].poses, env.sims[0].task.measure(env.sims[0].poses))
    np.testing.assert_array_equal(obs, sim_obs.reshape(6, -1))


def test_truncation_sets_terminal_observation_and_time_limit_flag_then_resets():
    env = ParkingVecEnv("thesis", copies=2, max_steps=5)
    first = env.reset()
    for t in range(5):
        obs, rewards, dones, infos = env.step(_spin_all(env))
        if t < 4:
            assert not dones.any()
            assert all("terminal_observation" not in info for info in infos)
    assert dones.all()
    # Spinning five steps turns every robot by 5 * T * omega_0 in place; the next episode starts over.
    theta = wrap_angle(5 * THESIS.dt * THESIS.robot.omega[0])
    for k, info in enumerate(infos):
        assert info["TimeLimit.truncated"] is True
        terminal = info["terminal_observation"]
        np.testing.assert_allclose(terminal[:2], [np.cos(theta), np.sin(theta)], rtol=1e-6)
        np.testing.assert_allclose(terminal[4], first[k, 4], rtol=1e-6)
    np.testing.assert_array_equal(obs, first)
    # Time penalty only (no progress, no parking, no collision) on the last step.
    np.testing.assert_allclose(rewards, -0.01, rtol=1e-6)


def _parked_at_start(max_steps: int = 50):
    raw = THESIS.to_dict()
    raw["name"] = "parked-at-start"
    for robot in raw["robots"]:
        robot["goal"] = [robot["start"][0] + 0.01, robot["start"][1]]
    return scenario_from_dict(raw), max_steps


def test_termination_has_terminal_observation_but_no_time_limit_flag():
    scenario, _ = _parked_at_start()
    # max_steps = 1: termination and the time limit coincide; termination wins.
    for max_steps in (50, 1):
        env = ParkingVecEnv(scenario, copies=3, max_steps=max_steps)
        env.reset()
        obs, rewards, dones, infos = env.step(_spin_all(env))
        assert dones.all()
        for info in infos:
            assert info["parked"] is True
            assert info["TimeLimit.truncated"] is False
            assert info["terminal_observation"].shape == env.observation_space.shape


def test_only_the_ended_copy_resets():
    env = ParkingVecEnv("thesis", copies=2, max_steps=3)
    env.reset()
    env.step(_spin_all(env))
    env.step(_spin_all(env))
    # Copy 1 one step behind: it is still running when copy 0 hits the time limit.
    env.sims[0].episode_steps[1] = 1
    _obs, _r, dones, infos = env.step(_spin_all(env))
    np.testing.assert_array_equal(dones, [True] * 3 + [False] * 3)
    assert all("terminal_observation" in info for info in infos[:3])
    assert all("terminal_observation" not in info for info in infos[3:])


def test_seed_makes_observations_reproducible_and_different_seeds_differ_under_disturbance():
    def rollout(seed: int) -> np.ndarray:
        env = ParkingVecEnv("thesis", copies=3, disturbance="multiplicative", max_steps=60)
        assert env.seed(seed) == [seed + k for k in range(9)]
        frames = [env.reset()]
        actions = np.random.default_rng(5).integers(0, 2, (150, env.num_envs))
        for a in actions:  # crosses two auto-resets (max_steps = 60)
            frames.append(env.step(a)[0])
        return np.stack(frames)

    a, b, c = rollout(11), rollout(11), rollout(12)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    # Copy c is seeded with the seed of its robot 0: copies differ from each other too.
    assert not np.allclose(a[:, 0:3], a[:, 3:6])


def test_ppo_seed_is_reproducible_through_the_adapter():
    torch.set_num_threads(1)

    def train(seed: int) -> np.ndarray:
        env = ParkingVecEnv("thesis", copies=2, disturbance="multiplicative")
        model = PPO("MlpPolicy", env, n_steps=32, batch_size=64, n_epochs=1, seed=seed, device="cpu")
        model.learn(2 * 32 * env.num_envs)
        return torch.nn.utils.parameters_to_vector(model.policy.parameters()).detach().numpy()

    np.testing.assert_array_equal(train(3), train(3))


def test_curriculum_draws_seeded_scenarios_per_copy_and_redraws_at_episode_end():
    source = RandomScenarios(n_robots=2, min_obstacles=1, max_obstacles=3)

    def names(seed: int):
        env = ParkingVecEnv(source, copies=4, max_steps=4)
        env.seed(seed)
        env.reset()
        before = [s.name for s in env.scenarios]
        for _ in range(4):
            _obs, _r, dones, infos = env.step(_spin_all(env))
        return env, before, dones, infos

    env, before, dones, infos = names(2)
    assert env.num_envs == 8 and len(set(before)) == 4
    assert all(s.n_robots == 2 and 1 <= s.n_obstacles <= 3 for s in env.scenarios)
    assert all(int(name.rsplit("=", 1)[1]) < HELD_OUT_SEED_BASE for name in before)
    assert dones.all() and all(info["TimeLimit.truncated"] for info in infos)
    after = [s.name for s in env.scenarios]
    assert set(after).isdisjoint(before)
    # The first observation of each new episode is that of its new scenario's starts.
    obs = env.step(_spin_all(env))[0]
    assert obs.shape == (8, env.observation_space.shape[0])
    assert names(2)[1] == before and names(3)[1] != before
    assert all(s.name.endswith(f"seed={HELD_OUT_SEED_BASE + k}") for k, s in enumerate(held_out_scenarios(3)))


def test_vec_env_attribute_methods():
    env = ParkingVecEnv("thesis", copies=2)
    assert env.get_attr("render_mode") == [None] * 6
    assert [s.name for s in env.get_attr("scenario", indices=[0, 5])] == ["thesis", "thesis"]
    env.set_attr("max_steps", 7)
    assert env.get_attr("max_steps", indices=3) == [7]
    assert env.env_method("memory_bytes", indices=[0, 1]) == [env.sims[0].memory_bytes()] * 2
    assert env.env_is_wrapped(object) == [False] * 6
    with pytest.raises(ValueError, match="sub-environment 6"):
        env.get_attr("scenario", indices=6)


@pytest.mark.parametrize(
    "actions, match",
    [(np.zeros(5, dtype=np.int64), "expected 6 integer motions"), (np.full(6, 2), r"actions\[0\]: motion 2")],
)
def test_bad_actions_and_arguments_raise(actions, match):
    env = ParkingVecEnv("thesis", copies=2)
    env.reset()
    with pytest.raises(ValueError, match=match):
        env.step(actions)
    with pytest.raises(ValueError, match="copies"):
        ParkingVecEnv("thesis", copies=0)
    with pytest.raises(ValueError, match="max_obstacles"):
        RandomScenarios(min_obstacles=2, max_obstacles=1)


def test_set_attr_survives_the_curriculum_redraw_at_episode_end():
    # Built with max_steps = 4, then set to 6: both the running episodes and the episodes of the
    # scenarios drawn at their end must run 6 steps (spinning never parks nor collides).
    env = ParkingVecEnv(RandomScenarios(n_robots=2, max_obstacles=1), copies=2, max_steps=4)
    env.seed(0)
    env.reset()
    env.set_attr("max_steps", 6)
    ends = []
    for t in range(1, 13):
        _obs, _r, dones, infos = env.step(_spin_all(env))
        if dones.any():
            assert dones.all() and all(info["TimeLimit.truncated"] for info in infos)
            ends.append(t)
    assert ends == [6, 12]
    assert env.get_attr("max_steps") == [6] * 4
    # Only the copies named keep it: copy 1 (indices 2, 3) goes back to nothing set on it.
    env.set_attr("max_steps", 3, indices=[0, 1])
    assert env.get_attr("max_steps") == [3, 3, 6, 6]
