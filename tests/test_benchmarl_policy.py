"""BenchMARL MAPPO end to end: a tiny run saved, loaded as ``benchmarl:PATH``, run through ``swarm-eval``."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("benchmarl")

import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402

from swarm_env.evaluation.cli import main as swarm_eval  # noqa: E402
from swarm_env.evaluation.registry import make_controller  # noqa: E402
from train.benchmarl_policy import SCHEMA, BenchMARLController, actor_network, goal_features  # noqa: E402
from train.benchmarl_run import RunSettings, export_policy, main, train  # noqa: E402

#: A run of two PPO iterations of 48 frames (4 episode copies of 6 steps, 2 batches each).
TINY = {"frames": 96, "n_envs": 4, "frames_per_batch": 48, "minibatch_size": 16, "epochs": 1, "max_steps": 6}


def _flags(settings: dict) -> list[str]:
    return [token for key, value in settings.items() for token in (f"--{key.replace('_', '-')}", str(value))]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("mappo")
    assert main(["--algo", "mappo", "--scenario", "thesis", "--out", str(out), *_flags(TINY)]) == 0
    return out


def test_the_run_writes_policy_settings_and_curve(run_dir):
    record = json.loads((run_dir / "settings.json").read_text())
    assert record["frames_done"] == 96 and record["robot_steps_done"] == record["timesteps_done"] == 3 * 96
    assert [row["frames"] for row in record["curve"]] == [48.0, 96.0]
    # 4 copies of 6-step episodes over 12 steps each: every copy ends twice unless it collided first.
    assert sum(row["episodes"] for row in record["curve"]) >= 8
    assert record["versions"]["benchmarl"] == "1.5.2"
    assert (run_dir / "learning_curve.png").stat().st_size > 0
    assert len((run_dir / "learning_curve.csv").read_text().splitlines()) == 3
    saved = torch.load(run_dir / "policy.pt", weights_only=True)
    assert saved["schema"] == SCHEMA and saved["obs_dim"] == 29 and saved["n_motions"] == 2
    # 29 + 3 goal features -> 64 -> 64 -> 2 motions.
    assert saved["state_dict"]["0.weight"].shape == (64, 32) and saved["state_dict"]["4.weight"].shape == (2, 64)
    assert (run_dir / "policy.pt").stat().st_size < 5_000_000


@pytest.mark.parametrize("goal", [True, False])
def test_loaded_actor_gives_benchmarls_logits(goal, tmp_path):
    """The controller's own observation and rebuilt MLP reproduce the trained BenchMARL actor's logits."""
    args = RunSettings(out=str(tmp_path), goal_features=goal, **TINY)
    experiment, _, _ = train(args)
    torch.save(export_policy(experiment, args), tmp_path / "policy.pt")
    controller = BenchMARLController("thesis", model=str(tmp_path / "policy.pt"))
    env = experiment.test_env
    td = env.reset()
    for _ in range(3):  # a few steps off the start, so that the robots have turned and moved
        td = env.step(env.rand_action(td))["next"]
    with torch.no_grad():
        expected = experiment.policy(TensorDict({"robot": td["robot"].clone()}, batch_size=td.batch_size))
    poses = env.base_env.sim.poses  # (B, N, 3)
    for b in range(poses.shape[0]):
        got = controller.logits(poses[b])
        torch.testing.assert_close(got, expected["robot", "logits"][b], rtol=1e-5, atol=1e-5)
        assert controller.plan(poses[b]).motions[:, 0].tolist() == got.argmax(-1).tolist()


def test_swarm_eval_runs_the_saved_policy(run_dir, tmp_path):
    out = tmp_path / "eval.json"
    spec = f"benchmarl:{run_dir / 'policy.pt'}"
    code = swarm_eval(
        ["--controller", spec, "--scenario", "thesis", "--seeds", "0..1", "--max-steps", "15"]
        + ["--json", str(out), "--workers", "1"]
    )
    assert code == 0
    report = json.loads(out.read_text())
    assert report["controller"] == "benchmarl" and report["summary"]["episodes"] == 2
    assert all(ep["steps"] == 15 for ep in report["episodes"])  # nobody parks 2 m away in 15 steps
    # The same episode by hand: the controller's motions stepped in the ParallelEnv.
    from swarm_env.parking_v0 import parallel_env

    env = parallel_env(scenario="thesis", collision="continue", max_steps=15)
    env.reset(seed=0)
    controller = make_controller(spec, "thesis")
    for _ in range(15):
        env.step(controller.act(env.poses))
    distances = np.linalg.norm(env.poses[:, :2] - env.scenario.goals, axis=1)
    np.testing.assert_allclose(report["episodes"][0]["final_distance"], distances, atol=1e-3)


def test_sampling_follows_the_policy_probabilities(run_dir):
    controller = BenchMARLController("thesis", model=str(run_dir), deterministic=False)
    poses = controller.scenario.starts
    p = controller.probabilities(poses)
    assert p.shape == (3, 2) and np.allclose(p.sum(axis=1), 1.0)
    controller.seed(7)
    draws = np.stack([controller.plan(poses).motions[:, 0] for _ in range(2000)])
    first = draws.copy()
    controller.seed(7)
    assert np.array_equal(np.stack([controller.plan(poses).motions[:, 0] for _ in range(2000)]), first)
    frequency = (draws == 1).mean(axis=0)
    sigma = np.sqrt(p[:, 1] * (1 - p[:, 1]) / 2000)
    assert np.all(np.abs(frequency - p[:, 1]) <= 5 * sigma + 1e-9)


def test_goal_features_by_hand():
    obs = torch.zeros(1, 29)
    obs[0, 2:5] = torch.tensor([0.3, -0.4, 0.5])
    out = goal_features(obs)
    assert out.shape == (1, 32)
    torch.testing.assert_close(out[0, 29:], torch.tensor([0.6, -0.8, math.log(0.5)]))
    assert torch.equal(out[0, :29], obs[0])


def test_refusals(run_dir, tmp_path):
    with pytest.raises(ValueError, match="model: file not found"):
        BenchMARLController("thesis", model=str(tmp_path / "none.pt"))
    torch.save({"schema": "other/1"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="schema 'other/1'"):
        BenchMARLController("thesis", model=str(tmp_path / "other.pt"))
    (tmp_path / "text.pt").write_text("not torch")
    with pytest.raises(ValueError, match="not a torch file"):
        BenchMARLController("thesis", model=str(tmp_path / "text.pt"))
    with pytest.raises(ValueError, match="2 motions.*has 3"):
        BenchMARLController("three_motions", model=str(run_dir))
    with pytest.raises(ValueError, match="unknown setting 'horizon'"):
        BenchMARLController("thesis", model=str(run_dir), horizon=3)
    with pytest.raises(ValueError, match="activation"):
        actor_network([64], "Sigmoidal", 29, 2)
    with pytest.raises(ValueError, match="num_cells"):
        actor_network([0], "Tanh", 29, 2)
    with pytest.raises(ValueError, match="algo"):
        RunSettings(out="x", algo="dqn")
    with pytest.raises(ValueError, match="frames_per_batch: expected a multiple of n_envs=4, got 50"):
        RunSettings(out="x", n_envs=4, frames_per_batch=50)
    with pytest.raises(ValueError, match="scenario"):
        RunSettings(out="x", scenario="random:N=3")


@pytest.fixture(scope="module")
def masked_run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("mappo_masked")
    assert main(["--action-mask", "--out", str(out), *_flags(TINY)]) == 0
    return out


def test_a_masked_run_records_its_masks(masked_run_dir, run_dir):
    assert torch.load(masked_run_dir / "policy.pt", weights_only=True)["action_mask"] is True
    assert json.loads((masked_run_dir / "settings.json").read_text())["settings"]["action_mask"] is True
    assert torch.load(run_dir / "policy.pt", weights_only=True)["action_mask"] is False
    assert BenchMARLController("thesis", model=str(run_dir)).action_masks(np.zeros((3, 3))) is None


def test_a_masked_policy_takes_the_one_allowed_motion(masked_run_dir):
    """Allowing only each robot's lowest-logit motion: the controller must take it, deterministic or sampled."""
    poses = BenchMARLController("thesis", model=str(masked_run_dir)).scenario.starts
    for deterministic in (True, False):
        controller = BenchMARLController("thesis", model=str(masked_run_dir), deterministic=deterministic)
        worst = controller.logits(poses).argmin(dim=-1).numpy()
        only = np.zeros((3, 2), dtype=np.int8)
        only[np.arange(3), worst] = 1
        controller.masker = lambda batch, only=only: only[None]  # (1, N, M), as ActionMasker returns
        for _ in range(50):
            assert controller.plan(poses).motions[:, 0].tolist() == worst.tolist()
        np.testing.assert_array_equal(controller.probabilities(poses), only.astype(np.float64))


