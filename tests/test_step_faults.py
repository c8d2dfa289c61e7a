"""A controller step that fails is recorded with its reason and every robot spins: controllers that raise or
return invalid motions, and learned policies whose weights or logits are not finite."""

import dataclasses
from importlib.metadata import EntryPoint

import numpy as np
import pytest

from swarm_env.evaluation.cli import main as swarm_eval
from swarm_env.evaluation.controller import Controller, Plan, build_settings
from swarm_env.evaluation.registry import CONTROLLERS
from swarm_env.evaluation.runner import FAILURES_LISTED, run_episode
from swarm_env.evaluation.sweep import EpisodeTask, read_lines, run_sweep
from swarm_env.parking_v0 import parallel_env
from swarm_env.scenario import load_scenario

# -- controllers that fail inside an episode ---------------------------------------------------


@dataclasses.dataclass(frozen=True)
class FaultySettings:
    """How the faulty controller fails.

    Attributes:
        fault: what it does at a failing step (a key of :data:`FAULTS`), or ``"none"``.
        every: it fails at the steps ``k`` with ``k % every == every - 1``.
    """

    fault: str = "none"
    every: int = 3


def _motions(n, dtype=np.int64):
    return np.ones((n, 1), dtype=dtype)  # motion 1: the thesis robot's backward arc


#: fault -> (the plan a failing step returns, or raises; the reason the record must give for it).
FAULTS = {
    "raises": (RuntimeError("solver died\n  at node 7"), "RuntimeError: solver died at node 7"),
    "shape": (
        lambda n: Plan(np.ones((n + 1, 1), dtype=np.int64), 0.0, "optimal"),
        "motions: expected shape (3, N_p), got (4, 1)",
    ),
    "flat": (lambda n: Plan(np.ones(n, dtype=np.int64), 0.0, "optimal"), "motions: expected shape (3, N_p), got (3,)"),
    "range": (lambda n: Plan(_motions(n) * 2, 0.0, "optimal"), "motions: robot 0: motion 2 is not in [0, 2)"),
    "negative": (lambda n: Plan(-_motions(n), 0.0, "feasible"), "motions: robot 0: motion -1 is not in [0, 2)"),
    "nan": (
        lambda n: Plan(np.full((n, 1), np.nan), 0.0, "optimal"),
        "motions: expected integer motion indices, got dtype float64, such as nan",
    ),
    "dtype": (
        lambda n: Plan(_motions(n, np.float64), 0.0, "optimal"),
        "motions: expected integer motion indices, got dtype float64, such as 1.0",
    ),
}  # fmt: skip


class Faulty(Controller):
    """Drives every robot on motion 1, and fails as its settings say at every ``every``-th step."""

    name = "faulty"
    settings_class = FaultySettings

    def __init__(self, scenario, **settings):
        super().__init__(scenario)
        self.settings = build_settings(FaultySettings, self.name, self.scenario, settings)
        self.calls = 0

    def reset(self):
        super().reset()
        self.calls = 0

    def plan(self, poses):
        self.calls += 1
        if self.settings.fault != "none" and self.calls % self.settings.every == 0:
            fault = FAULTS[self.settings.fault][0]
            if isinstance(fault, Exception):
                raise fault
            return fault(len(poses))
        return Plan(_motions(len(poses)), 0.0, "optimal")


@pytest.fixture
def faulty(monkeypatch):
    """``faulty`` registered as a controller in this process (the serial sweep builds it by name)."""
    point = EntryPoint("faulty", f"{__name__}:Faulty", "swarm_env.controllers")
    monkeypatch.setitem(CONTROLLERS.points, "faulty", [point])
    monkeypatch.setitem(CONTROLLERS._loaded, "faulty", Faulty)
    return "faulty"


def _spun_rollout(scenario, steps, failed):
    """Poses after ``steps`` steps of motion 1, with motion 0 (spin) at the steps in ``failed``: by hand, in the env."""
    env = parallel_env(scenario, collision="continue", max_steps=steps)
    env.reset(seed=0)
    for k in range(steps):
        env.step({agent: 0 if k in failed else 1 for agent in env.agents})
    return env.poses


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_a_failing_controller_step_is_recorded_with_its_reason_and_every_robot_spins(fault):
    scenario = load_scenario("thesis")
    steps, every = 12, 3
    episode = run_episode(Faulty(scenario, fault=fault, every=every), scenario, seed=0, max_steps=steps)
    record = episode.record
    failed = [k for k in range(steps) if k % every == every - 1]  # calls 3, 6, 9, 12 are steps 2, 5, 8, 11
    reason = FAULTS[fault][1]
    assert record["failures"] == {"count": 4, "steps": [{"step": k, "reason": reason} for k in failed]}
    assert record["errors"] == [reason] and record["fallbacks"] == 4
    assert record["statuses"] == {"optimal": 8, "error": 4} and record["steps"] == steps
    np.testing.assert_array_equal(episode.trajectory[-1], _spun_rollout(scenario, steps, set(failed)))
    keys = list(record)
    assert keys.index("errors") < keys.index("failures") < keys.index("step_solve_ms")


