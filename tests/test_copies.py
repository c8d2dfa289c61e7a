"""Copies of every env (copy.deepcopy, pickle) step like the original, bit for bit, and their robots move.

Each env is copied never reset, just after a reset and mid-episode; the original and the copy
then take the same actions across episode ends (so the copied generators and noise blocks
are exercised, and the next episodes continue them), and every output must be equal byte for
byte. The robots of the copy must also have moved: a copy whose pose views came apart from
its pose buffer would step with frozen robots and still match a frozen original's shape.
"""

from __future__ import annotations

import copy
import pickle
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from swarm_env import parking_v0
from swarm_env.batched import BatchedParking
from swarm_env.gym_env import ParkingGymEnv

#: Noise (every draw from a copied generator) and masks (the masker's scratch copied too).
KWARGS = {
    "disturbance": "multiplicative",
    "distribution": "gaussian",
    "magnitude": 0.3,
    "action_mask": True,
    "max_steps": 12,
}
STEPS = 30  # past two episode ends at max_steps = 12
COPIES: dict[str, Callable[[Any], Any]] = {
    "deepcopy": copy.deepcopy,
    "pickle": lambda env: pickle.loads(pickle.dumps(env)),
}
#: When the copy is taken: before any reset, right after one, or some steps into an episode.
WHEN = ("never_reset", "after_reset", "mid_episode")


def assert_same(a: Any, b: Any, where: str = "") -> None:
    """``a`` and ``b`` equal bit for bit: the same types, keys, dtypes, shapes and bytes."""
    assert type(a) is type(b), f"{where}: {type(a).__name__} != {type(b).__name__}"
    if isinstance(a, dict):
        assert list(a) == list(b), f"{where}: keys {list(a)} != {list(b)}"
        for key in a:
            assert_same(a[key], b[key], f"{where}[{key!r}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray) and a.dtype == object:  # Gymnasium's final_obs: arrays or None
        assert a.shape == b.shape, where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray):
        assert (a.dtype, a.shape) == (b.dtype, b.shape), f"{where}: {a.dtype}{a.shape} != {b.dtype}{b.shape}"
        assert a.tobytes() == b.tobytes(), f"{where}: values differ"
    else:
        assert a == b or (a != a and b != b), f"{where}: {a!r} != {b!r}"


def copies_of(make: Callable[[], Any], reset: Callable[[Any], Any], step: Callable[[Any, int], Any]):
    """``(original, copy)`` pairs for each copy function and moment, the original advanced as far as its copy."""
    for how, duplicate in COPIES.items():
        for when in WHEN:
            env = make()
            if when != "never_reset":
                reset(env)
            if when == "mid_episode":
                for t in range(5):
                    step(env, t)
            yield f"{how}/{when}", env, duplicate(env)


# -- the PettingZoo ParallelEnv --------------------------------------------------------------
def _parallel_step(env, t: int, rng: np.random.Generator | None = None) -> tuple:
    if not env.agents:
        return env.reset(), env.state()
    motions = (rng.integers(0, 2, len(env.agents)) if rng is not None else np.full(len(env.agents), t % 2)).tolist()
    return env.step(dict(zip(env.agents, motions, strict=True))), env.state()


def _run_parallel(env, never_reset: bool) -> tuple[list, np.ndarray]:
    rng = np.random.default_rng(4)
    record = [(env.reset(), env.state())] if never_reset else []
    record += [_parallel_step(env, t, rng) for t in range(STEPS)]
    return record, env.poses


@pytest.mark.parametrize("seeded", [True, False], ids=["seeded", "unseeded"])
def test_parallel_env_copies_step_like_the_original(seeded: bool) -> None:
    start = parking_v0.parallel_env("thesis").scenario.starts

    def reset(env):
        return env.reset(seed=3 if seeded else None)

    for label, env, twin in copies_of(lambda: parking_v0.parallel_env("thesis", **KWARGS), reset, _parallel_step):
        never_reset = label.endswith("never_reset")
        record, poses = _run_parallel(env, never_reset)
        twin_record, twin_poses = _run_parallel(twin, never_reset)
        assert_same(record, twin_record, label)
        assert_same(poses, twin_poses, label)
        assert np.abs(twin_poses[:, :2] - start[:, :2]).max() > 0.01, f"{label}: the copy's robots did not move"


