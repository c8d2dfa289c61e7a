"""The native TorchRL env: TorchRL's spec check, bit-identity with the simulator and the ParallelEnv, auto-reset."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from torchrl.envs.utils import check_env_specs  # noqa: E402

from swarm_env.batched import BatchedParking  # noqa: E402
from swarm_env.parking_v0 import parallel_env  # noqa: E402
from swarm_env.torchrl import BatchedParkingEnv  # noqa: E402

NOISY = {"disturbance": "multiplicative", "distribution": "gaussian", "magnitude": 0.4}


@pytest.mark.parametrize(("scenario", "overrides"), [("thesis", {}), ("three_motions", NOISY), ("crowd", {})])
def test_check_env_specs(scenario, overrides):
    env = BatchedParkingEnv(scenario, num_envs=4, seed=0, **overrides)
    check_env_specs(env, seed=1)
    n = env.n_robots
    assert env.batch_size == torch.Size([4])
    assert env.full_observation_spec["state"].shape == (4, 6 * n)
    assert env.full_action_spec["robot", "action"].space.n == env.scenario.robot.n_motions
    assert set(env.done_keys) == {"done", "terminated", "truncated"}


def _play(env, actions):
    """Steps of ``env`` under fixed actions, with TorchRL's step_and_maybe_reset; ``(step tds, reset obs)``."""
    td = env.reset()
    steps, after = [], []
    for a in actions:
        td["robot", "action"] = torch.from_numpy(a)
        step, td = env.step_and_maybe_reset(td)
        steps.append(step)
        after.append(td["robot", "observation"].clone())
    return steps, after


def test_trajectories_are_the_numpy_simulators_bits():
    overrides = dict(NOISY, max_steps=9)  # several episode ends, restarted within the run
    env = BatchedParkingEnv("thesis", num_envs=5, seed=11, **overrides)
    sim = BatchedParking("thesis", num_envs=5, **overrides)
    actions = np.random.default_rng(0).integers(0, 2, size=(25, 5, 3))
    steps, after = _play(env, actions)
    obs, _ = sim.reset(seed=11)
    ends = 0
    for a, step, first in zip(actions, steps, after, strict=True):
        obs, rewards, terminated, truncated, info = sim.step(a)
        done = terminated | truncated
        ends += int(done.sum())
        final = np.where(done[:, None, None], info.get("final_obs", obs), obs)
        assert step["next", "robot", "observation"].numpy().tobytes() == final.tobytes()
        assert first.numpy().tobytes() == obs.tobytes()  # after the reset: the new episodes' first observation
        assert step["next", "robot", "reward"].numpy().tobytes() == rewards.astype(np.float32)[..., None].tobytes()
        np.testing.assert_array_equal(step["next", "terminated"].numpy()[:, 0], terminated)
        np.testing.assert_array_equal(step["next", "truncated"].numpy()[:, 0], truncated)
        np.testing.assert_array_equal(step["next", "done"].numpy()[:, 0], done)
        assert step["next", "state"].numpy().tobytes() == sim.task.state(info["pose"]).tobytes()
    assert ends == 10  # two truncations (steps 9 and 18) in each of the 5 episodes slots


def test_each_slot_is_the_parallel_env_with_seed_plus_slot():
    env = BatchedParkingEnv("thesis", num_envs=3, seed=20, **NOISY)
    actions = np.random.default_rng(1).integers(0, 2, size=(15, 3, 3))
    steps, _ = _play(env, actions)
    for b in range(3):
        par = parallel_env("thesis", **NOISY)
        par.reset(seed=20 + b)
        for a, step in zip(actions, steps, strict=True):
            p_obs, p_rew, *_ = par.step({f"robot_{i}": int(m) for i, m in enumerate(a[b])})
            expected = np.stack([p_obs[agent] for agent in par.possible_agents])
            assert step["next", "robot", "observation"][b].numpy().tobytes() == expected.tobytes()
            np.testing.assert_array_equal(
                step["next", "robot", "reward"][b, :, 0].numpy(), np.float32([p_rew[x] for x in par.possible_agents])
            )
            assert step["next", "state"][b].numpy().tobytes() == par.state().tobytes()


def test_auto_reset_hands_out_the_first_observation():
    env = BatchedParkingEnv("thesis", num_envs=2, seed=0, max_steps=4)
    start = env.reset()["robot", "observation"].clone()
    spin = np.zeros((4, 2, 3), dtype=np.int64)  # spinning never parks: truncated after 4 steps
    steps, after = _play(env, spin)
    flags = [(bool(s["next", "truncated"].all()), bool(s["next", "terminated"].any())) for s in steps]
    assert flags == [(False, False)] * 3 + [(True, False)]
    assert not torch.equal(steps[-1]["next", "robot", "observation"], start)  # the last observation, headings turned
    assert torch.equal(after[-1], start)  # then the first one of the new episodes
    rollout = env.rollout(10, break_when_any_done=False)
    assert int(rollout["next", "done"].sum()) == 2 * 2  # steps 4 and 8 of both slots (the rollout resets first)


