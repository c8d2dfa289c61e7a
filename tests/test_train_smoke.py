"""``swarm-train`` end to end: a short run as a subprocess, then ``swarm-eval --controller ppo:...``."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm_env.scenario import load_scenario, scenario_from_dict
from train.policy import PPOController

ROOT = Path(__file__).parents[1]


def _run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run")
    result = _run(
        "-m",
        "train.cli",
        "--algo",
        "ppo",
        "--scenario",
        "thesis",
        "--timesteps",
        "3000",
        "--out",
        str(out),
        "--seed",
        "1",
        "--n-envs",
        "2",
        "--n-steps",
        "128",
        "--batch-size",
        "256",
        "--n-epochs",
        "2",
        "--eval-every",
        "1500",
        "--eval-episodes",
        "1",
        "--eval-max-steps",
        "40",
        "--eval-random",
        "2",
        "--checkpoint-every",
        "1536",
        "--no-progress",
    )
    assert result.returncode == 0, result.stderr
    assert "swarm-train:" in result.stdout
    return out


def test_train_writes_model_settings_logs_and_checkpoints(trained):
    assert (trained / "model.zip").is_file() and (trained / "learning_curve.png").stat().st_size > 10_000
    record = json.loads((trained / "settings.json").read_text())
    assert record["settings"]["seed"] == 1 and record["settings"]["n_envs"] == 2
    assert record["num_envs"] == 2 * 3
    # SB3 rounds up to whole rollouts: 4 rollouts of 128 steps x 6 robots.
    assert record["timesteps_done"] == 4 * 128 * 6
    assert record["task"]["n_neighbors"] == 3
    assert len(record["evaluations"]) >= 2
    assert {"success_rate", "collision_rate", "parked_fraction"} <= set(record["final_evaluation"])
    assert list((trained / "checkpoints").glob("ppo_*_steps.zip"))
    events = list((trained / "tb").rglob("events.out.tfevents.*"))
    assert events
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(events[0].parent))
    acc.Reload()
    assert {"charts/eval_success_rate", "charts/eval_collision_rate"} <= set(acc.Tags()["scalars"])


def test_swarm_eval_runs_the_trained_policy(trained, tmp_path):
    out = tmp_path / "ppo.json"
    model = trained / "model.zip"
    result = _run(
        "-m",
        "swarm_env.evaluation.cli",
        "--controller",
        f"ppo:{model}",
        "--scenario",
        "thesis",
        "--episodes",
        "2",
        "--max-steps",
        "50",
        "--json",
        str(out),
        "--no-progress",
        "--workers",
        "1",
    )
    assert result.returncode == 0, result.stderr
    payload = json.loads(out.read_text())
    assert payload["schema"] == "swarm-eval/1" and payload["controller"] == "ppo"
    assert payload["settings"] == {"model": str(model), "deterministic": True, "sample_seed": None}
    assert len(payload["episodes"]) == 2
    for episode in payload["episodes"]:
        assert episode["steps"] <= 50 and episode["fallbacks"] == 0
        assert len(episode["final_distance"]) == 3


def test_controller_plans_one_motion_per_robot_from_the_env_observation(trained):
    controller = PPOController("thesis", model=trained / "model.zip")
    scenario = load_scenario("thesis")
    plan = controller.plan(scenario.starts)
    assert plan.motions.shape == (3, 1) and set(plan.motions.ravel()) <= {0, 1}
    # The policy's input is the env's observation of the same poses.
    from swarm_env.parking_v0 import parallel_env

    env = parallel_env("thesis")
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(controller.observations(env.poses), np.stack([obs[a] for a in env.agents]))
    actions, _ = controller.model.predict(controller.observations(scenario.starts), deterministic=True)
    np.testing.assert_array_equal(plan.motions[:, 0], actions)


def test_controller_rejects_missing_files_and_mismatched_scenarios(trained, tmp_path):
    with pytest.raises(ValueError, match="file not found"):
        PPOController("thesis", model=tmp_path / "nope.zip")
    # "." is what an empty path after "ppo:" becomes; it is a directory, not a missing file.
    for directory in (tmp_path, ".", "docs"):
        with pytest.raises(ValueError, match="is a directory; expected a model.zip"):
            PPOController("thesis", model=directory)
    bad = tmp_path / "bad.zip"
    bad.write_text("not a zip")
    with pytest.raises(ValueError, match="not a stable-baselines3 PPO"):
        PPOController("thesis", model=bad)
    raw = load_scenario("thesis").to_dict()
    raw["robot"]["motions"] = [[1.0, -1.0], [-0.7, -1.0], [-1.0, -0.7]]
    with pytest.raises(ValueError, match=r"3 motions \(Discrete\(3\)\)"):
        PPOController(scenario_from_dict(raw), model=trained / "model.zip")
    from stable_baselines3 import PPO

    other = tmp_path / "cartpole.zip"
    PPO("MlpPolicy", "CartPole-v1", n_steps=8, batch_size=8, device="cpu").save(other)
    with pytest.raises(ValueError, match=r"observes Box.*\(4,\).*shape \(29,\)"):
        PPOController("thesis", model=other)
    with pytest.raises(ValueError, match="unknown setting"):
        PPOController("thesis", model=trained / "model.zip", horizon=3)


def test_unknown_algorithms_are_rejected():
    result = _run("-m", "train.cli", "--algo", "sac", "--out", "unused", "--timesteps", "10")
    assert result.returncode == 2 and "invalid choice: 'sac'" in result.stderr


def test_controller_predicts_on_one_torch_thread_and_restores_the_callers_setting(trained):
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        controller = PPOController("thesis", model=trained / "model.zip")
        assert torch.get_num_threads() == 2  # the constructor changes nothing global
        seen = []
        forward = controller.model.policy.mlp_extractor.forward_actor  # the policy's forward pass of every step

        def spy(*args, **kwargs):
            seen.append(torch.get_num_threads())
            return forward(*args, **kwargs)

        controller.model.policy.mlp_extractor.forward_actor = spy
        controller.plan(load_scenario("thesis").starts)
        assert seen == [1] and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_swarm_eval_says_a_directory_is_not_a_model():
    result = _run("-m", "swarm_env.evaluation.cli", "--controller", "ppo:docs", "--episodes", "1", "--no-progress")
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "swarm-eval: error: model: 'docs' is a directory; expected a model.zip (swarm-train writes DIR/model.zip)"
    ]


def test_help_shows_every_default_once():
    from train.ppo import TrainSettings, build_parser

    text = build_parser().format_help()
    fields = [f for f in dataclasses.fields(TrainSettings)]
    assert text.count("(default:") == len(fields)
    assert "(default: None)" not in text and "(default: ...)" not in text
    assert "(default: 2000000)" in text and "(default: on)" in text and "{none,random}" in text


#: Run swarm-train as if package HIDDEN were not installed: a finder ahead of all others refuses it.
WITHOUT = """
import importlib.abc, sys

