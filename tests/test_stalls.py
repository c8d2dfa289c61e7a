"""The stall classifier (train.stalls) on hand-built trajectories; the stall-start episodes of train.stall_dagger."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from swarm_env.scenario import load_scenario
from train.curriculum import Curriculum
from train.stalls import (
    ARC,
    MARGIN,
    path_blocker,
    reproduced,
    stalled_scenario,
    unparked_robots,
    window_displacement,
)

#: The seed's robot and step on a hand-placed team of three, one obstacle.
BASE = load_scenario("random:N=3,obstacles=1,seed=0")


def layout(starts, goals, centres=((5.0, 5.0),), radii=(0.1,)):
    """``BASE`` with the given starts ``(x, y, heading)``, goals and obstacles."""
    return dataclasses.replace(
        BASE,
        starts=np.array(starts, dtype=float),
        goals=np.array(goals, dtype=float),
        obstacle_centers=np.array(centres, dtype=float).reshape(-1, 2),
        obstacle_radii=np.array(radii, dtype=float),
    )


def test_window_displacement_is_zero_for_a_spin_and_the_farthest_position_otherwise():
    steps = 10
    trajectory = np.zeros((steps + 1, 2, 3))
    trajectory[:, 0, 2] = 0.38 * np.arange(steps + 1)  # robot 0 spins in place at (0, 0)
    trajectory[:, 1, 0] = 0.01 * np.arange(steps + 1)  # robot 1 drives 1 cm per step along x
    assert window_displacement(trajectory, 4).tolist() == pytest.approx([0.0, 0.04])
    assert window_displacement(trajectory, 100).tolist() == pytest.approx([0.0, 0.10])  # the whole episode
    with pytest.raises(ValueError, match="window"):
        window_displacement(trajectory, 0)


def test_path_blocker_finds_the_first_thing_along_the_segment():
    scenario = layout([(0, 0, 0), (1, 0.2, 0), (3, 3, 0)], [(2, 0), (1, 0.2), (3, 3.5)], centres=[(0.5, -0.3)])
    positions = scenario.starts[:, :2]
    parked = np.array([False, True, False])
    # The obstacle's centre lies 0.3 m off the path, within R_obs + R_rob + margin = 0.1 + 0.055 + 0.3, and comes
    # first (0.5 m along); without it the parked robot 0.2 m off the path at 1 m along, within 2 R_rob + margin.
    assert path_blocker(0, positions, scenario.goals, parked, scenario) == ("obstacle", 0, 0.5)
    far = layout(scenario.starts, scenario.goals, centres=[(0.5, -1.0)])
    assert path_blocker(0, positions, far.goals, parked, far) == ("parked robot", 1, 1.0)
    assert path_blocker(0, positions, far.goals, np.zeros(3, bool), far) == ("unparked robot", 1, 1.0)
    # 0.2 m off the path is outside a margin of 0.05 (2 R_rob + 0.05 = 0.16): nothing holds it.
    assert path_blocker(0, positions, far.goals, parked, far, margin=0.05) == ("nothing", None, None)
    # Beyond the goal the closest point is the goal itself: a robot 0.3 m past it is next to the goal.
    past = layout([(0, 0, 0), (2.3, 0, 0), (3, 3, 0)], far.goals, centres=[(0.5, -1.0)])
    assert path_blocker(0, past.starts[:, :2], past.goals, parked, past) == ("parked robot", 1, 2.0)


def test_unparked_robots_classifies_a_hand_built_trajectory():
    r_rob = BASE.robot.radius
    # Robot 0 parked on its goal; robot 1 spins 1 m from its goal with an obstacle touching its back
    # (the arc drives backwards: v < 0); robot 2 drives towards its goal in the open.
    behind = (2.0 - r_rob - 0.1 - 0.002, 0.0)  # obstacle of radius 0.1, 2 mm behind robot 1
    scenario = layout([(0, 0, 0), (2, 0, 0), (0, 3, 0)], [(0, 0), (3, 0), (2, 3)], centres=[behind])
    steps = 400
    trajectory = np.repeat(scenario.starts[None], steps + 1, axis=0)
    trajectory[:, 1, 2] = 0.38 * np.arange(steps + 1)[::-1]  # spinning, heading 0 at the end: its arc backs into it
    trajectory[:, 2, 0] = np.linspace(0.0, 1.0, steps + 1)
    robots = unparked_robots(trajectory, scenario, window=300)
    assert [r["robot"] for r in robots] == [1, 2]
    frozen, moving = robots
    assert frozen["state"] == "frozen" and frozen["displacement"] == 0.0 and frozen["distance"] == 1.0
    # The obstacle lies behind the start, 0.157 m from it: next to the path (within 0.1 + 0.055 + 0.3), at 0 m along.
    assert frozen["arc_masked"] and (frozen["blocker"], frozen["blocker_index"], frozen["blocker_along"]) == (
        "obstacle",
        0,
        0.0,
    )
    assert moving["state"] == "moving" and moving["displacement"] == pytest.approx(0.75, abs=1e-3)
    assert not moving["arc_masked"] and moving["distance"] == pytest.approx(1.0)
    assert moving["blocker"] == "nothing" and ARC == 1 and MARGIN == 0.3


def test_stalled_scenario_keeps_the_task_and_replaces_the_starts():
    poses = BASE.starts + np.array([0.1, -0.2, 0.3])
    stalled = stalled_scenario(BASE, poses)
    assert np.array_equal(stalled.starts, poses) and stalled.name == f"{BASE.name}@stalled"
    assert np.array_equal(stalled.goals, BASE.goals) and stalled.max_steps == BASE.max_steps
    assert np.array_equal(stalled.obstacle_centers, BASE.obstacle_centers)


def test_reproduced_needs_success_steps_and_every_final_distance():
    line = {"success": False, "steps": 1500, "final_distance": [0.01, 1.2], "seed": 0}
    assert reproduced(dict(line), line)
    assert not reproduced({**line, "final_distance": [0.01, 1.21]}, line)
    assert not reproduced({**line, "steps": 1499}, line)


def test_stall_starts_draws_stalls_at_its_probability_and_the_curriculum_otherwise():
    from train.stall_dagger import StallStarts

    stall = stalled_scenario(BASE, BASE.starts)
    curriculum = Curriculum()
    always = StallStarts((stall,), 1.0, curriculum)
    assert all(always.draw(np.random.default_rng(k)) == (stall, "none") for k in range(5))
    never, mine = StallStarts((stall,), 0.0, curriculum), np.random.default_rng(3)
    drawn, expected = never.draw(mine), curriculum.draw(np.random.default_rng(3))
    assert drawn[0].name == expected[0].name and drawn[1] == expected[1]
    share = np.mean([StallStarts((stall,), 0.3, curriculum).draw(mine)[0] is stall for _ in range(2000)])
    assert share == pytest.approx(0.3, abs=0.04)  # 4 standard errors of 2,000 draws
    with pytest.raises(ValueError, match="probability"):
        StallStarts((stall,), 1.5, curriculum)
    with pytest.raises(ValueError, match="stalls"):
        StallStarts((), 0.5, curriculum)


def test_report_counts_robots_blockers_labels_and_recovery_of_hand_built_records():
    from swarm_env.evaluation.stats import format_rate
    from train.stalls_report import label_table, recovery_table, robot_table

    def robot(i, state, blocker, masked):
        return {"robot": i, "state": state, "blocker": blocker, "arc_masked": masked}

    def labels(i, allowed, arcs, taught, p):
        return {"robot": i, "states": 300, "arc_allowed": allowed, "expert_arc": arcs, "expert_arc_allowed": taught,
                "policy_arc": 0, "policy_p_arc_at_expert_arc": p, "policy_p_arc_max": p}  # fmt: skip

    records = {
        "p": [
            {"reproduced": True,
             "unparked": [robot(1, "frozen", "parked robot", True), robot(4, "moving", "nothing", False)],
             "labels": {"x": [labels(1, 100, 25, 10, 0.02), labels(4, 300, 0, 0, None)]},
             "recovery": {"x": {"success": True, "steps": 120, "stalled_parked": 2}}},
            {"reproduced": False, "unparked": [robot(0, "frozen", "obstacle", False)],
             "labels": {"x": [labels(0, 200, 50, 30, 0.06)]},
             "recovery": {"x": {"success": False, "steps": 1500, "stalled_parked": 0}}},
        ]
    }  # fmt: skip
    row = robot_table(records)[2]
    assert row.startswith(f"| p | 1 / 2 | 3 (1-2) | {format_rate(2, 3)} | 1 / 0 / 1 / 0 | 0 / 0 / 0 / 1 |")
    assert row.endswith(f"| {format_rate(1, 2)} |")
    # Frozen robots only (1 and 0): 600 states, 300 allowed, 75 arcs of which 35 masked, 40 allowed; P(arc)
    # weighted by the allowed arcs.
    cells = label_table(records, "x")[2].split(" | ")
    assert cells[1:5] == ["2", "600", format_rate(300, 600), format_rate(75, 600)]
    assert cells[5:8] == [format_rate(35, 75), format_rate(2, 2), "0"]
    assert float(cells[8]) == pytest.approx((10 * 0.02 + 30 * 0.06) / 40, abs=1e-4)
    assert recovery_table(records, "x")[2] == f"| p | {format_rate(1, 2)} | {format_rate(2, 3)} | 120 |"


def test_stall_dagger_harvests_training_seeds_and_retrains_bit_identically(tmp_path):
    pytest.importorskip("sb3_contrib")
    import torch
    from sb3_contrib import MaskablePPO

    from train.curriculum import HELD_OUT_SEED_BASE, TRAIN_SEED_LOW
    from train.policy import load_model
    from train.stall_dagger import main

    init = str(Path(__file__).parents[1] / "results/dagger_ft/seed2/model.zip")
    argv = ["--init", init, "--harvest-robots", "6", "--harvest-obstacles", "1", "--harvest-layouts", "2",
            "--harvest-max-steps", "30", "--rounds", "1", "--timesteps", "300", "--episode-steps", "30",
            "--slots", "2"]  # fmt: skip
    records = [main([*argv, "--out", str(tmp_path / name)]) for name in ("a", "b")]
    seeds = [int(h["scenario"].rsplit("seed=", 1)[1]) for h in records[0]["harvest"]["layouts"]]
    assert all(TRAIN_SEED_LOW <= s < HELD_OUT_SEED_BASE for s in seeds)  # never an evaluated layout
    assert records[0]["harvest"]["stalls"] == 2  # no team of 6 parks in 30 steps
    paths = (tmp_path / "a/model.zip", tmp_path / "b/model.zip", init)
    weights = [load_model(p, MaskablePPO).policy.state_dict() for p in paths]
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])
    assert any(not torch.equal(weights[0][k], weights[2][k]) for k in weights[0])  # the round moved the policy


def test_masked_expert_is_the_plain_closed_loop_where_no_mask_binds():
    from swarm_env.evaluation.registry import make_controller
    from swarm_env.evaluation.runner import run_episode
    from train.stalls_masked import masked_episode

    scenario = load_scenario("random:N=3,obstacles=0,seed=5")
    masked = masked_episode("distributed", scenario, 400)
    plain = run_episode(make_controller("distributed", scenario), scenario, 0, max_steps=400)
    assert masked["replaced"] == 0 and masked["success"] and plain.record["success"]
    assert masked["steps"] == plain.record["steps"]  # the same closed loop, step for step
    at_goals = stalled_scenario(scenario, np.column_stack([scenario.goals, np.zeros(3)]))
    assert masked_episode("distributed", at_goals, 10) == {
        "expert": "distributed", "success": True, "steps": 0, "parked": [True] * 3, "collided": False,
        "replaced": 0, "yielded": 0,
    }  # fmt: skip


def test_probe_scores_and_nearest_neighbour_on_hand_made_labels():
    from train.dagger import Labels
    from train.stalls_probe import allowed_arc_rows, nearest_labels, scores

    expert = np.array([1, 1, 0, 0, 1])
    predicted = np.array([1, 0, 1, 0, 0])
    assert scores(predicted, expert) == {
        "states": 5, "expert_arcs": 3, "predicted_arcs": 2, "both": 1, "recall": 0.3333, "precision": 0.5,
    }  # fmt: skip
    assert scores(np.zeros(2, int), np.zeros(2, int))["recall"] is None
    masks = np.array([[1, 1], [1, 0], [1, 1]], dtype=bool)
    labels = Labels(np.array([[0.0], [1.0], [2.0]], np.float32), masks, np.array([1, 0, 0]))
    kept = allowed_arc_rows(labels)
    assert kept.observations[:, 0].tolist() == [0.0, 2.0] and kept.motions.tolist() == [1, 0]
    test = Labels(np.array([[0.4], [1.4], [5.0]], np.float32), np.ones((3, 2), bool), np.zeros(3, np.int64))
    assert nearest_labels(kept, test, chunk=2).tolist() == [1, 0, 0]  # 0.4 -> 0.0; 1.4 -> 2.0; 5.0 -> 2.0