def test_aec_env_copies_step_like_the_original() -> None:
    def play(env, n_turns: int) -> list:
        rng, record = np.random.default_rng(5), []
        for agent in env.agent_iter(n_turns):
            obs, reward, terminated, truncated, info = env.last()
            record.append((agent, obs, reward, terminated, truncated, info, env.state()))
            done = terminated or truncated
            env.step(None if done else int(rng.integers(0, 2)))
            if not env.agents:
                env.reset()
        return record

    for label, env, twin in copies_of(
        lambda: parking_v0.env("thesis", **KWARGS), lambda e: e.reset(seed=8), lambda e, t: play(e, 2)
    ):
        if label.endswith("never_reset"):
            env.reset(seed=8)
            twin.reset(seed=8)
        assert_same(play(env, 3 * STEPS), play(twin, 3 * STEPS), label)
        poses, start = twin.unwrapped.poses, env.unwrapped.scenario.starts
        assert np.abs(poses[:, :2] - start[:, :2]).max() > 0.01, f"{label}: the copy's robots did not move"


def test_a_copy_of_a_rendering_env_draws_its_own_frames() -> None:
    def rendering_env(n_steps: int):
        env = parking_v0.parallel_env("thesis", render_mode="rgb_array")
        env.reset(seed=0)
        for _ in range(n_steps):
            env.step(dict.fromkeys(env.agents, 1))
        return env

    env = rendering_env(1)
    env.render()  # the original holds a figure, which the copy does not take
    twin = pickle.loads(pickle.dumps(env))
    # The frames of a figure depend on the frames it drew before (matplotlib's tight layout),
    # so the copy's frames are compared with those of a fresh figure over the same poses.
    reference = rendering_env(1)
    first = twin.render()
    assert first.tobytes() == reference.render().tobytes()
    twin.step(dict.fromkeys(twin.agents, 1))
    reference.step(dict.fromkeys(reference.agents, 1))
    second = twin.render()
    assert second.tobytes() == reference.render().tobytes() != first.tobytes()
    assert env.render().shape == first.shape
    for e in (env, twin, reference):
        e.close()


# -- the Gymnasium env -----------------------------------------------------------------------
@pytest.mark.parametrize("maker", ["class", "gymnasium.make"])
def test_gymnasium_env_copies_step_like_the_original(maker: str) -> None:
    import gymnasium

    def make():
        if maker == "class":
            return ParkingGymEnv("thesis", **KWARGS)
        return gymnasium.make("swarm_env/Parking-v0", scenario="thesis", **KWARGS)

    def step(env, t: int, rng: np.random.Generator | None = None) -> tuple:
        action = rng.integers(0, 2, 3) if rng is not None else np.full(3, t % 2)
        result = env.step(action)
        return result + (env.unwrapped.state(), env.reset() if result[2] or result[3] else None)

    def run(env, never_reset: bool) -> list:
        rng = np.random.default_rng(6)
        record = [env.reset(seed=2)] if never_reset else []
        return record + [step(env, t, rng) for t in range(STEPS)]

    for label, env, twin in copies_of(make, lambda e: e.reset(seed=2), step):
        never_reset = label.endswith("never_reset")
        assert_same(run(env, never_reset), run(twin, never_reset), label)
        assert twin.unwrapped.np_random is twin.unwrapped.parallel.np_random  # still the disturbance generator
        start = twin.unwrapped.scenario.starts
        assert np.abs(twin.unwrapped.poses[:, :2] - start[:, :2]).max() > 0.01, f"{label}: robots did not move"


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_gymnasium_vector_env_copies_step_like_the_original(mode: str) -> None:
    from swarm_env.gym_vector import ParkingVectorEnv

    def step(env, t: int, rng: np.random.Generator | None = None) -> tuple:
        actions = rng.integers(0, 2, (4, 3)) if rng is not None else np.full((4, 3), t % 2)
        return env.step(actions) + (env.action_masks(),)

    def run(env, never_reset: bool) -> list:
        rng = np.random.default_rng(8)
        record = [env.reset(seed=2)] if never_reset else []
        return record + [step(env, t, rng) for t in range(STEPS)]

    for label, env, twin in copies_of(
        lambda: ParkingVectorEnv(4, autoreset_mode=mode, **KWARGS), lambda e: e.reset(seed=5), step
    ):
        never_reset = label.endswith("never_reset")
        assert_same(run(env, never_reset), run(twin, never_reset), label)
        start = twin.scenario.starts
        assert np.abs(twin.sim.poses[..., :2] - start[:, :2]).max() > 0.01, f"{label}: robots did not move"