def test_an_episode_without_failures_has_no_failures_field_and_its_line_reads_as_before():
    scenario = load_scenario("thesis")
    record = run_episode(Faulty(scenario), scenario, seed=0, max_steps=12).record
    assert "failures" not in record and "errors" not in record
    assert list(record) == [
        "seed", "success", "steps", "parked_step", "final_distance", "collisions", "min_robot_clearance",
        "min_obstacle_clearance", "fallbacks", "solve_time_ms", "statuses", "constraint_violation_rate",
        "step_solve_ms",
    ]  # fmt: skip
    np.testing.assert_array_equal(
        run_episode(Faulty(scenario), scenario, seed=0, max_steps=12).trajectory[-1], _spun_rollout(scenario, 12, set())
    )


def test_failures_beyond_the_listed_ones_are_counted():
    scenario = load_scenario("thesis")
    record = run_episode(Faulty(scenario, fault="nan", every=1), scenario, seed=0, max_steps=25).record
    assert record["failures"]["count"] == 25 and len(record["failures"]["steps"]) == FAILURES_LISTED
    assert [f["step"] for f in record["failures"]["steps"]] == list(range(FAILURES_LISTED))
    assert record["fallbacks"] == 25 and record["statuses"] == {"error": 25}


def test_a_sweep_goes_on_past_failing_steps_and_records_them(faulty, tmp_path):
    results = tmp_path / "faulty.jsonl.gz"
    tasks = [
        EpisodeTask(faulty, "thesis", "thesis", seed, {"fault": fault}, {}, 9)
        for fault in ("raises", "none")
        for seed in (0, 1)
    ]
    lines = run_sweep(tasks, workers=1, results=results, show_progress=False)
    assert read_lines(results) == lines and len(lines) == 4
    assert [line["failures"]["count"] if "failures" in line else 0 for line in lines] == [3, 3, 0, 0]
    assert all(line["steps"] == 9 for line in lines)


# -- learned policies that output NaN ---------------------------------------------------------

POLICIES = {"ppo": "results/rl/model.zip", "maskable-ppo": "results/rl/maskable/model.zip"}


def _policy(name, path=None):
    pytest.importorskip("stable_baselines3")
    from train.policy import MaskablePPOController, PPOController

    cls = {"ppo": PPOController, "maskable-ppo": MaskablePPOController}[name]
    return cls(load_scenario("thesis"), path or POLICIES[name])


@pytest.mark.parametrize("name", sorted(POLICIES))
def test_a_policy_with_nan_weights_is_refused_when_it_loads_in_one_line(name, tmp_path, capsys):
    import torch

    controller = _policy(name)
    with torch.no_grad():
        controller.model.policy.action_net.weight[1, 3] = float("nan")
    path = tmp_path / "nan.zip"
    controller.model.save(path)
    with pytest.raises(
        ValueError, match=r"has a non-finite weight \(nan in action_net.weight\); the policy outputs NaN"
    ):
        _policy(name, path)
    assert swarm_eval(["--controller", f"{name}:{path}", "--max-steps", "2", "--workers", "1", "--no-progress"]) == 2
    assert capsys.readouterr().err == (
        f"swarm-eval: error: model: {str(path)!r} has a non-finite weight (nan in action_net.weight); "
        "the policy outputs NaN, retrain it\n"
    )


@pytest.mark.parametrize("name", sorted(POLICIES))
def test_a_policy_whose_logits_overflow_fails_its_steps_naming_itself_and_the_value(name, distribution_checks):
    import torch

    controller = _policy(name)
    with torch.no_grad():  # finite weights (float32 holds 3e38) whose products overflow: logits inf - inf = nan
        controller.model.policy.action_net.weight.fill_(3e38)
    scenario = controller.scenario
    episode = run_episode(controller, scenario, seed=0, max_steps=4)
    reason = (
        f"ValueError: {name}: {POLICIES[name]!r}: the policy's action logits of robots [0, 1, 2] are not finite "
        "(nan) at finite observations, from finite weights: they overflow"
    )
    assert episode.record["failures"] == {"count": 4, "steps": [{"step": k, "reason": reason} for k in range(4)]}
    np.testing.assert_array_equal(episode.trajectory[-1], _spun_rollout(scenario, 4, set(range(4))))
