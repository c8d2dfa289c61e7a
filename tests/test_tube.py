"""Tests of the tube MPC: DPP problem built once, the tube bound in closed loop, the thesis run."""

from __future__ import annotations

import dataclasses
import math

import cvxpy as cp
import numpy as np
import pytest

from baselines.experiments.reference_paths import ReferencePaths, reference_paths
from baselines.experiments.tube_diagnosis import robot_outcomes
from baselines.reachable import reachable_set
from baselines.tube import TubeMPC, TubeSettings
from swarm_env.dynamics import disturbed_step, draw_noise
from swarm_env.evaluation.controller import SAFE_MOTION
from swarm_env.evaluation.runner import run_episode
from swarm_env.scenario import load_scenario, random_scenario, scenario_from_dict

THESIS = load_scenario("thesis")


@pytest.fixture(scope="module")
def thesis_tube():
    return TubeMPC(THESIS)


def _motions(controller, poses):
    actions = controller.act(poses)
    return np.array([actions[a] for a in controller.agents])


def test_defaults_follow_spec(thesis_tube):
    s = thesis_tube.settings
    assert s.horizon == 20 and s.faces == 8 and s.carrot
    assert s.reference_rate == pytest.approx(0.4 * 0.1 * 0.17)
    assert s.disturbance_bound == pytest.approx(s.reference_rate)  # no disturbance: D_d = 0
    assert thesis_tube.tube_radius == reachable_set(THESIS, s.disturbance_bound).radius
    assert thesis_tube.name == "tube"


def test_problem_is_dpp_and_never_rebuilt(thesis_tube):
    controller = thesis_tube
    controller.reset()
    problem = controller.problem
    assert problem.is_dpp()
    poses = THESIS.starts.copy()
    _motions(controller, poses)
    compiled = problem._cache.param_prog
    assert compiled is not None
    for _ in range(3):
        _motions(controller, poses)
    assert controller.problem is problem
    # The parametrised program compiled at the first solve is reused, not recompiled.
    assert problem._cache.param_prog is compiled
    assert controller.last_plan.status == "optimal"
    refs = controller.last_plan.info["references"]
    assert refs.shape == (3, 21, 2) and controller.last_plan.motions.shape == (3, 1)


