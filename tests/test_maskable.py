"""MaskablePPO and training behind the shield (SPEC section 10, issue 12 item 3).

A short ``swarm-train --algo maskable-ppo --shield`` under the seed's multiplicative disturbance,
then ``swarm-eval --controller maskable-ppo:PATH``; the masked controller only picks motions the
masks allow; the policies' probabilities are their action distributions; the shielded adapter
executes only motions the shield's rule calls safe, and never collides.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from baselines.shield import Shield
from swarm_env.masks import ActionMasker
from swarm_env.scenario import Scenario, load_scenario, scenario_from_dict
from train.adapter import ParkingVecEnv, RandomScenarios
from train.policy import MaskablePPOController, PPOController
from train.safety import ShieldedVecEnv

ROOT = Path(__file__).parents[1]
MULT = {"disturbance": "multiplicative", "distribution": "bounded", "magnitude": 0.4}


def _run(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("maskable")
    # 2 copies x 3 robots x 128 steps = 768 robot-steps per rollout: 4 rollouts.
    result = _run(
        *("-m", "train.cli", "--algo", "maskable-ppo", "--shield", "--scenario", "thesis"),
        *("--disturbance", "multiplicative", "--distribution", "bounded", "--magnitude", "0.4"),
        *("--timesteps", "3000", "--out", str(out), "--seed", "2", "--n-envs", "2", "--n-steps", "128"),
        *("--batch-size", "256", "--n-epochs", "2", "--eval-every", "0", "--eval-episodes", "1"),
        *("--eval-max-steps", "40", "--eval-random", "1", "--checkpoint-every", "0", "--no-progress"),
    )
    assert result.returncode == 0, result.stderr
    return out


def test_maskable_ppo_trains_behind_the_shield_under_disturbance(trained):
    record = json.loads((trained / "settings.json").read_text())
    assert record["settings"]["algo"] == "maskable-ppo" and record["settings"]["shield"] is True
    assert record["timesteps_done"] == 4 * 128 * 6
    from sb3_contrib import MaskablePPO

    model = MaskablePPO.load(trained / "model.zip", device="cpu")
    assert model.num_timesteps == 4 * 128 * 6


def test_swarm_eval_loads_maskable_ppo_and_the_shield_never_overrides_it(trained, tmp_path):
    model = trained / "model.zip"
    out = tmp_path / "episodes.jsonl"
    result = _run(
        *("-m", "swarm_env.evaluation.cli", "--controller", f"maskable-ppo:{model}", "--scenario", "thesis"),
        *("--disturbance", "multiplicative", "--magnitude", "0.4", "--seeds", "0..1", "--max-steps", "60"),
        *("--shield", "--results", str(out), "--no-progress", "--workers", "1"),
    )
    assert result.returncode == 0, result.stderr
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(lines) == 2 and {line["controller"] for line in lines} == {f"maskable-ppo:{model}"}
    assert all(line["wrapper"] == "shield" for line in lines)
    for line in lines:
        # Every masked motion clears obstacles by D_M(m) and each neighbour's reachable set by
        # D_M(m) + D_M(m'): the shield's own constraint, so it has nothing to override.
        assert line["override_rate"] == 0.0 and line["collisions"] == 0 and line["steps"] == 60


def test_masked_controller_picks_only_allowed_motions(trained):
    scenario = load_scenario("thesis").with_overrides(**MULT)
    controller = MaskablePPOController(scenario, model=trained / "model.zip", deterministic=False)
    masker = ActionMasker(scenario)
    rng = np.random.default_rng(0)
    blocked = 0
    for _ in range(200):
        # Robots scattered near the obstacles, so that some motions are masked out.
        poses = np.column_stack(
            [
                scenario.obstacle_centers[rng.integers(2, size=3)] + rng.uniform(-0.35, 0.35, (3, 2)),
                rng.uniform(-3, 3, 3),
            ]
        )
        mask = masker(poses[None])[0].astype(bool)
        blocked += int((~mask).sum())
        motions = controller.plan(poses).motions[:, 0]
        assert mask[np.arange(3), motions].all()
        probabilities = controller.probabilities(poses)
        np.testing.assert_allclose(probabilities.sum(axis=1), 1.0, rtol=1e-6)
        assert (probabilities[~mask] == 0).all()
    assert blocked > 0


def test_probabilities_are_the_policys_distribution(trained):
    controller = PPOController("thesis", model=_ppo_model(trained.parent))
    scenario = load_scenario("thesis")
    import torch

    obs = torch.as_tensor(controller.observations(scenario.starts), dtype=torch.float32)
    with torch.no_grad():
        # The logits through the policy's own layers, independently of get_distribution.
        policy = controller.model.policy
        latent = policy.mlp_extractor.forward_actor(policy.extract_features(obs, policy.pi_features_extractor))
        expected = torch.softmax(policy.action_net(latent), dim=1).numpy()
    probabilities = controller.probabilities(scenario.starts)
    np.testing.assert_allclose(probabilities, expected, rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(controller.plan(scenario.starts).motions[:, 0], probabilities.argmax(axis=1))


def _ppo_model(directory: Path) -> Path:
    """A tiny untrained PPO archive with the env's spaces (the test needs a policy, not a good one)."""
    from stable_baselines3 import PPO

    path = directory / "ppo_untrained.zip"
    if not path.is_file():
        env = ParkingVecEnv("thesis", copies=1)
        model = PPO("MlpPolicy", env, n_steps=8, batch_size=8, seed=0, device="cpu")
        model.swarm_task = env.task_settings_dict()
        model.save(path)
    return path


