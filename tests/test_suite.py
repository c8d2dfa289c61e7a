"""The scenario suite: every built-in scenario runs with every controller through swarm-eval."""

import json

import pytest

from swarm_env import builtin_scenarios, load_scenario
from swarm_env.evaluation.cli import main as swarm_eval
from swarm_env.evaluation.registry import controller_class, controller_names

SUITE = [*builtin_scenarios(), "random:N=4,obstacles=2,seed=3"]


def test_the_suite_holds_the_five_built_in_scenarios_each_described():
    names = builtin_scenarios()
    assert {"thesis", "swap", "gap", "crowd", "three_motions"} <= set(names)
    assert load_scenario("crowd").n_robots >= 6
    assert load_scenario("three_motions").robot.n_motions > 2
    for name in names:
        assert load_scenario(name).description, f"{name} has no description"


@pytest.mark.parametrize("controller", [n for n in controller_names() if controller_class(n).argument is None])
@pytest.mark.parametrize("scenario", SUITE)
def test_every_controller_runs_on_every_scenario(tmp_path, scenario, controller):
    out = tmp_path / "run.json"
    code = swarm_eval(
        ["--controller", controller, "--scenario", scenario, "--max-steps", "12", "--json", str(out), "--no-progress"]
    )
    assert code == 0
    data = json.loads(out.read_text())
    episode = data["episodes"][0]
    assert data["controller"] == controller and episode["steps"] == 12
    assert episode["solve_time_ms"]["median"] is not None
    assert len(episode["final_distance"]) == load_scenario(scenario).n_robots