def test_rate_split_is_validated():
    with pytest.raises(ValueError, match="disturbance_bound"):
        TubeMPC(THESIS, reference_rate=0.0068, disturbance_bound=0.005)
    additive = THESIS.with_overrides(disturbance={"kind": "additive", "magnitude": 0.034})
    with pytest.raises(ValueError, match=r"D_p \+ D_d <= D_M"):
        TubeSettings(reference_rate=0.0068, disturbance_bound=0.0068).resolved(additive)
    assert TubeSettings(reference_rate=0.0034).resolved(additive).disturbance_bound == pytest.approx(0.0068)
    for bad in ({"horizon": 0}, {"faces": 2}, {"reference_rate": -1.0}, {"solver": "gurobi"}, {"carrot": 1}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            TubeSettings(**bad)
    with pytest.raises(ValueError, match="unknown setting"):
        TubeMPC(THESIS, horizon_length=3)


def test_failed_solves_spin_and_are_counted(monkeypatch):
    controller = TubeMPC(THESIS, horizon=5)

    def fail(*args, **kwargs):
        raise cp.error.SolverError("forced")

    monkeypatch.setattr(controller.problem, "solve", fail)
    before = controller.references.copy()
    actions = controller.act(THESIS.starts)
    assert set(actions.values()) == {SAFE_MOTION}
    assert controller.stats.fallbacks == 1
    monkeypatch.undo()
    _motions(controller, THESIS.starts)
    np.testing.assert_allclose(controller.references, before)  # the reference stayed put


def test_overlapping_initial_references_stay_feasible():
    # Random starts 0.3 m apart: far inside each other's inflated discs (2 (R_rob + R_M) ~ 1.14 m).
    scenario = random_scenario(n_robots=6, n_obstacles=2, seed=0)
    controller = TubeMPC(scenario, horizon=8)
    poses = scenario.starts.copy()
    v, omega = scenario.robot.v, scenario.robot.omega
    start_gap = np.linalg.norm(scenario.starts[:, None, :2] - scenario.starts[None, :, :2], axis=-1)
    for _ in range(15):
        motions = _motions(controller, poses)
        poses = disturbed_step(poses, v[motions], omega[motions], scenario.dt, scenario.disturbance, None)
    assert controller.stats.fallbacks == 0
    assert set(controller.stats.statuses) == {"optimal"}
    # References may not get deeper into each other's discs: pair gaps never shrink below
    # the smaller of the inflated radius and where they started (polytope faces, up to cos(pi/8)).
    gap = np.linalg.norm(controller.references[:, None] - controller.references[None], axis=-1)
    limit = np.minimum(start_gap, controller._pair_rho) * np.cos(np.pi / 8) - 1e-6
    off_diagonal = ~np.eye(scenario.n_robots, dtype=bool)
    assert np.all(gap[off_diagonal] >= limit[off_diagonal])


def _closed_loop_errors(controller, scenario, seed: int, steps: int, adversarial: bool) -> float:
    rng = np.random.default_rng(seed)
    controller.reset()
    poses = scenario.starts.copy()
    v, omega = scenario.robot.v, scenario.robot.omega
    worst = 0.0
    for _ in range(steps):
        motions = _motions(controller, poses)
        worst = max(worst, float(np.linalg.norm(poses[:, :2] - controller.references, axis=1).max()))
        noise = draw_noise(rng, (scenario.n_robots,), scenario.disturbance.distribution)
        if adversarial:
            # Push on the disc boundary, straight away from the reference.
            away = poses[:, :2] - controller.references
            away /= np.maximum(np.linalg.norm(away, axis=1, keepdims=True), 1e-12)
            noise[:, :2] = np.where(np.linalg.norm(away, axis=1, keepdims=True) > 0, away, [1.0, 0.0])
        poses = disturbed_step(poses, v[motions], omega[motions], scenario.dt, scenario.disturbance, noise)
    return max(worst, float(np.linalg.norm(poses[:, :2] - controller._reference, axis=1).max()))


@pytest.mark.slow
def test_robots_stay_in_their_tubes_under_bounded_additive_disturbance():
    # D_d = 0.034 m/s * 0.1 s = 0.0034, D_p = 0.0034: D_p + D_d = D_M = 0.0068.
    scenario = THESIS.with_overrides(disturbance={"kind": "additive", "distribution": "bounded", "magnitude": 0.034})
    controller = TubeMPC(scenario, reference_rate=0.0034)
    assert controller.settings.disturbance_bound == pytest.approx(0.0068)
    radius = controller.tube_radius
    for seed in range(20):
        worst = _closed_loop_errors(controller, scenario, seed, steps=150, adversarial=seed % 2 == 1)
        assert worst <= radius, f"seed {seed}: robot {worst:.4f} m from its reference > R_M = {radius:.4f} m"
        assert controller.stats.fallbacks == 0


@pytest.mark.slow
def test_thesis_tube_experiment_parks_all_robots_without_collision(thesis_tube):
    """Seed figure 6: no disturbance, D_p = 0.4 T a_1, robots inside their tubes."""
    record = run_episode(thesis_tube, THESIS, seed=0).record
    print(f"thesis tube: {record}")
    assert record["success"] and record["parked_step"] is not None
    assert record["min_robot_clearance"] > 0 and record["min_obstacle_clearance"] > 0
    assert record["max_reference_error"] <= thesis_tube.tube_radius
    assert record["fallbacks"] == 0


def test_no_bounded_tube_for_the_seeds_multiplicative_disturbance_is_a_clear_error():
    # D_p = 0.4 T a_1 plus D_d = 0.4 a_1 T gives D_M = 0.0136 m per step: no bounded reachable set.
    sc = load_scenario("thesis").with_overrides(disturbance="multiplicative", distribution="bounded", magnitude=0.4)
    expected = r"tube: .*0\.0136.*not bounded.*reference_rate 0\.0068.*D_d 0\.0068 <= disturbance_bound 0\.0136"
    with pytest.raises(ValueError, match=expected):
        TubeMPC(sc)


# --- whether a path of the references exists at R_M (baselines.experiments.reference_paths) ---------


def _layout(robots, obstacles, name="hand-made"):
    raw = THESIS.to_dict()
    raw.update(name=name, robots=robots, obstacles=[{"center": list(c), "radius": 0.15} for c in obstacles])
    return scenario_from_dict(raw, source=name)


def _ring(count=8, radius=1.0):
    angles = 2 * np.pi * np.arange(count) / count
    return [(radius * np.cos(a), radius * np.sin(a)) for a in angles]


# R_obs + R_rob = 0.205; neighbouring ring centres are 2 sin(pi / 8) = 0.7654 m apart, so the
# inflated discs close the ring exactly when R_M > sin(pi / 8) - 0.205 = 0.17768 m.
RING_CLOSES = math.sin(math.pi / 8) - 0.205


@pytest.mark.parametrize(("tube_radius", "closed"), [(RING_CLOSES - 0.002, False), (RING_CLOSES + 0.002, True)])
def test_a_ring_of_inflated_obstacles_around_the_goal_blocks_the_way_once_the_discs_touch(tube_radius, closed):
    scenario = _layout([{"start": [1.5, 1.5, 0.0], "goal": [0.0, 0.0]}], _ring())
    paths = reference_paths(scenario, tube_radius)
    assert paths.goal_depth == [pytest.approx(0.205 + tube_radius - 1.0, abs=1e-4)]
    assert paths.single_path == [not closed]
    assert paths.verdict == ("no path" if closed else "path")
    assert paths.witness is not closed
    if closed:
        assert paths.reasons == ["robot 0 alone has no path around the inflated obstacles"]


def test_open_arena_has_a_joint_path_that_needs_a_robot_to_step_aside():
    # The thesis robots without obstacles: robot 1 starts 0.1 m from robot 0's goal and robot 0
    # starts 1.0 m < 2 (R_rob + R_M) = 1.1376 m from robot 1's goal, so no order of start-to-goal
    # moves works; the witness needs robot 0 (or 1) to rest somewhere else first.
    scenario = _layout(THESIS.to_dict()["robots"], [])
    tube_radius = TubeMPC(THESIS, horizon=2).tube_radius
    pair = 2 * (THESIS.robot.radius + tube_radius)
    assert np.linalg.norm(THESIS.starts[0, :2] - THESIS.goals[1]) < pair
    assert np.linalg.norm(THESIS.starts[1, :2] - THESIS.goals[0]) < pair
    paths = reference_paths(scenario, tube_radius)
    assert paths.verdict == "path" and paths.witness and paths.goals_apart and paths.reasons == []


def test_goals_inside_obstacles_or_each_others_discs_mean_no_path():
    robots = [
        {"start": [-1.6, -1.6, 0.0], "goal": [0.0, 0.3]},  # 0.3 m from the obstacle at the origin
        {"start": [1.2, 1.4, 0.0], "goal": [1.2, -1.0]},
        {"start": [-1.6, 1.4, 0.0], "goal": [1.2, 0.0]},  # 1.0 m from robot 1's goal
    ]
    paths = reference_paths(_layout(robots, [(0.0, 0.0)]), 0.5)
    assert paths.goal_depth[0] == pytest.approx(0.705 - 0.3)
    # Its target is the nearest free point, 0.405 m from it: beyond the 0.05 m goal tolerance.
    assert paths.target_offset[0] == pytest.approx(0.405, abs=1e-3)
    assert not paths.goals_apart and paths.verdict == "no path" and not paths.witness
    assert paths.reasons == [
        "goal of robot 0 is 0.405 m inside an inflated obstacle (goal tolerance 0.05 m)",
        "goals of robots 1 and 2 are 1.000 m apart < 2 (R_rob + R_M) = 1.110 m",
    ]


def test_a_goal_inside_by_less_than_the_tolerance_is_a_target_on_the_disc():
    robots = [{"start": [-1.6, -1.6, 0.0], "goal": [0.0, 0.68]}]  # 0.025 m inside the 0.705 m disc
    paths = reference_paths(_layout(robots, [(0.0, 0.0)]), 0.5)
    assert paths.goal_depth == [pytest.approx(0.025)]
    assert paths.target_offset[0] == pytest.approx(0.025, abs=1e-3)
    assert paths.verdict == "path" and paths.reasons == []


def test_two_references_that_must_pass_in_a_closed_corridor_get_no_witness():
    # R_M = 0.1: inflated obstacle radius 0.305, pair distance 0.31. The corridor's free width
    # is at most 0.2 + 2 (0.305 - sqrt(0.305^2 - 0.1^2)) = 0.234 < 0.31: robots 0 and 1 cannot
    # swap ends, though each alone can cross (the necessary conditions hold: undecided).
    xs = np.arange(-1.2, 1.2001, 0.2)
    walls = [(x, y) for x in xs for y in (-0.405, 0.405)] + [(-1.3, 0.0), (1.3, 0.0)]
    robots = [
        {"start": [-0.8, 0.0, 0.0], "goal": [0.8, 0.0]},
        {"start": [0.8, 0.0, 0.0], "goal": [-0.8, 0.0]},
        {"start": [0.0, 1.5, 0.0], "goal": [0.0, -1.5]},
    ]
    paths = reference_paths(_layout(robots, walls), 0.1)
    assert paths.single_path == [True, True, True] and paths.goals_apart
    assert paths.verdict == "undecided" and not paths.witness
    # Without robot 1 in the way robot 0 crosses: the same corridor with robot 1 parked outside.
    robots[1] = {"start": [1.5, 1.5, 0.0], "goal": [-1.5, 1.5]}
    assert reference_paths(_layout(robots, walls), 0.1).verdict == "path"


# --- carrots from outside the guide's discs ------------------------------------------------------


def test_a_reference_inside_the_guides_discs_takes_its_carrot_from_the_nearest_free_node():
    scenario = _layout([{"start": [-1.6, -1.6, 0.0], "goal": [1.2, 1.3]}], [(0.0, 0.0)])
    controller = TubeMPC(scenario, horizon=2)
    guide = controller.guide
    radius = guide.radii[0]  # R_obs + R_rob + R_M grown to circumscribe the octagon
    depth = 0.1
    inside = np.array([[radius - depth, 0.0]])  # 0.1 m inside, on the x axis
    exit_point = controller._exits(inside)[0]
    # The nearest free node lies on the rim, about 0.1 m straight out (the grid's 2.5 cm apart).
    assert np.linalg.norm(exit_point) >= radius
    assert np.linalg.norm(exit_point - inside[0]) <= depth + guide.resolution * math.sqrt(2)
    outside = np.array([[radius + 0.3, 0.1]])
    np.testing.assert_array_equal(controller._exits(outside), outside)


def test_a_reference_starting_inside_an_inflated_obstacle_leaves_instead_of_stalling():
    # thesis_like:seed=11: robot 0 starts 0.70 m from an obstacle centre, inside the 0.72 m
    # inflated disc, with its goal straight behind the obstacle: a carrot taken at the start
    # points into the blocking face.
    scenario = load_scenario("thesis_like:seed=11").with_overrides(disturbance="none")
    controller = TubeMPC(scenario)
    rho = controller._obstacle_rho
    start = scenario.starts[0, :2]
    gap0 = np.linalg.norm(start - scenario.obstacle_centers, axis=1)
    assert np.any(gap0 < rho)
    poses = scenario.starts.copy()
    v, omega = scenario.robot.v, scenario.robot.omega
    for _ in range(150):
        motions = _motions(controller, poses)
        poses = disturbed_step(poses, v[motions], omega[motions], scenario.dt, scenario.disturbance, None)
        gap = np.linalg.norm(controller.references[0] - scenario.obstacle_centers, axis=1)
        # never deeper than it started (the rows' faces, up to cos(pi / 8))
        assert np.all(gap >= np.minimum(gap0, rho) * math.cos(math.pi / 8) - 1e-6)
    # 150 steps of at most D_p = 6.8 mm: up to 1.02 m; the reference leaves and travels.
    assert np.linalg.norm(controller.references[0] - start) > 0.5


@pytest.mark.slow
def test_references_stalled_face_to_face_yield_and_every_robot_reaches_its_goal():
    # thesis_like:seed=11: robots 0 and 1 stall face to face at 1.154 m, more than
    # 2 (R_rob + R_M) + 2 D_p = 1.151 m apart but touching along the pair rows' faces.
    scenario = load_scenario("thesis_like:seed=11").with_overrides(disturbance="none")
    record = run_episode(TubeMPC(scenario), scenario, seed=0).record
    assert record["collisions"] == 0
    assert record["final_distance"][0] <= scenario.goal_tolerance


def test_robot_outcomes_name_what_the_references_did_over_the_last_window():
    # One obstacle at the origin: R_obs + R_rob + R_M = 0.705 m with R_M = 0.5, D_p = 6.8 mm.
    robots = [
        {"start": [-1.6, -1.6, 0.0], "goal": [1.5, 0.0]},
        {"start": [1.2, 1.4, 0.0], "goal": [-1.5, 1.5]},
        {"start": [-1.6, 1.0, 0.0], "goal": [-1.5, -1.5]},
        {"start": [1.4, -1.6, 0.0], "goal": [0.0, -1.5]},
    ]
    scenario = _layout(robots, [(0.0, 0.0)])
    steps, rate = 300, 0.0068
    refs = np.zeros((steps, 4, 2))
    refs[:, 0] = [0.705 + 0.005, 0.0]  # still, 5 mm off the obstacle's face
    wiggle = 0.02 * np.sin(np.arange(steps) / 5.0)  # yields back and forth, 0.02 m each way
    refs[:, 1] = np.stack([wiggle - 0.5, np.full(steps, 1.5)], axis=1)
    refs[:, 2] = np.stack([np.full(steps, -1.5), np.linspace(0.0, -1.4, steps)], axis=1)  # 1.4 m closer
    refs[:, 3] = [0.0, -1.49]
    paths = ReferencePaths(
        scenario="hand-made",
        tube_radius=0.5,
        goal_depth=[-1.0] * 4,
        start_depth=[-1.0] * 4,
        goals_apart=True,
        target_offset=[0.0] * 4,
        single_path=[True] * 4,
        witness=True,
        verdict="path",
        reasons=[],
    )
    final = np.array([0.8, 1.0, 0.1, 0.01])
    progress = np.array([0.0, 0.0, 1.4, 0.0])
    outcomes = robot_outcomes(scenario, refs, final, progress, paths, rate)
    assert outcomes == [
        "stalled against an obstacle",
        "moving without progress",
        "approaching when the steps ran out",
        "parked",
    ]
    far = dataclasses.replace(paths, target_offset=[0.06, 0.0, 0.0, 0.0])  # beyond the 5 cm tolerance
    assert robot_outcomes(scenario, refs, final, progress, far, rate)[0] == "goal inside an inflated obstacle"
