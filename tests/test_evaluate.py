"""The closed-loop runner, its metrics and the swarm-eval command."""

import importlib.util
import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import build_scenario

from baselines.greedy import GreedyController
from swarm_env import load_scenario
from swarm_env.dynamics import step, wrap_angle
from swarm_env.evaluation.cli import main as swarm_eval
from swarm_env.evaluation.controller import Controller, Metric, Plan
from swarm_env.evaluation.plots import animate_episode, plot_episode
from swarm_env.evaluation.runner import constraint_violations, evaluate, run_episode
from swarm_env.geometry import face_normals, min_clearances, polygon_vertices

REQUIRED_EPISODE_KEYS = {
    "seed",
    "success",
    "steps",
    "parked_step",
    "final_distance",
    "collisions",
    "min_robot_clearance",
    "min_obstacle_clearance",
    "fallbacks",
    "solve_time_ms",
}
REQUIRED_SUMMARY_KEYS = {
    "episodes",
    "success_rate",
    "collision_rate",
    "median_parked_step",
    "solve_time_ms_median",
    "solve_time_ms_p95",
}


def _lone_robot(goal=(0.4, 0.3), obstacles=()):
    return build_scenario([(0.0, 0.0, 0.0)], [goal], obstacles, name="lone", max_steps=400)


def test_greedy_parks_a_lone_robot_and_the_record_matches_the_trajectory():
    scenario = _lone_robot()
    result, runs = evaluate(GreedyController(scenario), scenario, episodes=1, show_progress=False)
    record = result["episodes"][0]
    assert REQUIRED_EPISODE_KEYS <= set(record) and REQUIRED_SUMMARY_KEYS <= set(result["summary"])
    assert result["schema"] == "swarm-eval/1" and result["controller"] == "greedy"
    assert record["success"] and record["parked_step"] == record["steps"]
    traj = runs[0].trajectory
    assert traj.shape == (record["steps"] + 1, 1, 3)
    # the trajectory is the exact step of eq. (8) under the recorded motions: replay it
    dist = np.linalg.norm(traj[-1, 0, :2] - scenario.goals[0])
    assert dist <= scenario.goal_tolerance
    assert record["final_distance"][0] == pytest.approx(dist, abs=1e-4)
    for t in range(len(traj) - 1):
        moved = [step(traj[t], scenario.robot.v[m], scenario.robot.omega[m], scenario.dt) for m in range(2)]
        assert any(
            np.array_equal(traj[t + 1, :, :2], p[:, :2]) and np.allclose(wrap_angle(traj[t + 1, :, 2] - p[:, 2]), 0)
            for p in moved
        )


def test_clearances_and_collisions_are_measured_on_the_true_geometry():
    # an obstacle centred on the greedy path (its pose at step 30 without the obstacle): the
    # collision-unaware law takes the same path and drives through it
    scenario = _lone_robot(goal=(0.8, 0.0), obstacles=[((0.338, 0.195), 0.05)])
    result, runs = evaluate(GreedyController(scenario), scenario, show_progress=False)
    record = result["episodes"][0]
    traj = runs[0].trajectory
    _, obstacle = min_clearances(traj[1:, :, :2], scenario.obstacle_centers, scenario.obstacle_radii, 0.055)
    assert record["min_obstacle_clearance"] == pytest.approx(obstacle.min(), abs=1e-4)
    assert record["collisions"] == int((obstacle < 0).any(axis=1).sum())
    assert record["min_robot_clearance"] is None  # one robot: no pair
    # the law does drive through the obstacle: collision steps are counted and the episode fails
    assert record["collisions"] > 0 and record["min_obstacle_clearance"] < 0
    assert not record["success"]


class _Exploding(Controller):
    name = "exploding"
    settings_class = object

    def plan(self, poses):
        raise RuntimeError("solver died")


class _Infeasible(Controller):
    name = "infeasible"
    settings_class = object

    def plan(self, poses):
        return Plan(np.ones((len(poses), 3), dtype=np.int64), float("nan"), "infeasible")


