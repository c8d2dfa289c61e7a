"""navground's behaviours as controllers (baselines.peers) and the continuous reference (baselines.peers_continuous)."""

import importlib
import importlib.util
import json
import math
import sys

import numpy as np
import pytest

from swarm_env.evaluation.registry import make_controller, wrap
from swarm_env.evaluation.runner import run_episode
from swarm_env.evaluation.sweep import EpisodeTask, LineWriter, read_lines, run_task
from swarm_env.scenario import scenario_from_dict

HAVE_NAVGROUND = importlib.util.find_spec("navground") is not None
needs_navground = pytest.mark.skipif(not HAVE_NAVGROUND, reason="navground missing: pip install -e '.[peers]'")
if HAVE_NAVGROUND:
    from baselines.peers import BEHAVIOURS, PeerSettings, presentation_sign, snap
    from baselines.peers_continuous import CONTINUOUS, run_continuous_episode, run_continuous_task
PEERS = ["hl", "hrvo", "orca", "social-force"]

# The thesis robot's backward arc after one step from the origin, heading 0, eq. (8) by hand:
# v = -0.17 m/s, omega = -0.2 (1 - 0.7) / 0.105 = -0.571429 rad/s, T = 0.1 s.
_V, _W, _T = -0.17, -0.06 / 0.105, 0.1
ARC = np.array([_V * math.sin(_T * _W) / _W, _V * (1 - math.cos(_T * _W)) / _W])
# A command straight backwards at speed |v| reaches (v T, 0): it is as near the arc's end as the
# spin's (the origin) when v T = |ARC|^2 / (2 ARC_x).
THRESHOLD = float(ARC @ ARC / (2 * ARC[0]) / _T)


def test_hand_values_of_the_arc():
    assert ARC[0] == pytest.approx(-0.016991, abs=1e-6)
    assert ARC[1] == pytest.approx(0.000486, abs=1e-6)
    assert THRESHOLD == pytest.approx(-0.08497, abs=1e-4)


@needs_navground
@pytest.mark.parametrize(
    ("v", "omega", "motion"),
    [
        (-0.17, 0.0, 1),  # the arc's own speed: the arc
        (THRESHOLD - 5e-4, 0.0, 1),  # just faster than the threshold backwards: the arc
        (THRESHOLD + 5e-4, 0.0, 0),  # just slower: spin
        (0.0, 0.0, 0),  # no command: spin
        (0.0, 3.0, 0),  # turn on the spot the other way: spin (heading is not compared)
        (0.1, 0.0, 0),  # forwards, which no motion does: spin is nearer than the backward arc
    ],
)
def test_snap_picks_the_motion_nearest_the_commands_position(thesis, v, omega, motion):
    motions, error = snap(np.zeros((1, 3)), np.array([[v, omega]]), thesis)
    assert motions.tolist() == [motion]
    target = np.array([v * _T, 0.0]) if omega == 0 else np.zeros(2)
    expected = np.linalg.norm((ARC if motion == 1 else np.zeros(2)) - target)
    if omega == 0:
        assert error[0] == pytest.approx(expected, abs=1e-12)


def _with_motions(scenario, motions):
    raw = scenario.to_dict()
    raw["robot"]["motions"] = motions
    return scenario_from_dict(raw)


@needs_navground
def test_snap_ties_go_to_the_spin(thesis):
    # Two spins, opposite ways: a command that does not move ties in position, and spinning
    # (motion 0) wins whichever way the command turns.
    twin = _with_motions(thesis, [[1.0, -1.0], [-1.0, 1.0], [-0.7, -1.0]])
    for omega in (-3.8, 0.0, 3.8):
        motions, error = snap(np.zeros((1, 3)), np.array([[0.0, omega]]), twin)
        assert motions.tolist() == [0] and error[0] == 0.0


@needs_navground
def test_presentation_follows_the_fastest_motion(thesis):
    assert presentation_sign(thesis) == -1.0  # the thesis robot's only moving motion runs backwards
    assert presentation_sign(_with_motions(thesis, [[1.0, -1.0], [0.7, 1.0]])) == 1.0


@needs_navground
@pytest.mark.parametrize(
    ("field", "value"),
    [("sensing_horizon", 0.0), ("safety_margin", -0.1), ("optimal_speed", -1.0), ("target_tolerance", 0.0)],
)
def test_settings_reject_bad_values_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        PeerSettings(**{field: value})


def test_without_navground_the_module_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "navground", None)
    monkeypatch.setitem(sys.modules, "navground.core", None)
    monkeypatch.delitem(sys.modules, "baselines.peers", raising=False)
    with pytest.raises(ValueError, match=r"pip install -e '\.\[peers\]'"):
        importlib.import_module("baselines.peers")


@needs_navground
def test_relaxation_time_only_where_the_behaviour_has_one(thesis):
    make_controller("hl", thesis, relaxation_time=0.2)
    with pytest.raises(ValueError, match="relaxation_time"):
        make_controller("orca", thesis, relaxation_time=0.2)


