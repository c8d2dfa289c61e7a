"""The learned controller's ``sample_seed``: sampled episodes that depend on (model, layout, episode seed) alone."""

from __future__ import annotations

import gzip
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from swarm_env.evaluation import sweep
from swarm_env.evaluation.runner import run_episode
from swarm_env.evaluation.sweep import EpisodeTask, run_task
from swarm_env.scenario import load_scenario

pytest.importorskip("sb3_contrib")

ROOT = Path(__file__).resolve().parents[1]
RUN = "results/dagger_ft/seed1"
MODEL = f"{RUN}/model.zip"
LAYOUT = "random:N=3,obstacles=2,seed=1000000005"
OTHER = "random:N=3,obstacles=2,seed=1000000000"
#: What a line holds that the machine measures or the task names, not what the episode did.
NOT_OUTCOME = ("step_solve_ms", "solve_time_ms", "key", "settings")

pytestmark = pytest.mark.skipif(not (ROOT / MODEL).exists(), reason="the committed fine-tuned policy is absent")


def _controller(sample_seed: int | None = 0, deterministic: bool = False) -> Any:
    from train.policy import MaskablePPOController

    return MaskablePPOController(
        load_scenario(LAYOUT), model=str(ROOT / MODEL), deterministic=deterministic, sample_seed=sample_seed
    )


def _committed(path: str, scenario: str) -> dict[str, Any]:
    with gzip.open(ROOT / path, "rt") as lines:
        return next(line for line in map(json.loads, lines) if line["scenario"] == scenario and line["seed"] == 0)


def _outcome(line: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in line.items() if k not in NOT_OUTCOME}


def _task(settings: dict[str, Any], scenario: str = LAYOUT, seed: int = 0) -> EpisodeTask:
    group = "random:N=3,obstacles=2,seed=1000000000..1000000099"
    return EpisodeTask(f"maskable-ppo:{MODEL}", scenario, group, seed, settings)


@pytest.mark.parametrize("value", [-1, True, 1.0, "3"])
def test_a_sample_seed_that_is_not_a_nonnegative_integer_is_refused_by_name(value: Any) -> None:
    with pytest.raises(ValueError, match="sample_seed"):
        _controller(sample_seed=value)


def test_a_seeded_draw_is_the_librarys_draw_from_the_same_generator_state() -> None:
    """``model.predict``'s sample on torch's global generator, put in the state of the episode's own generator."""
    import torch

    from train.policy import episode_generator

    controller = _controller(sample_seed=4)
    controller.seed(11)
    torch.set_rng_state(episode_generator(4, 11).get_state())
    shifts = [np.array([0.1, -0.05, 0.3]) * k for k in range(8)]  # starts moved along a line, headings turned
    drawn = set()
    for poses in (controller.scenario.starts + shift for shift in shifts):
        obs, masks = controller.observations(poses), controller.action_masks(poses)
        with torch.no_grad():
            library, _ = controller.model.predict(obs, action_masks=masks, deterministic=False)
        ours = controller.plan(poses).motions[:, 0]
        np.testing.assert_array_equal(ours, library)
        drawn.update(ours.tolist())
    assert drawn == {0, 1}  # both motions drawn: the comparison is not of one repeated motion


def test_two_sampled_runs_of_an_episode_in_either_order_give_the_same_motions() -> None:
    """Episode seeds 0 then 1 on one controller, 1 then 0 on another, with torch's global generator stirred."""
    import torch

    scenario = load_scenario(LAYOUT)
    forward, backward = _controller(), _controller()
    state = torch.get_rng_state()
    first = {s: run_episode(forward, scenario, s, max_steps=200).trajectory for s in (0, 1)}
    assert torch.equal(torch.get_rng_state(), state)  # the draws left torch's global generator untouched
    torch.manual_seed(12345)
    second = {s: run_episode(backward, scenario, s, max_steps=200).trajectory for s in (1, 0)}
    for s in (0, 1):
        np.testing.assert_array_equal(first[s], second[s])
    # The episode seed picks the draws (no disturbance here: the poses differ only by the motions drawn).
    assert not np.array_equal(first[0], first[1])
    third = run_episode(_controller(sample_seed=1), scenario, 0, max_steps=200).trajectory
    assert not np.array_equal(first[0], third)  # and so does the sample_seed


def test_a_seeded_sweep_line_is_the_same_alone_after_another_and_on_a_reused_controller(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    settings = {"deterministic": False, "sample_seed": 0}
    monkeypatch.setattr(sweep, "_WORKER_CACHE", {})
    alone = _outcome(run_task(_task(settings)))
    monkeypatch.setattr(sweep, "_WORKER_CACHE", {})
    run_task(_task(settings, OTHER))
    after = _outcome(run_task(_task(settings)))
    reused = _outcome(run_task(_task(settings)))  # the cached controller, not rebuilt
    assert alone == after == reused


def test_the_committed_episodes_reproduce_deterministic_with_a_sample_seed_and_sampled_without(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The most probable motion ignores ``sample_seed``; without it a sampled line is the committed one."""
    deterministic = _committed(f"{RUN}/comparison/heldout.jsonl.gz", LAYOUT)
    sampled = _committed("results/sampling/dagger_ft_seed1_heldout.jsonl.gz", LAYOUT)
    monkeypatch.setattr(sweep, "_WORKER_CACHE", {})
    assert _outcome(run_task(_task({"sample_seed": 5}))) == _outcome(deterministic)
    monkeypatch.setattr(sweep, "_WORKER_CACHE", {})
    assert _outcome(run_task(_task({"deterministic": False}))) == _outcome(sampled)
    # The two committed lines differ, so the second check tells sampling from the most probable motion.
    assert sampled["final_distance"] != deterministic["final_distance"]