@pytest.mark.parametrize("cls", [_Exploding, _Infeasible])
def test_failures_fall_back_to_spinning_and_are_counted(cls):
    scenario = load_scenario("thesis").with_overrides(disturbance="multiplicative", max_steps=30)
    episode = run_episode(cls(scenario), scenario, seed=0)
    assert episode.record["fallbacks"] == 30
    # spinning under multiplicative disturbance never displaces a robot
    np.testing.assert_array_equal(episode.trajectory[-1][:, :2], scenario.starts[:, :2])
    if cls is _Exploding:
        assert episode.record["errors"] == ["RuntimeError: solver died"]


def test_constraint_violation_is_the_polytope_event():
    scenario = load_scenario("thesis")
    c = scenario.obstacle_centers[0]
    # inside the octagon's corner region but outside the disc: a violation of eq. (10) only
    corner = c + 0.205 / np.cos(np.pi / 8) * 0.99 * np.array([np.cos(np.pi / 8), np.sin(np.pi / 8)])
    far = np.array([-2.0, 1.5])
    far2 = np.array([1.5, -2.0])
    flags = constraint_violations(np.array([corner, far, far2]), scenario, faces=8)
    assert flags.tolist() == [True, False, False]
    assert np.linalg.norm(corner - c) > 0.205


def test_swarm_eval_writes_the_json_of_spec_section_6(tmp_path, capsys):
    out = tmp_path / "greedy.json"
    code = swarm_eval(["--controller", "greedy", "--scenario", "thesis", "--max-steps", "40", "--json", str(out)])
    assert code == 0
    data = json.loads(out.read_text())
    assert data["schema"] == "swarm-eval/1" and data["scenario"] == "thesis"
    assert data["disturbance"]["kind"] == "none" and len(data["episodes"]) == 1
    assert data["episodes"][0]["steps"] == 40
    assert "| greedy |" in capsys.readouterr().out


def test_swarm_eval_reports_bad_input_clearly(capsys):
    assert swarm_eval(["--controller", "lqr"]) == 2
    assert "unknown controller 'lqr'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:
        swarm_eval(["--controller", "greedy", "--horizon", "5"])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert "--horizon: 'greedy' has no setting 'horizon' (it is a setting of " in err
    assert "nominal, robust, stochastic, tube" in err
    assert swarm_eval(["--controller", "greedy", "--scenario", "nowhere"]) == 2
    assert swarm_eval(["--controller", "greedy", "--magnitude", "-1", "--disturbance", "additive"]) == 2
    assert "disturbance.magnitude" in capsys.readouterr().err
    assert swarm_eval(["--controller", "greedy", "--episodes", "0"]) == 2
    assert "episodes" in capsys.readouterr().err


def test_swarm_eval_console_script_runs_as_a_user_would(tmp_path):
    plot = tmp_path / "fig.png"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarm_env.evaluation.cli",
            "--controller",
            "greedy",
            "--episodes",
            "2",
            "--disturbance",
            "additive",
            "--distribution",
            "gaussian",
            "--magnitude",
            "0.05",
            "--max-steps",
            "30",
            "--plot",
            str(plot),
        ],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert plot.stat().st_size > 10_000
    assert "Warning" not in proc.stderr


def test_controller_lists_expand_all_once_in_order():
    from swarm_env.evaluation.cli import _controller_names

    # every registered controller that takes no argument (ppo:PATH and the other loaders are not in 'all')
    ours = ["cbf", "distributed", "greedy", "nominal", "random", "robust", "stochastic", "tube"]
    if importlib.util.find_spec("navground"):  # the peers extra adds navground's behaviours
        ours = sorted([*ours, "hl", "hrvo", "orca", "social-force"])
    assert _controller_names("all") == ours
    assert _controller_names("tube,all,ppo:run/model.zip") == ["tube"] + ours[:-1] + ["ppo:run/model.zip"]
    with pytest.raises(ValueError, match="controller"):
        _controller_names(",")


def test_swarm_eval_all_prints_one_row_per_controller(tmp_path, capsys):
    out = tmp_path / "all.json"
    assert swarm_eval(["--controller", "greedy,nominal", "--max-steps", "5", "--json", str(out), "--no-progress"]) == 0
    data = json.loads(out.read_text())
    assert data["schema"] == "swarm-eval-all/1"
    assert [r["controller"] for r in data["results"]] == ["greedy", "nominal"]
    table = capsys.readouterr().out
    assert "| greedy |" in table and "| nominal |" in table