class Missing(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] == HIDDEN:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)

sys.meta_path.insert(0, Missing())
from train.cli import main
raise SystemExit(main(["--out", OUT, "--timesteps", "10"]))
"""


def test_missing_rl_extra_is_one_line_naming_it(tmp_path):
    for module in ("stable_baselines3", "torch", "tensorboard"):
        out = tmp_path / f"run_{module}"
        result = _run("-c", f"HIDDEN, OUT = {module!r}, {str(out)!r}\n" + WITHOUT)
        assert result.returncode == 2, result.stderr
        assert result.stderr.strip().splitlines() == [
            f"swarm-train: error: {module!r} is not installed; install the rl extra: "
            "pip install torch==2.13.0 && pip install -e '.[rl]'"
        ]
        assert not out.exists()


def test_failed_run_leaves_no_output_folder(tmp_path, capsys):
    import torch

    from train.cli import main

    threads = torch.get_num_threads()
    try:
        out = tmp_path / "never"
        assert main(["--scenario", "no-such-scenario", "--out", str(out), "--no-progress"]) == 2
        assert "no-such-scenario" in capsys.readouterr().err and not out.exists()
        assert main(["--disturbance", "wind", "--out", str(out), "--no-progress"]) == 2
        assert "disturbance: unknown kind 'wind'" in capsys.readouterr().err and not out.exists()
        assert main(["--train-max-steps", "0", "--out", str(out)]) == 2
        assert "train_max_steps: must be > 0" in capsys.readouterr().err and not out.exists()
        a_file = tmp_path / "file"
        a_file.write_text("")
        assert main(["--out", str(a_file), "--timesteps", "10", "--no-progress", "--eval-random", "0"]) == 2
        assert "exists and is not a directory" in capsys.readouterr().err
    finally:
        torch.set_num_threads(threads)


def _panel_texts(ax) -> list[str]:
    return [t.get_text() for t in ax.texts]


def test_learning_curve_of_a_short_run_has_no_empty_panel_and_names_the_scenario(trained):
    from train.monitoring import draw_learning_curve, read_scalars

    scalars = read_scalars(trained / "tb")
    fig = draw_learning_curve(scalars, scenario="thesis", held_out=2)
    ret, episodes, evaluation = fig.axes
    # 3072 robot-steps of 1500-step episodes: no training episode ended, and the panels say so.
    assert "rollout/ep_rew_mean" not in scalars
    for ax in (ret, episodes):
        assert not ax.lines and _panel_texts(ax) == ["no training episode ended yet"]
    labels = [t.get_text() for t in evaluation.get_legend().get_texts()]
    assert labels == [
        "success, thesis",
        "collision, thesis",
        "success, 2 held-out random layouts",
        "collision, 2 held-out random layouts",
    ]
    # Every panel spans the run, not matplotlib's 0..1 of an empty axis.
    for ax in fig.axes:
        assert ax.get_xlim()[1] >= 3072


def test_learning_curve_draws_a_single_evaluation_as_a_visible_point():
    from train.monitoring import draw_learning_curve

    fig = draw_learning_curve({"charts/eval_success_rate": ([1500], [0.5])}, scenario="swap")
    evaluation = fig.axes[2]
    (line,) = evaluation.lines
    assert line.get_marker() == "o" and list(line.get_xdata()) == [1500]
    assert [t.get_text() for t in evaluation.get_legend().get_texts()] == ["success, swap"]
    assert all(_panel_texts(ax) == ["no training episode ended yet"] for ax in fig.axes[:2])
    empty = draw_learning_curve({})
    assert _panel_texts(empty.axes[2]) == ["no evaluation yet"]


def test_run_failing_before_writing_removes_only_the_folder_it_created(tmp_path, monkeypatch):
    import torch
    from stable_baselines3 import PPO

    from train.cli import main

    def fail(self, *args, **kwargs):
        raise RuntimeError("interrupted before the first rollout")

    monkeypatch.setattr(PPO, "learn", fail)
    threads = torch.get_num_threads()
    flags = ["--timesteps", "10", "--n-envs", "1", "--eval-random", "0", "--no-progress"]
    try:
        created = tmp_path / "new" / "run"
        with pytest.raises(RuntimeError, match="interrupted"):
            main(["--out", str(created), *flags])
        assert not (tmp_path / "new").exists()
        existing = tmp_path / "mine"
        existing.mkdir()
        with pytest.raises(RuntimeError, match="interrupted"):
            main(["--out", str(existing), *flags])
        assert existing.is_dir()
    finally:
        torch.set_num_threads(threads)


def test_a_learned_policy_runs_in_two_worker_processes_like_in_one(trained, tmp_path):
    """Workers of a process that has loaded torch start fresh: a forked one would hang in torch."""
    episodes = {}
    for workers in ("1", "2"):
        out = tmp_path / f"w{workers}.json"
        args = ("--controller", f"ppo:{trained / 'model.zip'}", "--scenario", "thesis", "--seeds", "0..3")
        result = subprocess.run(
            [sys.executable, "-m", "swarm_env.evaluation.cli", *args, "--max-steps", "30", "--json", str(out)]
            + ["--no-progress", "--workers", workers],
            capture_output=True,
            text=True,
            timeout=240,
        )
        assert result.returncode == 0, result.stderr
        drop = ("solve_time_ms",)
        episodes[workers] = [
            {k: v for k, v in e.items() if k not in drop} for e in json.loads(out.read_text())["episodes"]
        ]
    assert len(episodes["2"]) == 4
    assert episodes["1"] == episodes["2"]
