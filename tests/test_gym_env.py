"""The Gymnasium env: registration, Gymnasium's checker, vector envs, SB3, and bit-identity with the ParallelEnv."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import swarm_env  # noqa: F401  (the import registers the id)
from swarm_env.batched import NOISE_BLOCK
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


# -- the vector entry point ------------------------------------------------------------------
def assert_same(a, b, where: str = "") -> None:
    """``a`` and ``b`` equal bit for bit: types, keys (in any order), dtypes, shapes and bytes."""
    assert type(a) is type(b), f"{where}: {type(a).__name__} != {type(b).__name__}"
    if isinstance(a, dict):
        assert sorted(a) == sorted(b), f"{where}: keys {sorted(a)} != {sorted(b)}"
        for key in a:
            assert_same(a[key], b[key], f"{where}[{key!r}]")
    elif isinstance(a, tuple):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert a.shape == b.shape, where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray):
        assert (a.dtype, a.shape) == (b.dtype, b.shape), f"{where}: {a.dtype}{a.shape} != {b.dtype}{b.shape}"
        assert a.tobytes() == b.tobytes(), f"{where}: values differ"
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


# Collisions and parking end episodes at different steps (staggered auto-resets); the noise
# makes every restart continue a generator.
VECTOR_CASES = {
    "thesis": ("thesis", {**NOISY, "max_steps": 9, "action_mask": True}),
    # Episodes end as their noise block runs out: the step that restarts them must draw nothing.
    "block": ("thesis", {**NOISY, "max_steps": NOISE_BLOCK}),
    "crowded": (
        "random:N=10,obstacles=3,seed=2,arena=1.5,spacing=0.02",
        {"disturbance": "additive", "distribution": "gaussian", "magnitude": 1.5, "max_steps": 30, "action_mask": True},
    ),
}


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
# 19 episodes: past EPISODES_INNER, the batched simulator's other memory order.
@pytest.mark.parametrize(("case", "num_envs"), [("thesis", 3), ("crowded", 4), ("block", 2), ("thesis", 19)])
def test_vector_entry_point_is_bit_identical_to_sync_single_envs(mode: str, case: str, num_envs: int) -> None:
    from gymnasium.vector import AutoresetMode

    from swarm_env.gym_vector import ParkingVectorEnv

    scenario, kwargs = VECTOR_CASES[case]
    vec = gymnasium.make_vec(
        ENV_ID,
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        scenario=scenario,
        autoreset_mode=mode,
        **kwargs,
    )
    assert isinstance(vec, ParkingVectorEnv) and vec.metadata["autoreset_mode"] is AutoresetMode(mode)
    sync = gymnasium.make_vec(
        ENV_ID,
        num_envs=num_envs,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": mode},
        scenario=scenario,
        **kwargs,
    )
    assert vec.single_observation_space == sync.single_observation_space
    assert vec.observation_space == sync.observation_space
    assert vec.single_action_space == sync.single_action_space and vec.action_space == sync.action_space
    assert_same(vec.reset(seed=40), sync.reset(seed=40), "reset")
    assert vec.np_random_seed == sync.np_random_seed == tuple(range(40, 40 + num_envs))
    rng = np.random.default_rng(1)
    ends = restarts = 0
    for t in range(150 if case == "block" else 60):
        actions = rng.integers(0, vec.scenario.robot.n_motions, (num_envs, vec.scenario.n_robots))
        result = vec.step(actions)
        assert_same(result, sync.step(actions), f"step {t}")
        ends += int((result[2] | result[3]).sum())
        infos = result[4]
        restarts += int("final_obs" in infos or "rewards" not in infos or not infos["_rewards"].all())
        if t == 30:  # a seeded reset mid-run, then the generators continue
            assert_same(vec.reset(seed=[7 + b for b in range(num_envs)]), sync.reset(seed=list(range(7, 7 + num_envs))))
    assert ends >= num_envs and restarts > 0  # episodes did end and restart
    vec.close()
    sync.close()


def test_make_vec_picks_the_vector_entry_point_and_steps_moving_robots() -> None:
    from swarm_env.gym_vector import ParkingVectorEnv

    vec = gymnasium.make_vec(ENV_ID, num_envs=5, scenario="thesis")
    assert isinstance(vec, ParkingVectorEnv) and vec.num_envs == 5
    assert vec.spec.id == ENV_ID and vec.spec.kwargs["vectorization_mode"] == "vector_entry_point"
    obs, _ = vec.reset(seed=0)
    next_obs, rewards, *_ = vec.step(np.ones((5, 3), dtype=np.int64))
    assert obs.shape == next_obs.shape == (5, 87) and rewards.shape == (5,) and rewards.dtype == np.float64
    assert not np.array_equal(obs, next_obs) and (rewards != -0.03).all()


def test_disabled_autoreset_and_partial_resets_match_sync() -> None:
    kwargs = {"scenario": "thesis", "max_steps": 4, **NOISY}
    vec = gymnasium.make_vec(
        ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", autoreset_mode="Disabled", **kwargs
    )
    sync = gymnasium.make_vec(
        ENV_ID, num_envs=3, vectorization_mode="sync", vector_kwargs={"autoreset_mode": "Disabled"}, **kwargs
    )
    assert_same(vec.reset(seed=3), sync.reset(seed=3))
    ones = np.ones((3, 3), dtype=np.int64)
    for _ in range(4):
        result = vec.step(ones)
        assert_same(result, sync.step(ones))
    assert result[3].all()
    with pytest.raises(ValueError, match=r"episodes \[0, 1, 2\] have ended"):
        vec.step(ones)
    mask = np.array([True, False, True])
    # Episode 1 stays ended; its seed is not used, and its info entries are unset.
    assert_same(vec.reset(seed=20, options={"reset_mask": mask}), sync.reset(seed=20, options={"reset_mask": mask}))
    with pytest.raises(ValueError, match=r"episodes \[1\] have ended"):
        vec.step(ones)
    assert_same(vec.reset(options={"reset_mask": ~mask}), sync.reset(options={"reset_mask": ~mask}))
    assert_same(vec.step(ones), sync.step(ones))
    assert vec.np_random_seed == sync.np_random_seed == (20, 4, 22)


def test_vector_env_refusals() -> None:
    from swarm_env.gym_vector import ParkingVectorEnv

    with pytest.raises(ValueError, match="autoreset_mode.*'Sometimes'"):
        ParkingVectorEnv(2, autoreset_mode="Sometimes")
    with pytest.raises(ValueError, match="render_mode"):
        ParkingVectorEnv(2, render_mode="rgb_array")
    with pytest.raises(ValueError, match="num_envs"):
        ParkingVectorEnv(0)
    with pytest.raises(ValueError, match="unknown argument 'foo'"):
        ParkingVectorEnv(2, foo=1)
    vec = ParkingVectorEnv(2)
    with pytest.raises(ValueError, match="action_mask=True"):
        vec.action_masks()
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions\[1, 2\] \(robot_2\)"):
        vec.step(np.array([[0, 0, 0], [0, 0, 5]]))
    with pytest.raises(ValueError, match="reset_mask"):
        vec.reset(options={"reset_mask": [True, False]})
    with pytest.raises(ValueError, match="seed"):
        vec.reset(seed=[1])


# -- action masks for MaskablePPO -------------------------------------------------------------
def test_action_masks_method_is_the_info_masks_flat() -> None:
    env = gymnasium.make(ENV_ID, scenario="thesis", action_mask=True)
    with pytest.raises(ValueError, match="reset"):
        env.unwrapped.action_masks()
    _, info = env.reset(seed=0)
    masks = env.get_wrapper_attr("action_masks")()
    assert masks.dtype == np.bool_ and masks.shape == (6,)
    assert masks.tolist() == info["action_mask"].reshape(-1).astype(bool).tolist()
    for _ in range(5):
        *_, info = env.step(np.ones(3, dtype=np.int64))
        assert env.unwrapped.action_masks().tolist() == info["action_mask"].reshape(-1).astype(bool).tolist()
    with pytest.raises(ValueError, match="action_mask=True"):
        ParkingGymEnv("thesis").action_masks()
    vec = gymnasium.make_vec(ENV_ID, num_envs=2, scenario="thesis", action_mask=True)
    _, infos = vec.reset(seed=0)
    assert vec.action_masks().shape == (2, 6)
    assert vec.action_masks().tolist() == infos["action_mask"].reshape(2, -1).astype(bool).tolist()


def test_maskable_ppo_trains_on_the_registered_env_without_a_wrapper() -> None:
    contrib = pytest.importorskip("sb3_contrib")
    torch = pytest.importorskip("torch")
    from sb3_contrib.common.maskable.utils import get_action_masks, is_masking_supported
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(1)
    # A crowded layout where the masks forbid motions: a policy that ignored them would take some.
    scenario = "random:N=6,obstacles=4,seed=5,arena=1.2,spacing=0.01"
    kwargs = {"scenario": scenario, "action_mask": True, "max_steps": 50}
    vec = make_vec_env(ENV_ID, n_envs=2, seed=0, env_kwargs=kwargs)
    assert is_masking_supported(vec)

    class Check(BaseCallback):
        """Before each step the masks MaskablePPO used must be those of the env's poses; it must pick within them."""

        def __init__(self) -> None:
            super().__init__()
            self.blocked = self.steps = 0

        def _on_step(self) -> bool:
            masks = self.locals["action_masks"].reshape(2, 6, -1)
            actions = self.locals["actions"]
            picked = np.take_along_axis(masks, actions[..., None], axis=-1)
            assert picked.all(), "MaskablePPO took a masked motion"
            self.blocked += int((~masks).sum())
            self.steps += 1
            return True

    check = Check()
    model = contrib.MaskablePPO("MlpPolicy", vec, n_steps=128, batch_size=128, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=256, callback=check)  # crosses episode ends (max_steps = 50)
    assert model.num_timesteps == 256 and check.steps == 128
    assert check.blocked > 0  # the masks did forbid motions, and none was taken
    assert get_action_masks(vec).shape == (2, 6 * 2)
    vec.close()