def _crowded() -> Scenario:
    """The thesis layout with the robots starting 1 cm from the obstacles and from each other, so the shield acts."""
    raw = load_scenario("thesis").to_dict()
    starts = [[-0.6 + 0.215, -0.7, 1.0], [0.3, 0.9 - 0.215, 0.0], [0.3 + 0.12, 0.9 - 0.215, 2.0]]
    for robot, start in zip(raw["robots"], starts, strict=True):
        robot["start"] = start
    return scenario_from_dict(raw)


@pytest.mark.parametrize("curriculum", [False, True])
def test_shielded_adapter_executes_only_safe_motions(curriculum):
    """Uniform random proposals for 400 steps: every executed joint motion is one the shield passes unchanged."""
    scenario = _crowded().with_overrides(**MULT)
    source = RandomScenarios(3, arena_size=2.5, mix_in=scenario, mix_in_probability=0.5) if curriculum else scenario
    adapter = ParkingVecEnv(source, copies=3, action_mask=True, **MULT)
    env = ShieldedVecEnv(adapter)
    env.seed(3)
    env.reset()
    rng = np.random.default_rng(1)
    overridden = 0
    for _ in range(400):
        states = [(s, np.array(p)) for s, p in adapter.copy_states()]
        proposed = rng.integers(2, size=adapter.num_envs)
        _, _, _, infos = env.step(proposed)
        executed = np.array([info["executed_motion"] for info in infos]).reshape(adapter.copies, -1)
        for c, (copy_scenario, poses) in enumerate(states):
            # A fresh shield on the poses the step started from: safe motions come back unchanged.
            motions, status, _ = Shield(copy_scenario).shield(poses, executed[c], None)
            assert status == "optimal" and (motions == executed[c]).all()
        assert not any(info["collided"] for info in infos)
        flags = np.array([info["shield_overridden"] for info in infos])
        np.testing.assert_array_equal(flags, executed.reshape(-1) != proposed)
        overridden += int(flags.sum())
    assert overridden > 0 and env.overridden == overridden and env.robot_steps == 400 * adapter.num_envs


def test_shield_wrapper_needs_the_adapter_itself():
    from stable_baselines3.common.vec_env import VecMonitor

    with pytest.raises(ValueError, match="venv: expected the ParkingVecEnv adapter itself, got VecMonitor"):
        ShieldedVecEnv(VecMonitor(ParkingVecEnv("thesis", copies=1)))


def test_train_settings_check_the_safety_flags():
    from train.ppo import TrainSettings

    with pytest.raises(ValueError, match="distribution"):
        TrainSettings(out="x", distribution="uniform")
    with pytest.raises(ValueError, match="algo"):
        TrainSettings(out="x", algo="maskable")
    settings = TrainSettings(out="x", algo="maskable-ppo", disturbance="multiplicative", distribution="gaussian")
    from train.ppo import training_scenario

    disturbance = training_scenario(settings).disturbance
    assert (disturbance.kind, disturbance.distribution) == ("multiplicative", "gaussian")