def test_seeds_decide_the_disturbance():
    actions = np.ones((6, 2, 3), dtype=np.int64)  # backward arcs: the multiplicative noise displaces them
    runs = [_play(BatchedParkingEnv("thesis", num_envs=2, seed=s, **NOISY), actions)[0][-1] for s in (3, 3, 4)]
    obs = [r["next", "robot", "observation"] for r in runs]
    assert torch.equal(obs[0], obs[1])
    assert not torch.equal(obs[0], obs[2])
    assert not torch.equal(obs[0][0], obs[0][1])  # slots are seeded s and s + 1


def test_refusals():
    env = BatchedParkingEnv("thesis", num_envs=3, seed=0)
    td = env.reset()
    td.set("_reset", torch.tensor([[True], [False], [False]]))
    with pytest.raises(ValueError, match=r"episodes \[0\] are running"):
        env.reset(td.select("_reset"))
    with pytest.raises(ValueError, match="seed"):
        env.set_seed(-1)
    with pytest.raises(ValueError, match="num_envs"):
        BatchedParkingEnv("thesis", num_envs=0)
    with pytest.raises(ValueError, match="unknown argument"):
        BatchedParkingEnv("thesis", num_envs=2, colour="red")


def test_staggered_ends_keep_each_steps_record(make_scenario):
    # Two robots 0.02 m apart beyond contact, robot_1 ahead of robot_0: its backward arc closes the gap
    # only in the slot that plays it, so the slots end at different steps (a partial reset).
    scenario = make_scenario([[0.0, 0.0, 0.0], [0.13, 0.0, 0.0]], [[1.0, 1.0], [-1.0, -1.0]])
    env = BatchedParkingEnv(scenario, num_envs=2, seed=0, max_steps=50)
    sim = BatchedParking(scenario, num_envs=2, max_steps=50)
    actions = np.zeros((6, 2, 2), dtype=np.int64)
    actions[:, 0, 1] = 1  # slot 0: robot_1 drives its arc until it hits robot_0; slot 1 spins
    steps, after = _play(env, actions)
    sim.reset(seed=0)
    ended = []
    for a, step, first in zip(actions, steps, after, strict=True):
        obs, _, terminated, truncated, info = sim.step(a)
        done = terminated | truncated
        ended.append(done.tolist())
        final = np.where(done[:, None, None], info.get("final_obs", obs), obs)
        assert step["next", "robot", "observation"].numpy().tobytes() == final.tobytes()
        assert first.numpy().tobytes() == obs.tobytes()
    assert [True, False] in ended and [True, True] not in ended and [False, True] not in ended


def test_action_masks_are_the_parallel_envs(make_scenario):
    # robot_1 0.02 m ahead of robot_0: its backward arc is masked until the gap allows it.
    scenario = make_scenario([[0.0, 0.0, 0.0], [0.13, 0.0, 0.0]], [[1.0, 1.0], [-1.0, -1.0]])
    env = BatchedParkingEnv(scenario, num_envs=2, seed=0, max_steps=5, action_mask=True)
    check_env_specs(env, seed=0)
    spec = env.full_observation_spec["robot", "action_mask"]
    assert spec.shape == (2, 2, 2) and spec.dtype == torch.bool
    actions = np.zeros((12, 2, 2), dtype=np.int64)
    actions[:, 0, 1] = 1  # slot 0 drives robot_1 into robot_0 (a collision), slot 1 spins until truncated
    td = env.reset()
    pars = [parallel_env(scenario, max_steps=5, action_mask=True) for _ in range(2)]
    infos = [par.reset(seed=b)[1] for b, par in enumerate(pars)]
    masks = lambda info: np.stack([info[f"robot_{i}"]["action_mask"] for i in range(2)]).astype(bool)  # noqa: E731
    np.testing.assert_array_equal(td["robot", "action_mask"].numpy(), np.stack([masks(i) for i in infos]))
    seen = []
    for a in actions:
        td["robot", "action"] = torch.from_numpy(a)
        step, td = env.step_and_maybe_reset(td)
        for b, par in enumerate(pars):
            _, _, term, trunc, info = par.step({f"robot_{i}": int(m) for i, m in enumerate(a[b])})
            np.testing.assert_array_equal(step["next", "robot", "action_mask"][b].numpy(), masks(info))
            seen.append(masks(info))
            if term["robot_0"] or trunc["robot_0"]:
                info = par.reset()[1]
            np.testing.assert_array_equal(td["robot", "action_mask"][b].numpy(), masks(info))
    assert not np.stack(seen).all()  # some motion was masked
