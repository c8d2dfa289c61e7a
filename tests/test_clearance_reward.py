"""The clearance-shaping reward term: its value by hand, its vectorised form, validation, and the default's bits."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from swarm_env import parking_v0
from swarm_env.batched import BatchedParking
from swarm_env.scenario import load_scenario, scenario_from_dict
from swarm_env.task import Task, TaskSettings

R = 0.055  # thesis robot radius (m)
SPIN = 0  # motion 0 turns in place: the positions, so the clearances, stay as built


def _layout(robots: list[dict], obstacles: list[dict] | None = None):
    """Thesis robots at the given starts and goals, no disturbance, the given obstacles."""
    raw = load_scenario("thesis").to_dict()
    raw.update(robots=robots, obstacles=obstacles or [], controllers={})
    raw.pop("arena")
    return scenario_from_dict(raw, source="<test>")


def _pair(gap: float):
    """Two robots on the x axis, centres ``gap`` apart, goals far from both and from each other."""
    return _layout([{"start": [0.0, 0.0, 0.0], "goal": [2.0, 2.0]}, {"start": [gap, 0.0, 0.0], "goal": [-2.0, 2.0]}])


def _first_rewards(scenario, **kwargs) -> dict[str, float]:
    env = parking_v0.parallel_env(scenario, **kwargs)
    env.reset(seed=0)
    _, rewards, *_ = env.step(dict.fromkeys(env.agents, SPIN))
    return rewards


def test_two_robots_at_a_known_distance_pay_by_hand():
    # Centres 0.15 m apart: clearance 0.15 - 2 * 0.055 = 0.04 m, inside the 0.1 m margin:
    # 0.05 * (1 - 0.04 / 0.1) = 0.03 each, on top of the time penalty 0.01 (no progress: spinning).
    rewards = _first_rewards(_pair(0.15), clearance_weight=0.05, clearance_margin=0.1)
    assert rewards == pytest.approx({"robot_0": -0.04, "robot_1": -0.04}, abs=1e-12)
    # A 0.05 m margin: the 0.04 m clearance costs 0.05 * (1 - 0.8) = 0.01.
    rewards = _first_rewards(_pair(0.15), clearance_weight=0.05, clearance_margin=0.05)
    assert rewards == pytest.approx({"robot_0": -0.02, "robot_1": -0.02}, abs=1e-12)
    # Without the term: the time penalty alone.
    assert _first_rewards(_pair(0.15)) == {"robot_0": -0.01, "robot_1": -0.01}


def test_an_obstacle_counts_and_a_robot_beyond_the_margin_pays_nothing():
    # robot_0: obstacle centre 0.3 m away, radius 0.2: clearance 0.3 - 0.2 - 0.055 = 0.045 m,
    # cost 0.05 * (1 - 0.45) = 0.0275. robot_1: 2 m from both: no cost at all.
    scenario = _layout(
        [{"start": [0.0, 0.0, 0.0], "goal": [1.0, 1.0]}, {"start": [0.0, 2.0, 0.0], "goal": [-1.0, 1.0]}],
        [{"center": [0.3, 0.0], "radius": 0.2}],
    )
    rewards = _first_rewards(scenario, clearance_weight=0.05)
    assert rewards["robot_0"] == pytest.approx(-0.01 - 0.0275, abs=1e-12)
    assert rewards["robot_1"] == -0.01


def test_an_overlap_pays_the_full_weight_besides_the_collision_penalty():
    # robot_0 backs 0.017 m into robot_1, 0.005 m of clearance away; robot_1 spins. After the step
    # their clearance is below 0, clipped at 0: the full weight 0.05 (besides time and collision).
    env = parking_v0.parallel_env(_pair(-0.115), collision="continue", clearance_weight=0.05)
    env.reset(seed=0)
    _, rewards, _, _, infos = env.step({"robot_0": 1, "robot_1": SPIN})
    assert infos["robot_1"]["collided"]
    assert rewards["robot_1"] == pytest.approx(-0.01 - 20.0 - 0.05, abs=1e-12)


@pytest.mark.parametrize("num_envs", [1, 20])  # below and above EPISODES_INNER: both memory layouts
def test_the_batched_cost_is_a_loop_over_robots_and_entities(num_envs):
    scenario = load_scenario("random:N=5,obstacles=3,seed=6")
    margin, weight = 0.4, 0.3
    task = Task(scenario, TaskSettings(clearance_weight=weight, clearance_margin=margin), num_envs)
    rng = np.random.default_rng(1)
    shape = (num_envs, scenario.n_robots)
    poses = np.concatenate([rng.uniform(-1.0, 1.0, (*shape, 2)), rng.uniform(-3.0, 3.0, (*shape, 1))], axis=-1)
    cost = task.clearance_cost(task.measure(poses))
    expected = np.zeros((num_envs, scenario.n_robots))
    for b in range(num_envs):
        for i in range(scenario.n_robots):
            nearest = math.inf
            for j in range(scenario.n_robots):
                if j != i:
                    nearest = min(nearest, math.dist(poses[b, i, :2], poses[b, j, :2]) - 2 * R)
            for centre, radius in zip(scenario.obstacle_centers, scenario.obstacle_radii, strict=True):
                nearest = min(nearest, math.dist(poses[b, i, :2], centre) - radius - R)
            expected[b, i] = weight * max(0.0, 1.0 - max(nearest, 0.0) / margin)
    np.testing.assert_allclose(cost, expected, rtol=0, atol=1e-12)
    # Every branch met: beyond the margin, inside it, and (in the larger batch) in an overlap.
    assert np.any(cost == 0.0) and np.any((cost > 0) & (cost < weight))
    assert num_envs == 1 or np.any(cost == weight)


# Digests of the rewards (and observations) of fixed random rollouts, as computed by the code of
# commit 71dce80, which has no clearance term: the default settings must give them bit for bit.
BATCHED_DIGEST = "92308d676394b0323d827ca873b0b4236139675b44b7051bbe87cfa779bbe1e8"
PETTINGZOO_DIGEST = "cdda9a18e77f60a14c85f3513b4312ebfba05e8bf31327fedd35b7acbd65041c"


def _batched_digest(**kwargs) -> str:
    sim = BatchedParking(
        "crowd", 5, collision="continue", disturbance="multiplicative",
        distribution="bounded", magnitude=0.4, max_steps=120, **kwargs,
    )  # fmt: skip
    rng = np.random.default_rng(5)
    sim.reset(seed=2)
    digest, nearest = hashlib.sha256(), np.inf
    for _ in range(300):
        obs, rewards, *_ = sim.step(rng.integers(0, 2, size=(5, 6)))
        digest.update(rewards.tobytes())
        digest.update(obs.tobytes())
        nearest = min(nearest, float(sim.measurements.clearance.min()))
    assert nearest < 0.1  # the rollout comes within the default margin, where the term would act
    return digest.hexdigest()


def _pettingzoo_digest(**kwargs) -> str:
    env = parking_v0.parallel_env("thesis", max_steps=400, collision="continue", **kwargs)
    rng = np.random.default_rng(8)
    env.reset(seed=3)
    digest = hashlib.sha256()
    while env.agents:
        _, rewards, *_ = env.step({a: int(rng.integers(2)) for a in env.agents})
        digest.update(np.array([rewards[a] for a in sorted(rewards)]).tobytes())
    return digest.hexdigest()


def test_the_default_reward_is_the_stored_sequence_bit_for_bit():
    assert _batched_digest() == BATCHED_DIGEST
    assert _pettingzoo_digest() == PETTINGZOO_DIGEST
    # A zero weight leaves the term out whatever the margin.
    assert _batched_digest(clearance_weight=0.0, clearance_margin=3.0) == BATCHED_DIGEST
    # And the digest does see the term when it is on.
    assert _batched_digest(clearance_weight=0.05) != BATCHED_DIGEST


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("clearance_weight", -0.1),
        ("clearance_weight", float("nan")),
        ("clearance_weight", True),
        ("clearance_weight", "0.05"),
        ("clearance_margin", 0.0),
        ("clearance_margin", -0.2),
        ("clearance_margin", float("inf")),
    ],
)
def test_a_bad_value_is_named_with_its_value(field, value):
    pattern = f"{field}.*{value!r}" if not isinstance(value, str) else field
    with pytest.raises(ValueError, match=pattern):
        TaskSettings(**{field: value})
    with pytest.raises(ValueError, match=field):
        parking_v0.parallel_env("thesis", **{field: value})


def test_swarm_train_flags_set_the_term_and_default_to_the_envs():
    from train.ppo import TrainSettings, build_parser

    own = TaskSettings()
    defaults = TrainSettings(out="x").task_overrides()
    assert (defaults["clearance_weight"], defaults["clearance_margin"]) == (own.clearance_weight, own.clearance_margin)
    args = build_parser().parse_args(["--out", "x", "--clearance-weight", "0.05", "--clearance-margin", "0.2"])
    task = TrainSettings(**vars(args)).task_overrides()
    assert (task["clearance_weight"], task["clearance_margin"]) == (0.05, 0.2)
    with pytest.raises(ValueError, match="clearance_margin"):
        TrainSettings(out="x", clearance_margin=0.0)


def test_the_training_env_pays_the_term_and_saves_it():
    pytest.importorskip("stable_baselines3")
    from train.ppo import TrainSettings, make_env

    # A 2 m margin reaches every thesis start; the training copies start at thesis (no curriculum).
    args = TrainSettings(out="x", n_envs=2, clearance_weight=0.5, clearance_margin=2.0)
    adapter, _ = make_env(args, load_scenario("thesis"))
    adapter.reset()
    adapter.step_async(np.full(adapter.num_envs, SPIN))
    _, rewards, _, _ = adapter.step_wait()
    plain = BatchedParking("thesis", 2)
    plain.reset(seed=0)
    _, base, *_ = plain.step(np.full((2, 3), SPIN))
    sim = adapter.sims[0]
    cost = sim.task.clearance_cost(sim.measurements)
    assert np.all(cost > 0)
    np.testing.assert_array_equal(rewards, (base - cost).reshape(-1).astype(np.float32))  # SB3's float32
    # robot_0 starts at (-1.6, -1.6), 1.2 m from robot_2 at (-1.6, -0.4): clearance 1.2 - 0.11 = 1.09 m,
    # its nearest; cost 0.5 * (1 - 1.09 / 2) = 0.2275, plus the time penalty.
    assert rewards[0] == pytest.approx(-0.2375, abs=1e-7)
    saved = adapter.task_settings_dict()
    assert (saved["clearance_weight"], saved["clearance_margin"]) == (0.5, 2.0)
