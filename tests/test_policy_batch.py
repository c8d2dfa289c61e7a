"""The learned controller's team step: the motions of the library's own path, on a fixed set of team states."""

import numpy as np
import pytest

from swarm_env import parking_v0
from swarm_env.scenario import load_scenario

pytest.importorskip("sb3_contrib")

MODEL = "results/dagger/seed0/model.zip"
#: A team of 24 the policy never trained on (its curriculum: N = 3, seeds in [10^6, 10^9)).
LAYOUT = "random:N=24,obstacles=4,seed=2000000000"


@pytest.fixture(scope="module")
def states():
    """40 team states: the policy's own rollout (every 5th of 150 steps), then 10 with headings scrambled."""
    from train.policy import MaskablePPOController

    scenario = load_scenario(LAYOUT)
    controller = MaskablePPOController(scenario, model=MODEL)
    env = parking_v0.parallel_env(scenario, collision="continue")
    env.reset(seed=0)
    found = []
    for step in range(150):
        if step % 5 == 0:
            found.append(env.poses.copy())
        env.step(controller.act(env.poses))
    rng = np.random.default_rng(0)
    for poses in found[:10]:
        scrambled = poses.copy()
        scrambled[:, 2] = rng.uniform(-np.pi, np.pi, len(poses))
        found.append(scrambled)
    return scenario, found


def _library(controller, poses, deterministic, generator_seed=None):
    """sb3-contrib's ``MaskablePPO.predict`` path on the same observation and masks: the motions and probabilities."""
    import torch

    obs, masks = controller.observations(poses), controller.action_masks(poses)
    if generator_seed is not None:
        torch.manual_seed(generator_seed)
    with torch.no_grad():
        motions, _ = controller.model.predict(obs, action_masks=masks, deterministic=deterministic)
        tensor, _ = controller.model.policy.obs_to_tensor(obs)
        probs = controller.model.policy.get_distribution(tensor, action_masks=masks).distribution.probs
    return np.asarray(motions), probs.numpy().astype(np.float64)


def test_the_team_step_gives_the_librarys_motions_and_probabilities(states, distribution_checks):
    from torch.distributions import Distribution

    from train.policy import MaskablePPOController

    scenario, team_states = states
    controller = MaskablePPOController(scenario, model=MODEL)
    moved = set()
    for poses in team_states:
        motions, probs = _library(controller, poses, deterministic=True)
        plan = controller.plan(poses)
        assert plan.motions.shape == (24, 1) and plan.status == "feasible"
        np.testing.assert_array_equal(plan.motions[:, 0], motions)
        np.testing.assert_array_equal(controller.probabilities(poses), probs)
        assert Distribution._validate_args is distribution_checks  # the caller's setting, restored after the step
        moved.update(motions.tolist())
    assert moved == {0, 1}  # the states exercise both of the robot's motions (spin, drive), not one repeated


def test_a_sampling_team_step_draws_what_the_library_draws_from_the_same_generator(states, distribution_checks):
    import torch

    from train.policy import MaskablePPOController

    scenario, team_states = states
    controller = MaskablePPOController(scenario, model=MODEL, deterministic=False)
    for k, poses in enumerate(team_states[:10]):
        motions, _ = _library(controller, poses, deterministic=False, generator_seed=k)
        torch.manual_seed(k)
        np.testing.assert_array_equal(controller.plan(poses).motions[:, 0], motions)


def test_a_sampling_step_from_overflowing_logits_names_the_policy_not_torchs_sampler(distribution_checks):
    import torch

    from train.policy import MaskablePPOController

    controller = MaskablePPOController(load_scenario("thesis"), model=MODEL, deterministic=False)
    with torch.no_grad():  # finite weights whose products overflow: logits inf - inf = nan
        controller.model.policy.action_net.weight.fill_(3e38)
    with pytest.raises(ValueError, match=r"action logits of robots \[0, 1, 2\] are not finite \(nan\)"):
        controller.plan(controller.scenario.starts)


