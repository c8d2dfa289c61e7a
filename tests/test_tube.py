"""Tests of the tube MPC: DPP problem built once, the tube bound in closed loop, the thesis run."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from baselines.reachable import reachable_set
from baselines.tube import TubeMPC, TubeSettings
from swarm_env.dynamics import disturbed_step, draw_noise
from swarm_env.evaluation.controller import SAFE_MOTION
from swarm_env.evaluation.runner import run_episode
from swarm_env.scenario import load_scenario, random_scenario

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
