"""swarm-train's task flags (observation, reward, episode end): defaults, validation, training and the saved model."""

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm_env.batched import BatchedParking
from swarm_env.scenario import load_scenario
from swarm_env.task import TaskSettings
from train.ppo import TASK_FIELDS, TrainSettings, build_parser

ROOT = Path(__file__).parents[1]


def test_task_flags_default_to_the_envs_own_settings():
    # Unset flags must give the env's default task, so the committed runs retrain the same models.
    own = {k: v for k, v in dataclasses.asdict(TaskSettings()).items() if k != "action_mask"}
    assert TrainSettings(out="x").task_overrides() == own
    assert set(TASK_FIELDS) == set(own)


@pytest.mark.parametrize(
    ("field", "value"),
    [("n_neighbors", -1), ("n_obstacles_observed", 1001), ("collision", "explode"), ("park_bonus", float("nan"))],
)
def test_a_bad_task_setting_is_named_with_its_value(field, value):
    with pytest.raises(ValueError, match=f"{field}.*{value}"):
        TrainSettings(out="x", **{field: value})


def test_the_flags_parse_into_the_settings():
    args = build_parser().parse_args(
        ["--out", "x", "--n-neighbors", "6", "--n-obstacles-observed", "5", "--collision", "continue"]
        + ["--time-penalty", "0.5", "--collision-penalty", "0", "--progress-weight", "2", "--park-bonus", "1"]
    )
    settings = TrainSettings(**vars(args))
    assert settings.task_overrides() == {
        "collision": "continue", "n_neighbors": 6, "n_obstacles_observed": 5, "progress_weight": 2.0,
        "park_bonus": 1.0, "time_penalty": 0.5, "collision_penalty": 0.0, "clearance_weight": 0.0,
        "clearance_margin": 0.1,
    }  # fmt: skip
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--out", "x", "--collision", "explode"])


def test_the_training_env_observes_and_rewards_as_the_flags_say():
    pytest.importorskip("stable_baselines3")
    from train.ppo import make_env

    # 5 own numbers, 4 per neighbour slot and 4 per obstacle slot: 5 + 4 * (6 + 5) = 49.
    args = TrainSettings(
        out="x", n_neighbors=6, n_obstacles_observed=5, progress_weight=0.0, park_bonus=0.0, time_penalty=1.0
    )
    adapter, _ = make_env(args, load_scenario("thesis"))
    assert adapter.observation_space.shape == (49,)
    obs = adapter.reset()
    # thesis has 3 robots and 2 obstacles: neighbour slots 2..5 and obstacle slots 2..4 are padding (zeros).
    per_robot = obs.reshape(args.n_envs, 3, 49)
    neighbors = per_robot[..., 5:29].reshape(args.n_envs, 3, 6, 4)
    obstacles = per_robot[..., 29:].reshape(args.n_envs, 3, 5, 4)
    assert np.all(neighbors[:, :, 2:] == 0) and np.all(neighbors[:, :, :2, 3] == 1)
    assert np.all(obstacles[:, :, 2:] == 0) and np.all(obstacles[:, :, :2, 3] == 1)
    # Nobody parked or in collision at the start: only the time penalty, -1 per robot.
    adapter.step_async(np.full(adapter.num_envs, 0))
    _, rewards, _, _ = adapter.step_wait()
    np.testing.assert_array_equal(rewards, -1.0)
    assert adapter.task_settings_dict()["n_neighbors"] == 6


def test_dagger_labels_the_flags_observation_and_the_defaults_change_nothing():
    pytest.importorskip("sb3_contrib")
    from train.curriculum import Curriculum
    from train.dagger import collect

    curriculum = Curriculum(mix_in_probability=1.0)
    plain = collect(curriculum, None, "greedy", 60, 1.0, np.random.default_rng(3), slots=2, max_steps=20)
    defaults = collect(
        curriculum, None, "greedy", 60, 1.0, np.random.default_rng(3), slots=2, max_steps=20,
        task=TrainSettings(out="x").task_overrides(),
    )  # fmt: skip
    for a, b in zip(plain.labels, defaults.labels, strict=True):
        np.testing.assert_array_equal(a, b)
    wide = collect(
        curriculum, None, "greedy", 60, 1.0, np.random.default_rng(3), slots=2, max_steps=20, task={"n_neighbors": 6}
    )
    assert wide.labels.observations.shape[1] == 5 + 4 * (6 + 3)
    # The same states and labels: the first two neighbour slots and the obstacles as in the default layout.
    np.testing.assert_array_equal(wide.labels.motions, plain.labels.motions)
    np.testing.assert_array_equal(wide.labels.observations[:, :13], plain.labels.observations[:, :13])
    np.testing.assert_array_equal(wide.labels.observations[:, 29:], plain.labels.observations[:, 17:])
    assert np.all(wide.labels.observations[:, 13:29] == 0)


def test_a_model_trained_with_six_neighbours_evaluates_with_six(tmp_path):
    pytest.importorskip("sb3_contrib")
    from train.policy import MaskablePPOController

    out = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, "-m", "train.cli", "--algo", "dagger", "--expert", "greedy", "--timesteps", "300"]
        + ["--dagger-rounds", "0", "--n-envs", "2", "--train-max-steps", "30", "--eval-random", "0"]
        + ["--n-neighbors", "6", "--out", str(out), "--no-progress"],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    scenario = load_scenario("random:N=12,obstacles=2,seed=2000000000")
    controller = MaskablePPOController(scenario, model=out / "model.zip")
    assert controller.task_settings.n_neighbors == 6
    sim = BatchedParking(scenario, 1, autoreset=False, n_neighbors=6)
    obs, _ = sim.reset(seed=0)
    np.testing.assert_array_equal(controller.observations(sim.poses[0]), obs[0])