def _predict(controller, obs, masks):
    """``MaskablePPO.predict(deterministic=True)``: the library's motions."""
    motions, _ = controller.model.predict(obs, action_masks=masks, deterministic=True)
    return np.asarray(motions)


def test_the_numpy_actor_decides_most_team_steps_and_only_with_the_librarys_motions(states):
    """On the team states, their observations scaled at random and random masks: numpy's motions or none."""
    from train.policy import MaskablePPOController

    scenario, team_states = states
    controller = MaskablePPOController(scenario, model=MODEL)
    actor, rng = controller.numpy_actor, np.random.default_rng(1)
    assert actor is not None
    decided = 0
    for k in range(120):
        poses = team_states[k % len(team_states)]
        obs, masks = controller.observations(poses), controller.action_masks(poses)
        if k >= len(team_states):  # beyond the rollout: other scales of every entry, masks dropping either motion
            obs = (obs * rng.uniform(0.3, 3.0, obs.shape)).astype(np.float32)
            masks = rng.random(masks.shape) < 0.7
            masks[~masks.any(axis=1), rng.integers(0, 2)] = True
        expected = _predict(controller, obs, masks)
        fast = actor.mode(obs, masks)
        if fast is not None:
            np.testing.assert_array_equal(fast, expected)
            decided += 1
        np.testing.assert_array_equal(controller._mode(obs, masks)[0], expected)
    assert decided >= 110  # the proven margin decides nearly every step (the rest: torch, same motions)


def _near_tie(controller, obs):
    """A row of ``obs`` moved along a line to where its two logits differ by under 1e-6 (bisection)."""
    import torch

    def gap(row):
        with torch.no_grad():
            logits = controller.actor(torch.as_tensor(row[None])).numpy()[0].astype(np.float64)
        return logits[1] - logits[0]

    rows = obs.astype(np.float64)
    lo, hi = next((a, b) for a in rows for b in rows if gap(a.astype(np.float32)) * gap(b.astype(np.float32)) < 0)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if gap(mid.astype(np.float32)) * gap(lo.astype(np.float32)) > 0:
            lo = mid
        else:
            hi = mid
    row = min((lo.astype(np.float32), hi.astype(np.float32)), key=lambda r: abs(gap(r)))
    assert abs(gap(row)) < 1e-6
    return row


def test_near_ties_go_to_torch_and_come_out_as_the_librarys(states):
    """A robot whose two logits tie to 1e-6: numpy does not decide the batch, the step still gives the library's."""
    from train.actor_mode import masked_argmax
    from train.policy import MaskablePPOController

    scenario, team_states = states
    controller = MaskablePPOController(scenario, model=MODEL)
    obs = controller.observations(team_states[3])
    tied = obs.copy()
    tied[7] = _near_tie(controller, obs)
    masks = np.ones((len(tied), 2), dtype=bool)
    assert controller.numpy_actor.mode(tied, masks) is None
    np.testing.assert_array_equal(controller._mode(tied, masks)[0], _predict(controller, tied, masks))
    masks[7, 0] = False  # one motion left to the tied robot: nothing to compare, numpy decides
    assert controller.numpy_actor.mode(tied, masks) is not None
    np.testing.assert_array_equal(controller._mode(tied, masks)[0], _predict(controller, tied, masks))
    assert masked_argmax(np.array([[0.25, 0.25]], dtype=np.float32), None) is None  # an exact tie: the chain decides