@needs_navground
@pytest.mark.parametrize("name", PEERS)
def test_a_lone_robot_reaches_its_goal_snapped_and_continuous(make_scenario, name):
    scenario = make_scenario([[0.0, 0.0, 0.0]], [[1.0, 0.6]], max_steps=400)
    # No motion covers more than a_1 T = 0.017 m a step: a lower bound on the parked step.
    fastest = math.ceil((math.hypot(1.0, 0.6) - scenario.goal_tolerance) / (0.17 * scenario.dt))
    snapped = run_episode(make_controller(name, scenario), scenario, 0).record
    continuous, trajectory = run_continuous_episode(BEHAVIOURS[name], scenario, PeerSettings(), 0)
    for record in (snapped, continuous):
        assert record["success"] and record["collisions"] == 0
        assert record["parked_step"] >= fastest
        assert record["final_distance"][0] <= scenario.goal_tolerance
    assert snapped["snap_error"] > 0
    # The continuous commands stay within the wheel limits: no step longer than v_max T.
    steps = np.linalg.norm(np.diff(trajectory[:, 0, :2], axis=0), axis=1)
    assert steps.max() <= scenario.robot.v_max * scenario.dt + 1e-9


def _head_on(make_scenario):
    return make_scenario(
        [[-0.8, 0.0, 0.0], [0.8, 0.0, math.pi]], [[0.8, 0.0], [-0.8, 0.0]], name="head_on", max_steps=600
    )


@needs_navground
@pytest.mark.slow
@pytest.mark.parametrize("name", ["orca", "hrvo"])
def test_reciprocal_avoidance_swaps_two_robots_head_on(make_scenario, name):
    scenario = _head_on(make_scenario)
    record = run_episode(make_controller(name, scenario), scenario, 0).record
    assert record["success"] and record["collisions"] == 0
    assert record["min_robot_clearance"] > 0


@needs_navground
@pytest.mark.slow
@pytest.mark.parametrize("name", PEERS)
def test_behind_the_shield_two_robots_head_on_never_collide(make_scenario, name):
    scenario = _head_on(make_scenario)
    record = run_episode(wrap(make_controller(name, scenario), "shield"), scenario, 0).record
    assert record["collisions"] == 0 and record["min_robot_clearance"] >= 0


@needs_navground
def test_continuous_lines_live_beside_the_evaluators(tmp_path):
    task = EpisodeTask("orca", "thesis", "thesis", 0, max_steps=30)
    snapped, continuous = run_task(task), run_continuous_task(task)
    assert snapped["key"] != continuous["key"] and continuous["actuation"] == CONTINUOUS
    assert set(snapped) - set(continuous) == {"snap_error"}
    path = tmp_path / "lines.jsonl.gz"
    with LineWriter(path) as writer:
        writer.write(snapped)
        writer.write(continuous)
    assert [line["key"] for line in read_lines(path)] == [snapped["key"], continuous["key"]]
    with pytest.raises(ValueError, match="wrapper"):
        run_continuous_task(EpisodeTask("orca", "thesis", "thesis", 0, wrapper="shield"))


@needs_navground
def test_swarm_peers_runs_three_actuations_and_resumes(tmp_path, capsys):
    from baselines.experiments.peers import main as swarm_peers

    out = tmp_path / "peers"
    args = ["--out", str(out), "--scenario", "random:N=3,obstacles=1,seed=0..1", "--controllers", "orca,hl"]
    args += ["--max-steps", "5", "--quiet"]
    assert swarm_peers(args) == 0
    lines = read_lines(out / "custom0.jsonl.gz")
    # 2 layouts x 2 peers x 3 actuations, each episode 5 steps long
    assert len(lines) == 12 and {line["steps"] for line in lines} == {5}
    assert sorted(line.get("actuation", line["wrapper"] or "motions") for line in lines) == sorted(
        ["motions", "shield", "continuous"] * 4
    )
    report = (out / "peers.md").read_text()
    assert report.count("| orca |") == 3 and report.count("| hl |") == 3
    assert swarm_peers(args) == 2  # lines there and no --resume: refused
    assert "--resume" in capsys.readouterr().err
    assert swarm_peers([*args, "--resume"]) == 0
    runs = [json.loads(text) for text in (out / "runs.jsonl").read_text().splitlines()]
    assert [run["conditions"]["custom0"]["episodes_run"] for run in runs] == [12, 0]


@needs_navground
def test_the_continuous_loop_steps_as_the_env_does_under_disturbance(thesis, monkeypatch):
    # Commands equal to motion 1 for every robot: the continuous reference must then give the
    # env's own trajectory under the same seed (same dynamics, same disturbance draws).
    from baselines.peers import NavgroundTeam
    from swarm_env.parking_v0 import parallel_env

    scenario = thesis.with_overrides(disturbance="multiplicative", distribution="bounded", magnitude=0.4)
    arc = np.array([scenario.robot.v[1], scenario.robot.omega[1]])
    monkeypatch.setattr(NavgroundTeam, "commands", lambda self, poses: np.tile(arc, (len(poses), 1)))
    _, trajectory = run_continuous_episode("ORCA", scenario, PeerSettings(), seed=3, max_steps=150)
    env = parallel_env(scenario, collision="continue", max_steps=150)
    env.reset(seed=3)
    poses = [env.poses]
    while env.agents:
        env.step({agent: 1 for agent in env.agents})
        poses.append(env.poses)
    np.testing.assert_allclose(trajectory, np.stack(poses), rtol=0, atol=1e-12)