def test_a_masked_policy_uses_the_envs_masks(masked_run_dir):
    """Its masks are ActionMasker's on the evaluated scenario; where all are allowed it is the network's argmax."""
    from swarm_env.masks import ActionMasker

    controller = BenchMARLController("thesis", model=str(masked_run_dir))
    poses = controller.scenario.starts.copy()
    expected = ActionMasker(controller.scenario)(poses[None])[0].astype(bool)
    np.testing.assert_array_equal(controller.action_masks(poses), expected)
    logits = controller.logits(poses).numpy()
    by_hand = np.where(expected, logits, -np.inf).argmax(axis=-1)
    assert controller.plan(poses).motions[:, 0].tolist() == by_hand.tolist()


def test_an_old_policy_file_acts_as_committed():
    """results/mappo/policy.pt (no action_mask entry): unmasked argmax, the committed thesis episode's end."""
    from swarm_env.evaluation.sweep import read_lines
    from swarm_env.parking_v0 import parallel_env

    saved = torch.load("results/mappo/policy.pt", weights_only=True)
    assert "action_mask" not in saved
    controller = BenchMARLController("thesis", model="results/mappo/policy.pt")
    assert controller.masker is None
    line = next(line for line in read_lines(Path("results/mappo/episodes.jsonl.gz")) if line["seed"] == 0)
    env = parallel_env(scenario="thesis", collision="continue")
    env.reset(seed=0)
    for _ in range(line["steps"]):
        motions = controller.plan(env.poses).motions[:, 0]
        assert motions.tolist() == controller.logits(env.poses).argmax(dim=-1).tolist()
        env.step(controller.act(env.poses))
    distances = np.linalg.norm(env.poses[:, :2] - env.scenario.goals, axis=1)
    np.testing.assert_allclose(line["final_distance"], distances, atol=1e-3)