class _Reporting(Controller):
    """Spins, reporting step ``t``'s value ``v_t = (3, 1, 4, 1, 5, ...)[t]`` under every reduction."""

    name = "reporting"
    settings_class = object
    faces = 5
    VALUES = (3, 1, 4, 1, 5, 9, 2, 6)

    def reset(self):
        super().reset()
        self.t = 0

    def plan(self, poses):
        v = self.VALUES[self.t]
        self.t += 1
        metrics = {name: Metric(v, name, digits=None) for name in ("sum", "max", "min", "last", "rate")}
        info = {"metrics": {f"v_{k}": m for k, m in metrics.items()}, "overlays": {"references": poses[:, :2] + 0.1}}
        return Plan(np.zeros((len(poses), 1), dtype=np.int64), 0.0, "optimal", info=info)


def test_a_controllers_metrics_are_reduced_by_name_and_its_overlays_kept_per_step(tmp_path):
    scenario = load_scenario("thesis")
    steps = len(_Reporting.VALUES)
    episode = run_episode(_Reporting(scenario), scenario, seed=0, max_steps=steps)
    record, values = episode.record, _Reporting.VALUES
    assert [k for k in record if k.startswith("v_")] == ["v_sum", "v_max", "v_min", "v_last", "v_rate"]
    assert (record["v_sum"], record["v_max"], record["v_min"], record["v_last"]) == (31, 9, 1, 6)
    assert record["v_rate"] == sum(values) / (steps * scenario.n_robots)
    assert len(episode.overlays) == steps
    np.testing.assert_array_equal(episode.overlays[0]["references"], scenario.starts[:, :2] + 0.1)
    assert plot_episode(episode, scenario, tmp_path / "e.png").stat().st_size > 0
    assert animate_episode(episode, scenario, tmp_path / "e.gif", frames=3).stat().st_size > 0


def test_constraint_violations_are_counted_against_the_controllers_faces():
    # the lone robot sits inside a corner of the pentagon around the obstacle, outside its octagon
    rho = 0.05 + 0.055
    corner = polygon_vertices(np.zeros(2), rho, face_normals(5))[0]
    assert rho / np.cos(np.pi / 8) < 0.93 * np.linalg.norm(corner) < rho / np.cos(np.pi / 5)
    scenario = _lone_robot(goal=(0.8, 0.0), obstacles=[(tuple(-0.93 * corner), 0.05)])

    class Octagons(_Reporting):
        faces = 8

    records = {
        cls.faces: run_episode(cls(scenario), scenario, seed=0, max_steps=4).record for cls in (_Reporting, Octagons)
    }
    assert records[5]["constraint_violation_rate"] == 1.0 and records[8]["constraint_violation_rate"] == 0.0
    assert records[5]["collisions"] == 0


def test_a_metric_is_checked_where_it_is_made_and_where_it_is_merged(tmp_path):
    with pytest.raises(
        ValueError, match=r"^reduce: expected one of \('sum', 'max', 'min', 'last', 'rate'\), got 'mean'$"
    ):
        Metric(1.0, "mean")
    with pytest.raises(ValueError, match=r"^digits: expected a non-negative integer or None, got -1$"):
        Metric(1.0, digits=-1)
    scenario = load_scenario("thesis")

    class Clashing(_Reporting):
        def plan(self, poses):
            plan = super().plan(poses)
            plan.info["metrics"] = {"steps": Metric(1.0)}
            return plan

    with pytest.raises(ValueError, match="metrics: 'steps' is a field of every record"):
        run_episode(Clashing(scenario), scenario, seed=0, max_steps=2)

    class Untyped(_Reporting):
        def plan(self, poses):
            plan = super().plan(poses)
            plan.info["metrics"] = {"raw": 1.0}
            return plan

    with pytest.raises(ValueError, match="metrics: 'raw': expected a Metric, got float"):
        run_episode(Untyped(scenario), scenario, seed=0, max_steps=2)

    class Scribbling(_Reporting):
        def plan(self, poses):
            plan = super().plan(poses)
            plan.info["overlays"] = {"scribble": poses}
            return plan

    episode = run_episode(Scribbling(scenario), scenario, seed=0, max_steps=2)
    with pytest.raises(ValueError, match=r"overlays: 'scribble' is not something draw_scene draws"):
        plot_episode(episode, scenario, tmp_path / "e.png")
