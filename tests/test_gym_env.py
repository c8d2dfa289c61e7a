"""The Gymnasium env: registration, Gymnasium's checker, vector envs, SB3, and bit-identity with the ParallelEnv."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import swarm_env  # noqa: F401  (the import registers the id)
from swarm_env.gym_env import ENV_ID, ParkingGymEnv, register
from swarm_env.parking_v0 import parallel_env

NOISY = {"disturbance": "multiplicative", "distribution": "gaussian", "magnitude": 0.4}


def test_registered_on_import_and_once():
    assert ENV_ID in gymnasium.registry
    register()  # a second registration would warn and replace the spec
    env = gymnasium.make(ENV_ID, scenario="thesis")
    assert isinstance(env.unwrapped, ParkingGymEnv)
    assert env.unwrapped.scenario.name == "thesis"
    env.close()


@pytest.mark.parametrize("scenario", ["thesis", "three_motions", "random:N=5,obstacles=2,seed=3"])
@pytest.mark.parametrize("overrides", [{}, NOISY])
def test_check_env_passes(scenario, overrides):
    env = gymnasium.make(ENV_ID, scenario=scenario, **overrides)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_spaces_are_the_parallel_envs_side_by_side():
    env = ParkingGymEnv("three_motions")
    par = parallel_env("three_motions")
    n, m = len(par.possible_agents), par.scenario.robot.n_motions
    assert env.action_space == gymnasium.spaces.MultiDiscrete([m] * n)
    single = par.observation_space("robot_0")
    assert env.observation_space.shape == (n * single.shape[0],)
    assert env.observation_space.dtype == np.float32
    np.testing.assert_array_equal(
        env.observation_space.low.reshape(n, -1), np.broadcast_to(single.low, (n,) + single.shape)
    )
    np.testing.assert_array_equal(
        env.observation_space.high.reshape(n, -1), np.broadcast_to(single.high, (n,) + single.shape)
    )
    assert np.isfinite(env.observation_space.low).all() and np.isfinite(env.observation_space.high).all()


@pytest.mark.parametrize("overrides", [{}, NOISY])
def test_steps_bit_identically_to_the_parallel_env(overrides):
    gym_env = ParkingGymEnv("thesis", max_steps=40, **overrides)
    par = parallel_env("thesis", max_steps=40, **overrides)
    rng = np.random.default_rng(7)
    for seed in (3, None):  # a seeded episode, then one that continues the generator
        obs, info = gym_env.reset(seed=seed)
        par_obs, par_infos = par.reset(seed=seed)
        assert obs.tobytes() == np.concatenate([par_obs[a] for a in par.possible_agents]).tobytes()
        np.testing.assert_array_equal(info["pose"], np.array([par_infos[a]["pose"] for a in par.possible_agents]))
        done = False
        while not done:
            action = rng.integers(0, 2, size=3)
            obs, reward, terminated, truncated, info = gym_env.step(action)
            p_obs, p_rew, p_term, p_trunc, p_infos = par.step({f"robot_{i}": int(a) for i, a in enumerate(action)})
            agents = list(p_obs)
            assert obs.tobytes() == np.concatenate([p_obs[a] for a in agents]).tobytes()
            robot_rewards = np.array([p_rew[a] for a in agents])
            assert info["rewards"].tobytes() == robot_rewards.tobytes()
            assert reward == robot_rewards.sum()
            assert (terminated, truncated) == (p_term["robot_0"], p_trunc["robot_0"])
            for key in ("pose", "distance", "parked", "collided"):
                assert info[key].tobytes() == np.array([p_infos[a][key] for a in agents]).tobytes(), key
            assert gym_env.state().tobytes() == par.state().tobytes()
            done = terminated or truncated
        assert truncated  # random motions do not park the thesis team within 40 steps


def test_np_random_is_the_disturbance_generator():
    env = ParkingGymEnv("thesis", **NOISY)
    env.reset(seed=5)
    assert env.np_random is env.parallel.np_random
    assert env.np_random_seed == 5
    first = env.step(np.zeros(3, dtype=np.int64))[0]
    env.reset(seed=5)
    assert env.step(np.zeros(3, dtype=np.int64))[0].tobytes() == first.tobytes()
    env.reset(seed=6)
    # Spinning never displaces a robot under the multiplicative model; backward arcs do.
    moved = env.step(np.ones(3, dtype=np.int64))[0]
    env.reset(seed=5)
    assert env.step(np.ones(3, dtype=np.int64))[0].tobytes() != moved.tobytes()


def test_truncates_after_max_steps_and_refuses_bad_actions():
    env = ParkingGymEnv("thesis", max_steps=5)
    env.reset(seed=0)
    ends = [env.step(np.zeros(3, dtype=np.int64))[2:4] for _ in range(5)]
    assert ends == [(False, False)] * 4 + [(False, True)]
    with pytest.raises(ValueError, match="reset"):
        env.step(np.zeros(3, dtype=np.int64))
    env.reset()
    with pytest.raises(ValueError, match=r"action: expected shape \(3,\)"):
        env.step(np.zeros(2, dtype=np.int64))
    with pytest.raises(ValueError, match="dtype"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="robot_1.*motion 2"):
        env.step(np.array([0, 2, 0]))
    with pytest.raises(ValueError, match="render_mode"):
        ParkingGymEnv("thesis", render_mode="video")


def test_render_rgb_array():
    env = gymnasium.make(ENV_ID, scenario="thesis", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0  # a drawing, not a blank frame
    env.close()


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_envs_step_like_single_envs(mode):
    vec = gymnasium.make_vec(ENV_ID, num_envs=2, vectorization_mode=mode, scenario="thesis", **NOISY)
    singles = [ParkingGymEnv("thesis", **NOISY) for _ in range(2)]
    obs, _ = vec.reset(seed=10)
    expected = [env.reset(seed=10 + i)[0] for i, env in enumerate(singles)]
    np.testing.assert_array_equal(obs, np.stack(expected))
    rng = np.random.default_rng(0)
    for _ in range(20):
        actions = rng.integers(0, 2, size=(2, 3))
        obs, rewards, terminated, truncated, _ = vec.step(actions)
        results = [env.step(a) for env, a in zip(singles, actions, strict=True)]
        np.testing.assert_array_equal(obs, np.stack([r[0] for r in results]))
        np.testing.assert_array_equal(rewards, [r[1] for r in results])
        assert not terminated.any() and not truncated.any()
    vec.close()


def test_stable_baselines3_make_vec_env():
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env as sb3_check_env
    from stable_baselines3.common.env_util import make_vec_env

    sb3_check_env(ParkingGymEnv("thesis"))
    vec = make_vec_env(ENV_ID, n_envs=2, seed=0, env_kwargs={"scenario": "thesis", "max_steps": 8})
    obs = vec.reset()
    assert obs.shape == (2, 87)
    model = sb3.PPO("MlpPolicy", vec, n_steps=16, batch_size=16, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=32)  # crosses an episode end (max_steps = 8): SB3's auto-reset
    assert model.num_timesteps == 32
    vec.close()


def test_action_masks_stacked_in_info():
    env = ParkingGymEnv("thesis", action_mask=True)
    par = parallel_env("thesis", action_mask=True)
    _, info = env.reset(seed=0)
    _, par_infos = par.reset(seed=0)
    expected = np.array([par_infos[a]["action_mask"] for a in par.possible_agents])
    assert info["action_mask"].shape == (3, 2) and info["action_mask"].tobytes() == expected.tobytes()
    _, _, _, _, info = env.step(np.ones(3, dtype=np.int64))
    par_infos = par.step(dict.fromkeys(par.possible_agents, 1))[4]
    assert (
        info["action_mask"].tobytes() == np.array([par_infos[a]["action_mask"] for a in par.possible_agents]).tobytes()
    )
