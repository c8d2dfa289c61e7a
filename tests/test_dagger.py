"""DAgger (train.dagger): the loop with an exact tabular learner, behaviour cloning of greedy, the CLI and --init."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("sb3_contrib")

from swarm_env.batched import BatchedParking  # noqa: E402
from swarm_env.evaluation.registry import make_controller  # noqa: E402
from swarm_env.scenario import SAFE_MOTION, load_scenario  # noqa: E402
from train.curriculum import Curriculum  # noqa: E402
from train.dagger import Labels, PolicyLearner, agreement, collect, default_expert  # noqa: E402

ROOT = Path(__file__).parents[1]
#: Episodes of the thesis layout only, no disturbance: every episode starts from the same state.
THESIS_ONLY = Curriculum(mix_in_probability=1.0)


class TableLearner:
    """A lookup table from the observation's bytes to the expert's motion; unseen: the first allowed motion."""

    def __init__(self) -> None:
        self.table: dict[bytes, int] = {}

    def act(self, observations: np.ndarray, masks: np.ndarray) -> np.ndarray:
        return np.array(
            [self.table.get(o.tobytes(), int(np.argmax(m))) for o, m in zip(observations, masks, strict=True)]
        )

    def fit(self, labels: Labels) -> dict[str, float]:
        self.table.update((o.tobytes(), int(a)) for o, a in zip(labels.observations, labels.motions, strict=True))
        return {}


def rollout(policy, steps: int) -> np.ndarray:
    """``(steps + 1, N, 3)`` poses of thesis under ``policy(sim) -> (N,) motions`` (masked motions spin)."""
    sim = BatchedParking("thesis", 1, autoreset=False, action_mask=True, max_steps=steps)
    obs, infos = sim.reset(seed=0)
    poses = [sim.poses[0].copy()]
    for _ in range(steps):
        motions = policy(sim, obs[0], infos["action_mask"][0].astype(bool))
        obs, _, terminated, truncated, infos = sim.step(motions[None])
        poses.append(sim.poses[0].copy())
        if terminated[0] or truncated[0]:
            break
    return np.array(poses)


def expert_rollout(steps: int) -> np.ndarray:
    expert = make_controller("nominal", "thesis")

    def act(sim, obs, masks):
        plan = expert.act(sim.poses[0])
        labels = np.array([plan[a] for a in expert.agents])
        return np.where(masks[np.arange(len(labels)), labels], labels, SAFE_MOTION)

    return rollout(act, steps)


def test_dagger_with_a_table_learns_one_more_step_of_the_experts_trajectory_per_round():
    # Deterministic episodes and an exact learner: after round k the learner agrees with the expert
    # on the first k states of its own rollout, so its first k motions are the expert's and its
    # poses follow the expert's for at least k steps (Ross et al.'s argument, counted by hand).
    steps = 12
    expected = expert_rollout(steps)
    assert not np.allclose(expected[0], expected[-1])  # the robots move, so a wrong motion shows
    learner = TableLearner()
    rng = np.random.default_rng(0)
    for k in range(1, steps + 1):
        gathered = collect(THESIS_ONLY, learner, "nominal", 3 * steps, 0.0, rng, slots=1, max_steps=steps)
        assert gathered.robot_steps == 3 * steps and gathered.expert_calls == steps
        learner.fit(gathered.labels)
        got = rollout(lambda sim, obs, masks: learner.act(obs, masks), steps)
        matched = next((t for t in range(len(got)) if not np.array_equal(got[t], expected[t])), len(got)) - 1
        assert matched >= k
    np.testing.assert_array_equal(got, expected)
    assert agreement(learner, gathered.labels) == 1.0


def test_behaviour_cloning_with_a_table_reproduces_the_expert_from_one_round():
    steps = 40
    learner = TableLearner()
    gathered = collect(THESIS_ONLY, None, "nominal", 3 * steps, 1.0, np.random.default_rng(0), slots=1, max_steps=steps)
    learner.fit(gathered.labels)
    got = rollout(lambda sim, obs, masks: learner.act(obs, masks), steps)
    np.testing.assert_array_equal(got, expert_rollout(steps))


def test_labels_are_the_experts_motions_at_the_stored_states_and_respect_the_masks():
    gathered = collect(Curriculum(), None, "greedy", 600, 1.0, np.random.default_rng(3), slots=4, max_steps=60)
    labels = gathered.labels
    assert gathered.expert_calls * 3 == gathered.robot_steps >= 600
    assert len(labels.motions) + gathered.outside_mask + gathered.forced == gathered.robot_steps
    assert labels.masks[np.arange(len(labels.motions)), labels.motions].all()
    assert (labels.masks.sum(axis=1) > 1).all()


def test_behaviour_cloning_of_greedy_on_a_few_hundred_labels_agrees_on_new_layouts():
    import torch

    from train.ppo import TrainSettings, make_env, make_model

    torch.manual_seed(0)
    args = TrainSettings(out="unused", algo="dagger", net_arch="64,64")
    adapter, stepped = make_env(args, load_scenario("thesis"))
    model, _ = make_model(args, adapter, stepped, Path("unused"))
    learner = PolicyLearner(model, learning_rate=3e-3, batch_size=64, epochs=60, seed=0)
    train = collect(Curriculum(), None, "greedy", 900, 1.0, np.random.default_rng(1), slots=6, max_steps=40).labels
    test = collect(Curriculum(), None, "greedy", 900, 1.0, np.random.default_rng(2), slots=6, max_steps=40).labels
    assert 200 <= len(train.motions) <= 900
    # Greedy picks its motion from its goal's bearing; the majority motion alone agrees this often.
    majority = max(test.motions.mean(), 1 - test.motions.mean())
    assert majority < 0.9
    learner.fit(train)
    assert agreement(learner, test) >= 0.95


def test_default_expert_is_nominal_without_disturbance_and_stochastic_with_one():
    scenario, _ = Curriculum(mix_in_probability=1.0).draw(np.random.default_rng(0))
    assert default_expert(scenario) == "nominal"
    noisy, name = Curriculum(disturbances=("multiplicative",)).draw(np.random.default_rng(0))
    assert name == "multiplicative" and default_expert(noisy) == "stochastic"


def _train(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "train.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=300
    )


@pytest.fixture(scope="module")
def dagger_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dagger")
    result = _train(
        *("--algo", "dagger", "--expert", "greedy", "--timesteps", "1200", "--dagger-rounds", "1"),
        *("--n-envs", "2", "--train-max-steps", "50", "--eval-random", "1", "--eval-max-steps", "20"),
        *("--curriculum-mix", "0.5", "--out", str(out), "--no-progress"),
    )
    assert result.returncode == 0, result.stderr
    assert "swarm-train: dagger:" in result.stdout
    return out


def test_cli_writes_a_maskable_ppo_model_and_the_training_cost(dagger_run):
    record = json.loads((dagger_run / "settings.json").read_text())
    assert [r["round"] for r in record["rounds"]] == [0, 1]
    assert record["timesteps_done"] == sum(r["robot_steps"] for r in record["rounds"]) >= 1200
    assert record["expert_calls"] * 3 == record["timesteps_done"]
    from train.policy import MaskablePPOController

    controller = MaskablePPOController("thesis", model=dagger_run / "model.zip")
    plan = controller.plan(controller.scenario.starts)
    assert plan.motions.shape == (3, 1)
    evaluated = subprocess.run(
        [sys.executable, "-m", "swarm_env.evaluation.cli", "--controller", f"maskable-ppo:{dagger_run / 'model.zip'}"]
        + ["--episodes", "1", "--max-steps", "10", "--no-progress"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert evaluated.returncode == 0, evaluated.stderr


@pytest.mark.parametrize("algo", ["ppo", "maskable-ppo"])
def test_init_starts_rl_from_the_dagger_policy(dagger_run, algo):
    from train.policy import MaskablePPOController, load_policy_weights
    from train.ppo import TrainSettings, make_env, make_model

    args = TrainSettings(out="unused", algo=algo, init=str(dagger_run / "model.zip"))
    adapter, stepped = make_env(args, load_scenario("thesis"))
    model, _ = make_model(args, adapter, stepped, Path("unused"))
    teacher = MaskablePPOController("thesis", model=dagger_run / "model.zip").model
    obs = np.random.default_rng(0).normal(size=(64, 29)).astype(np.float32)
    obs[:, 4] = np.abs(obs[:, 4])  # a distance
    ones = np.ones((64, 2), dtype=bool)
    expected, _ = teacher.predict(obs, deterministic=True, action_masks=ones)
    kwargs = {"action_masks": ones} if algo == "maskable-ppo" else {}
    got, _ = model.predict(obs, deterministic=True, **kwargs)
    np.testing.assert_array_equal(got, expected)
    fresh, _ = make_model(TrainSettings(out="unused", algo=algo, seed=5), adapter, stepped, Path("unused"))
    assert not all(
        np.array_equal(a.detach().numpy(), b.detach().numpy())
        for a, b in zip(fresh.policy.parameters(), model.policy.parameters(), strict=True)
    )
    wider = TrainSettings(out="unused", algo=algo, net_arch="32", init=args.init)
    with pytest.raises(ValueError, match="init: .*does not match --net-arch"):
        make_model(wider, adapter, stepped, Path("unused"))
    with pytest.raises(ValueError, match="init: file not found"):
        load_policy_weights(model, dagger_run / "missing.zip")


def test_cli_rejects_an_unknown_expert_and_an_expert_outside_dagger(tmp_path):
    result = _train("--algo", "dagger", "--expert", "oracle", "--timesteps", "10", "--out", str(tmp_path / "x"))
    assert result.returncode == 2 and "unknown controller 'oracle'" in result.stderr
    assert not (tmp_path / "x").exists()
    result = _train("--algo", "ppo", "--expert", "nominal", "--out", str(tmp_path / "y"))
    assert result.returncode == 2 and "expert: only --algo dagger" in result.stderr