def test_the_numpy_argmax_of_torch_logits_is_the_masked_categoricals_mode():
    """Random float32 logits (wide, tiny and tied gaps) and masks against sb3-contrib's own distribution."""
    import torch
    from sb3_contrib.common.maskable.distributions import MaskableCategoricalDistribution

    from train.actor_mode import library_mode, masked_argmax

    rng = np.random.default_rng(2)
    decided = 0
    for k in range(300):
        logits = (rng.normal(0.0, 10.0 ** rng.uniform(-3, 2), (24, 3))).astype(np.float32)
        if k % 3 == 0:  # ties, and gaps of one float32 spacing
            logits[:, 1] = np.nextafter(logits[:, 0], np.float32(np.inf)) if k % 2 else logits[:, 0]
        masks = rng.random((24, 3)) < 0.7
        masks[~masks.any(axis=1), 2] = True
        distribution = MaskableCategoricalDistribution(3).proba_distribution(torch.as_tensor(logits))
        distribution.apply_masking(masks)
        expected = distribution.mode().numpy()
        fast = masked_argmax(logits, masks)
        if fast is not None:
            np.testing.assert_array_equal(fast, expected)
            decided += 1
        np.testing.assert_array_equal(library_mode(torch.as_tensor(logits), masks), expected)
    assert 100 <= decided < 300  # decided where the gaps are wide; the ties left to the chain


def test_weights_changed_in_place_are_followed(states):
    """The numpy copy is rebuilt when a weight tensor changes (an optimiser step, load_state_dict)."""
    import torch

    from train.policy import MaskablePPOController

    scenario, team_states = states
    controller = MaskablePPOController(scenario, model=MODEL)
    poses = team_states[0]
    obs, masks = controller.observations(poses), np.ones((24, 2), dtype=bool)
    before = controller.plan(poses).motions[:, 0]
    with torch.no_grad():
        controller.model.policy.action_net.bias.add_(torch.tensor([0.0, 100.0]))  # every robot now drives
    assert not controller.numpy_actor.current()
    np.testing.assert_array_equal(controller._mode(obs, masks)[0], _predict(controller, obs, masks))
    assert (controller._mode(obs, masks)[0] == 1).all() and (before == 0).any() and controller.numpy_actor.current()


def test_only_the_architectures_the_bound_covers_get_a_numpy_copy():
    """Tanh MLPs over a flat or GoalFeatures input do; a ReLU net or float64 weights stay with torch."""
    import torch
    from gymnasium import spaces
    from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy

    from train.numpy_actor import NumpyActor
    from train.policy import GoalFeatures

    box, motions = spaces.Box(-np.inf, np.inf, (29,), np.float32), spaces.Discrete(2)

    def policy(**kwargs):
        return MaskableActorCriticPolicy(box, motions, lambda _: 1e-3, **{"net_arch": [16, 16], **kwargs})

    assert NumpyActor.of(policy()) is not None
    assert NumpyActor.of(policy(features_extractor_class=GoalFeatures), GoalFeatures) is not None
    assert NumpyActor.of(policy(features_extractor_class=GoalFeatures)) is None  # the class not named: not covered
    assert NumpyActor.of(policy(activation_fn=torch.nn.ReLU)) is None
    assert NumpyActor.of(policy(net_arch=[])) is None
    assert NumpyActor.of(policy().double()) is None
    goal = policy(features_extractor_class=GoalFeatures, net_arch=[32, 32, 32])  # untrained, three layers
    with torch.no_grad():
        goal.action_net.weight.mul_(300.0)  # sb3 initialises the head at gain 0.01: every robot near a tie
    actor, rng, decided = NumpyActor.of(goal, GoalFeatures), np.random.default_rng(3), 0
    for _ in range(30):
        obs = rng.normal(0.0, 1.0, (24, 29)).astype(np.float32)
        obs[:, 4] = np.hypot(obs[:, 2], obs[:, 3])  # the goal's distance, as the env gives it
        masks = rng.random((24, 2)) < 0.8
        masks[~masks.any(axis=1), 0] = True
        fast = actor.mode(obs, masks)
        if fast is not None:
            np.testing.assert_array_equal(fast, goal.predict(obs, action_masks=masks, deterministic=True)[0])
            decided += 1
    assert decided >= 20