# -- the batched simulator -------------------------------------------------------------------
@pytest.mark.parametrize("num_envs", [1, 3, 20])  # 20: past EPISODES_INNER, the other memory order
def test_batched_simulator_copies_step_like_the_original(num_envs: int) -> None:
    def step(sim, t: int, rng: np.random.Generator | None = None) -> tuple:
        actions = rng.integers(0, 2, (num_envs, 3)) if rng is not None else np.full((num_envs, 3), t % 2)
        return sim.step(actions), sim.poses.copy(), sim.task.state(sim.poses), sim.episode_steps.copy()

    def run(sim, never_reset: bool) -> list:
        rng = np.random.default_rng(7)
        record = [sim.reset(seed=[5 + 2 * b for b in range(num_envs)])] if never_reset else []
        return record + [step(sim, t, rng) for t in range(STEPS)]

    def make():
        return BatchedParking("thesis", num_envs, **KWARGS)

    for label, sim, twin in copies_of(make, lambda s: s.reset(11), step):
        never_reset = label.endswith("never_reset")
        record, twin_record = run(sim, never_reset), run(twin, never_reset)
        assert_same(record, twin_record, label)
        assert sum(r[0][3].sum() for r in twin_record[-STEPS:]) >= num_envs  # episodes ended and restarted
        moved = [np.abs(r[1] - twin_record[-1 - i][1]).max() for i, r in enumerate(twin_record[-3:])]
        assert max(moved) > 0.01, f"{label}: the copy's robots did not move"
        # The copy's pose views are its own: stepping the original leaves the copy's poses alone.
        before = twin.poses.copy()
        step(sim, 0)
        assert twin.poses.tobytes() == before.tobytes()


# -- the native TorchRL env ------------------------------------------------------------------
def test_torchrl_env_copies_step_like_the_original() -> None:
    torch = pytest.importorskip("torch")
    pytest.importorskip("torchrl")
    from swarm_env.torchrl import GROUP, BatchedParkingEnv

    torch.set_num_threads(1)

    def leaves(td) -> dict[str, np.ndarray]:
        return {str(k): v.numpy().copy() for k, v in td.items(include_nested=True, leaves_only=True)}

    def run(env, td, n_steps: int) -> tuple[list, Any]:
        rng, record = np.random.default_rng(9), []
        for _ in range(n_steps):
            td.set((GROUP, "action"), torch.from_numpy(rng.integers(0, 2, (env.batch_size[0], env.n_robots))))
            out, td = env.step_and_maybe_reset(td)
            record.append((leaves(out), leaves(td)))
        return record, td

    for how, duplicate in COPIES.items():
        for when in WHEN:
            label = f"{how}/{when}"
            env = BatchedParkingEnv("thesis", num_envs=3, seed=4, **KWARGS)
            if when == "never_reset":
                twin = duplicate(env)
                td, twin_td = env.reset(), twin.reset()
            else:
                td = env.reset()
                if when == "mid_episode":
                    _, td = run(env, td, 5)
                twin, twin_td = duplicate(env), td.clone()
            record, _ = run(env, td, STEPS)
            twin_record, twin_td = run(twin, twin_td, STEPS)
            assert_same(record, twin_record, label)
            start = twin.scenario.starts
            assert np.abs(twin.sim.poses[..., :2] - start[:, :2]).max() > 0.01, f"{label}: robots did not move"


# -- SuperSuit and Stable-Baselines3 ---------------------------------------------------------
def test_ppo_through_supersuit_learns_on_moving_robots() -> None:
    """SuperSuit's vector envs pickle the env (cloudpickle) once per copy; SB3's PPO then steps the copies.

    No ``PPO(seed=...)``: SuperSuit's SB3 wrapper does not take SB3's seeding call.
    """
    ss = pytest.importorskip("supersuit")
    sb3 = pytest.importorskip("stable_baselines3")
    torch = pytest.importorskip("torch")
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)
    torch.manual_seed(0)  # the policy's sampling, seeded without PPO(seed=...)

    class Record(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.rewards: list[np.ndarray] = []
            self.positions: list[np.ndarray] = []

        def _on_step(self) -> bool:
            self.rewards.append(np.array(self.locals["rewards"]))
            self.positions.append(np.array([info["pose"][:2] for info in self.locals["infos"]]))
            return True

    vec = ss.pettingzoo_env_to_vec_env_v1(parking_v0.parallel_env("thesis", max_steps=40))
    vec = ss.concat_vec_envs_v1(vec, 2, num_cpus=0, base_class="stable_baselines3")
    assert vec.num_envs == 6  # 2 copies of 3 robots
    record = Record()
    model = sb3.PPO("MlpPolicy", vec, n_steps=64, batch_size=64, n_epochs=1, device="cpu")
    model.learn(total_timesteps=128, callback=record)  # crosses episode ends (max_steps = 40)
    vec.close()
    rewards, positions = np.array(record.rewards), np.array(record.positions)  # (steps, 6), (steps, 6, 2)
    assert len(rewards) >= 64
    # Frozen robots would earn exactly -time_penalty (-0.01) at every step and never move.
    assert np.unique(rewards).size > 10 and rewards.min() < -0.5
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=-1)  # includes resets to the starts
    # About half the sampled motions are spins (no displacement); frozen robots never move.
    assert (steps > 1e-3).mean() > 0.25, "the robots behind SuperSuit did not move"
