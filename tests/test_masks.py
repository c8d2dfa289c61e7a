"""Action masks (SPEC 10): motions drawn from the masks never collide; the env exposes them as PettingZoo expects."""

import numpy as np
import pytest
from pettingzoo.utils.wrappers import TerminateIllegalWrapper

from swarm_env import builtin_scenarios, load_scenario, parking_v0
from swarm_env.batched import BatchedParking
from swarm_env.dynamics import step
from swarm_env.geometry import face_normals, polytope_margin
from swarm_env.masks import ActionMasker

BOUNDED = {"disturbance": "multiplicative", "distribution": "bounded", "magnitude": 0.4}


def _masked_random_episode(scenario, seed, steps):
    env = parking_v0.parallel_env(scenario, action_mask=True, collision="continue", max_steps=steps, **BOUNDED)
    _, infos = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    collided = 0
    while env.agents:
        actions = {a: int(rng.choice(np.flatnonzero(infos[a]["action_mask"]))) for a in env.agents}
        _, _, _, _, infos = env.step(actions)
        collided += any(info["collided"] for info in infos.values())
    return collided


@pytest.mark.slow
@pytest.mark.parametrize("name", [*builtin_scenarios(), "random:N=6,obstacles=4,seed=777,arena=2.5"])
def test_random_motions_drawn_from_the_masks_never_collide(name):
    assert sum(_masked_random_episode(name, seed, 300) for seed in range(4)) == 0


def test_the_mask_is_the_worst_case_rule_by_hand():
    scenario = load_scenario("thesis").with_overrides(**BOUNDED)
    masker = ActionMasker(scenario)
    poses = scenario.starts.copy()[None]
    # robot 0 just below the first obstacle's disc, facing so that its backward arc enters it
    centre, radius = scenario.obstacle_centers[0], scenario.obstacle_radii[0]
    poses[0, 0] = [centre[0], centre[1] - (radius + 0.055 + 0.01), -np.pi / 2]
    mask = masker(poses)[0]
    assert mask.dtype == np.int8 and mask.shape == (3, 2) and (mask[:, 0] == 1).all()
    nxt = step(poses[0, 0], scenario.robot.v[1], scenario.robot.omega[1], 0.1)[:2]
    margin = polytope_margin(nxt, centre, radius + 0.055, face_normals(8))
    assert margin < 0.0068  # the arc would end inside the tightened octagon
    assert mask[0, 1] == 0 and (mask[1:, 1] == 1).all()


def test_a_neighbour_s_whole_reachable_set_is_avoided():
    scenario = load_scenario("thesis").with_overrides(**BOUNDED)
    masker = ActionMasker(scenario)
    poses = scenario.starts.copy()[None]
    poses[0, 1, :2] = poses[0, 0, :2] + [0.125, 0.0]  # 1.5 cm apart (surface to surface), both heading +x
    mask = masker(poses)[0]
    # each robot's arc has to keep 2 R + D_M + D_M' from wherever the other can be
    decided = []
    for i, j in ((0, 1), (1, 0)):
        me = step(poses[0, i], scenario.robot.v[1], scenario.robot.omega[1], 0.1)[:2]
        options = step(np.repeat(poses[0, j][None], 2, 0), scenario.robot.v, scenario.robot.omega, 0.1)[:, :2]
        worst = min(
            polytope_margin(me, o, 0.11, face_normals(8)) - 0.0068 - d
            for o, d in zip(options, [0, 0.0068], strict=True)
        )
        assert (worst >= 0) == bool(mask[i, 1])
        decided.append(bool(mask[i, 1]))
    assert decided == [True, False]  # backward arcs: robot 0 backs away from robot 1, robot 1 into robot 0


def test_env_batched_and_terminate_illegal_wrapper_agree():
    env = parking_v0.parallel_env("crowd", action_mask=True, **BOUNDED)
    _, infos = env.reset(seed=3)
    sim = BatchedParking("crowd", num_envs=1, action_mask=True, **BOUNDED)
    _, binfos = sim.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(30):
        np.testing.assert_array_equal(np.stack([infos[a]["action_mask"] for a in env.agents]), binfos["action_mask"][0])
        motions = [int(rng.choice(np.flatnonzero(infos[a]["action_mask"]))) for a in env.agents]
        _, _, _, _, infos = env.step(dict(zip(env.agents, motions, strict=True)))
        *_, binfos = sim.step(np.array([motions]))
    aec = TerminateIllegalWrapper(parking_v0.raw_env("thesis", action_mask=True), illegal_reward=-1)
    aec.reset(seed=0)
    assert aec.infos[aec.agent_selection]["action_mask"].tolist() == [1, 1]
    aec.step(1)  # legal: no termination
    assert not any(aec.terminations.values())
    with pytest.raises(ValueError, match="action_mask: expected true or false, got 'yes'"):
        parking_v0.parallel_env("thesis", action_mask="yes")


