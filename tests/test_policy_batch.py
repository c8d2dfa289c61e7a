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