def test_torchrl_pettingzoo_wrapper_reads_the_masks():
    torchrl = pytest.importorskip("torchrl.envs.libs.pettingzoo")
    from torchrl.envs.utils import check_env_specs

    agents = ["robot_0", "robot_1", "robot_2"]
    raw = parking_v0.parallel_env("thesis", action_mask=True, **BOUNDED)
    env = torchrl.PettingZooWrapper(raw, use_mask=True, group_map={"robot": agents}, categorical_actions=True)
    check_env_specs(env)
    rollout = env.rollout(20)
    masks = rollout["robot", "action_mask"]
    assert masks.shape == (20, 3, 2) and not masks.dtype.is_floating_point
    # every mask TorchRL read is the one the env computed for those poses: spinning always allowed
    assert bool(masks[..., 0].all())
    np.testing.assert_array_equal(
        env.reset()["robot", "action_mask"].numpy(), ActionMasker(raw.scenario)(raw.poses[None])[0] == 1
    )


@pytest.mark.parametrize("n", [12, 48])
@pytest.mark.parametrize("disturbance", ["none", "multiplicative", "additive"])
def test_pruning_far_pairs_gives_the_masks_of_every_pair(n, disturbance, monkeypatch):
    """Pairs too far apart to bind are skipped; masks of spread and crowded teams are those of all pairs."""
    over = {} if disturbance == "none" else {"disturbance": disturbance, "distribution": "bounded", "magnitude": 0.05}
    scenario = load_scenario(f"random:N={n},obstacles={n // 6},seed=31337").with_overrides(**over)
    masker = ActionMasker(scenario)
    rng = np.random.default_rng(n)
    spread = scenario.starts + rng.normal(0.0, 0.05, (8, n, 3))
    centre = rng.uniform(-1.0, 1.0, (8, 1, 2))
    radius, angle = 0.15 * np.sqrt(n) * np.sqrt(rng.random((8, n))), rng.uniform(0, 2 * np.pi, (8, n))
    crowded = np.concatenate(
        [centre + np.stack([radius * np.cos(angle), radius * np.sin(angle)], -1), rng.uniform(-3, 3, (8, n, 1))], -1
    )
    poses = np.concatenate([spread, crowded])
    pruned = masker.safe(poses)
    skipped = n * (n - 1) * len(poses) - len(masker._near_pairs(poses[..., :2])[0])
    monkeypatch.setattr(
        masker,
        "_near_pairs",
        lambda start: np.nonzero(
            np.broadcast_to(masker.others[None, :, :, 0, 0], start.shape[:1] + masker.others.shape[:2])
        ),
    )
    np.testing.assert_array_equal(pruned, masker.safe(poses))
    assert skipped > 0  # the spread teams have pairs far apart: the pruning did skip some
    assert (~pruned).any()  # the crowded teams have masked motions: the pairs that bind were kept


@pytest.mark.parametrize(("disturbance", "dt"), [("none", 1.0), ("multiplicative", 0.5), ("additive", 0.1)])
def test_settled_paths_and_refused_motions_skip_the_swept_bound_with_the_same_masks(disturbance, dt, monkeypatch):
    """Paths whose chord clears the reach skip the three-piece bound, refused motions skip the look: same masks."""
    import swarm_env.masks as masks
    from swarm_env.swept import chord_lower_bound

    over = {} if disturbance == "none" else {"disturbance": disturbance, "distribution": "bounded", "magnitude": 0.05}
    scenario = load_scenario("random:N=12,obstacles=4,seed=4242").with_overrides(dt=dt, **over)
    masker = ActionMasker(scenario)
    reach, rng = masker.swept_reach, np.random.default_rng(5)
    # robots within one step's reach of an obstacle's disc, and a crowd as close: both looks along the step run
    k, angle = rng.integers(0, 4, (16, 12)), rng.uniform(0.0, 2.0 * np.pi, (16, 12))
    gap = scenario.obstacle_radii[k] + scenario.robot.radius + rng.uniform(0.0, reach, (16, 12))
    touching = scenario.obstacle_centers[k] + gap[..., None] * np.stack([np.cos(angle), np.sin(angle)], -1)
    grid = np.stack(np.meshgrid(np.arange(4), np.arange(3)), -1).reshape(12, 2)
    crowd = (2.0 * scenario.robot.radius + 0.5 * reach) * grid + rng.uniform(0.0, 0.5 * reach, (16, 12, 2))
    poses = np.concatenate([np.concatenate([touching, crowd]), rng.uniform(-np.pi, np.pi, (32, 12, 1))], -1)
    bounded = []

    def counted(*args):
        low = chord_lower_bound(*args)
        bounded.append(low.size)
        return low

    def everywhere(start, delta, growth, slope, height, reach, look):  # the bound on every path, looked at or not
        low = masks.chord_lower_bound(start, delta, growth, slope, height)
        return np.broadcast_to(low >= reach, np.broadcast_shapes(low.shape, np.shape(look))).copy()

    monkeypatch.setattr(masks, "chord_lower_bound", counted)
    fast = masker(poses)
    settled = sum(bounded)
    monkeypatch.setattr(masks, "_clear_paths", everywhere)
    bounded.clear()
    np.testing.assert_array_equal(fast, masker(poses))
    assert 0 < settled < sum(bounded)  # some paths needed the bound, and fewer than all it was computed on
    assert (fast == 0).any() and (fast == 1).any()
