"""The switching MPC engine (SPEC 5.1-5.3) against an independent brute force.

The brute force enumerates every joint switching sequence of all robots
(``M^(N ceil(N_p / b))``), rolls each out with :func:`swarm_env.dynamics.step` from the
current poses (no rotation trick, no pruning, no coupling groups, no lazy constraints), writes
the face inequalities ``h_j . p >= S_j + margin`` of eq. (10) out by hand, and takes the
minimum. The engine must return the same objective to 1e-9. The stage costs and margins of
eq. (9), (12)-(16), (18)-(19) come from the strategy objects, whose numbers are checked by hand
in ``tests/test_strategies.py`` and in the one-robot two-step case below.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import fields

import numpy as np
import pytest

from baselines.guide import GeodesicGuide
from baselines.mpc import NominalMPC, RobustMPC, StochasticMPC
from baselines.problem import SwitchingProblem, first_motion_table
from baselines.search import solve
from baselines.settings import SwitchingSettings
from baselines.strategies import (
    BallMargin,
    BallPropagation,
    ChanceMargin,
    ExpectedCost,
    Margin,
    Propagation,
    StageCost,
    VariancePropagation,
    WorstCaseCost,
)
from swarm_env.dynamics import disturbed_step, draw_noise, step
from swarm_env.evaluation.controller import build_settings
from swarm_env.geometry import face_normals, min_clearances, polytope_margin
from swarm_env.scenario import load_scenario, scenario_from_dict

THESIS = load_scenario("thesis")
R_ROB = THESIS.robot.radius


def _strategies(kind, bound, variance, sigma0, epsilon, quantile):
    """Propagation, stage cost and margin of one design (what the controller under test picks)."""
    if kind == "nominal":
        return Propagation(), StageCost(), Margin()
    if kind == "robust":
        return BallPropagation(np.asarray(bound)), WorstCaseCost(), BallMargin()
    if kind == "robust_tightening_only":  # the ablation's halves of the robust design
        return BallPropagation(np.asarray(bound)), StageCost(), BallMargin()
    if kind == "robust_cost_only":
        return BallPropagation(np.asarray(bound)), WorstCaseCost(), Margin()
    return VariancePropagation(np.asarray(variance), sigma0), ExpectedCost(), ChanceMargin(epsilon, quantile)


def brute_force(
    scenario,
    poses,
    kind,
    horizon,
    faces,
    blocking=1,
    bound=None,
    variance=None,
    sigma0=0.0,
    epsilon=0.1,
    quantile="cantelli",
    guide=None,
    weight=0.0,
):
    """Minimum objective over all joint sequences (``inf`` if none is feasible) and its motions."""
    robot = scenario.robot
    n, m = len(poses), robot.n_motions
    blocks = -(-horizon // blocking)
    joint = np.array(list(itertools.product(range(m), repeat=n * blocks))).reshape(-1, n, blocks)
    seq = np.repeat(joint, blocking, axis=2)[:, :, :horizon]  # (J, N, N_p)
    p = np.broadcast_to(poses, (len(seq), n, 3)).copy()
    traj = []
    for k in range(horizon):
        p = step(p, robot.v[seq[:, :, k]], robot.omega[seq[:, :, k]], scenario.dt)
        traj.append(p[..., :2])
    pos = np.stack(traj, axis=2)  # (J, N, N_p, 2)
    dist2 = ((pos - scenario.goals[None, :, None, :]) ** 2).sum(-1)
    propagation, stage_cost, margin = _strategies(kind, bound, variance, sigma0, epsilon, quantile)
    unc = propagation.propagate(seq)  # (J, N, N_p)
    stage = stage_cost.stage(dist2, unc)
    single = margin.single(unc)
    cost = stage.sum(axis=(1, 2))
    if guide is not None:
        cost = cost + weight * (guide.distance(np.moveaxis(pos[:, :, -1, :], 1, 0)) ** 2).sum(axis=0)
    h = face_normals(faces)  # (n, 2)
    ok = np.ones(len(seq), dtype=bool)
    for c, r in zip(scenario.obstacle_centers, scenario.obstacle_radii, strict=True):
        offsets = h @ c + r + R_ROB  # S_j of eq. (10)
        lhs = pos @ h.T  # (J, N, N_p, n)
        ok &= np.any(lhs >= offsets + single[..., None], axis=-1).all(axis=(1, 2))
    for i, j in itertools.combinations(range(n), 2):
        pair = margin.pair(unc[:, i], unc[:, j])
        hi, hj = pos[:, i] @ h.T, pos[:, j] @ h.T  # (J, N_p, n)
        # Convention: each robot outside the n-gon around the other (both orders).
        ok &= np.any(hi >= hj + 2 * R_ROB + pair[..., None], axis=-1).all(axis=1)
        ok &= np.any(hj >= hi + 2 * R_ROB + pair[..., None], axis=-1).all(axis=1)
    if not ok.any():
        return math.inf, None
    best = np.argmin(np.where(ok, cost, np.inf))
    return float(cost[best]), seq[best]


def _scenario(starts, goals, obstacles, disturbance=None):
    raw = THESIS.to_dict()
    raw.update(
        robots=[
            {"start": list(map(float, s)), "goal": list(map(float, g))} for s, g in zip(starts, goals, strict=True)
        ],
        obstacles=[{"center": list(map(float, c)), "radius": float(r)} for c, r in obstacles],
        controllers={},
    )
    if disturbance:
        raw["disturbance"] = disturbance
    return scenario_from_dict(raw, source="test")


def dataclass_fields(cls):
    return {f.name for f in fields(cls)}


def random_case(seed: int):
    """Robots a few millimetres outside each other's polytopes, backing (motion 1 drives
    backwards) towards each other or towards an obstacle just outside reach, goals beyond."""
    rng = np.random.default_rng(seed)
    n = 3 if seed % 3 == 0 else 2
    horizon = int(rng.integers(4, 6 if n == 3 else 7))
    faces = int(rng.choice([6, 7, 8]))
    slack = 1.0 / math.cos(math.pi / faces)  # circumradius / inradius of the n-gon
    starts = [np.zeros(2)]
    while len(starts) < n:
        angle = rng.uniform(0, 2 * np.pi)
        p = starts[-1] + 2 * R_ROB * slack * rng.uniform(1.01, 1.4) * np.array([np.cos(angle), np.sin(angle)])
        if all(np.linalg.norm(p - q) > 2 * R_ROB * slack * 1.01 for q in starts):
            starts.append(p)
    centroid = np.mean(starts, axis=0)
    obstacles = []
    for _ in range(int(rng.integers(1, 3))):
        for _attempt in range(100):
            r = rng.uniform(0.05, 0.15)
            angle = rng.uniform(0, 2 * np.pi)
            q = starts[rng.integers(n)]
            c = q + (r + R_ROB) * slack * rng.uniform(1.01, 1.5) * np.array([np.cos(angle), np.sin(angle)])
            if all(np.linalg.norm(c - p) > (r + R_ROB) * slack * 1.01 for p in starts):
                obstacles.append((c, r))
                break
    targets = [centroid] + [c for c, _ in obstacles]
    poses, goals = [], []
    for p in starts:
        target = targets[rng.integers(len(targets))]
        away = target - p if np.linalg.norm(target - p) > 1e-9 else rng.normal(size=2)
        heading = math.atan2(away[1], away[0]) + np.pi + rng.uniform(-0.6, 0.6)
        poses.append([p[0], p[1], heading])
        for _attempt in range(1000):
            g = p + rng.uniform(0.4, 1.0) * away / np.linalg.norm(away) + rng.normal(scale=0.15, size=2)
            if all(np.linalg.norm(g - c) > r + R_ROB for c, r in obstacles) and all(
                np.linalg.norm(g - other) > 2 * R_ROB for other in goals
            ):
                goals.append(g)
                break
    magnitude = rng.uniform(0.4, 1.5)
    blocking = 2 if seed % 7 == 3 else 1
    return n, horizon, faces, blocking, np.array(poses), np.array(goals), obstacles, magnitude


CASES = list(range(60))


@pytest.mark.parametrize("seed", CASES)
def test_plan_is_the_brute_force_optimum(seed):
    n, horizon, faces, blocking, starts, goals, obstacles, magnitude = random_case(seed)
    # the default budget (a node count, wall time a guard) never binds here: the plan is exact on any machine
    settings = {"horizon": horizon, "faces": faces, "blocking": blocking}
    bounded = {"kind": "multiplicative", "distribution": "bounded", "magnitude": magnitude}
    gaussian = {"kind": "multiplicative", "distribution": "gaussian", "magnitude": magnitude}
    sc_nom = _scenario(starts, goals, obstacles)
    sc_rob = _scenario(starts, goals, obstacles, bounded)
    sc_sto = _scenario(starts, goals, obstacles, gaussian)
    v, dt = THESIS.robot.v, THESIS.dt
    bound = magnitude * np.abs(v) * dt  # D_M per motion, SPEC section 2
    variance = (magnitude / 3 * np.abs(v) * dt) ** 2  # Sigma_D per motion
    quantile = "gaussian" if seed % 4 == 1 else "cantelli"
    epsilon = 0.05 + 0.02 * (seed % 10)
    sigma0 = 1e-5 if seed % 5 == 2 else 0.0
    runs = [
        (NominalMPC(sc_nom, **settings), brute_force(sc_nom, starts, "nominal", horizon, faces, blocking)),
        (RobustMPC(sc_rob, **settings), brute_force(sc_rob, starts, "robust", horizon, faces, blocking, bound=bound)),
        (
            StochasticMPC(sc_sto, epsilon=epsilon, quantile=quantile, initial_variance=sigma0, **settings),
            brute_force(
                sc_sto,
                starts,
                "stochastic",
                horizon,
                faces,
                blocking,
                variance=variance,
                sigma0=sigma0,
                epsilon=epsilon,
                quantile=quantile,
            ),
        ),
    ]
    for ctrl, (expected, _motions) in runs:
        plan = ctrl.plan(starts)
        if math.isinf(expected):
            assert plan.status == "infeasible", ctrl.name
            continue
        assert plan.status == "optimal", (ctrl.name, plan.info)
        assert plan.cost == pytest.approx(expected, abs=1e-9, rel=0), ctrl.name
        assert plan.motions.shape == (n, horizon)
        # The returned motions realise the returned cost and are feasible: re-evaluate them alone.
        kind = ctrl.name
        sc = {"nominal": sc_nom, "robust": sc_rob, "stochastic": sc_sto}[kind]
        again, _ = _evaluate(sc, starts, kind, plan.motions, faces, bound, variance, sigma0, epsilon, quantile)
        assert again == pytest.approx(plan.cost, abs=1e-9, rel=0)
        # Pruning only skips pairs that cannot meet: the optimum is the same without it.
        unpruned = type(ctrl)(sc, prune=False, **settings, **_extra(ctrl))
        assert unpruned.plan(starts).cost == pytest.approx(expected, abs=1e-9, rel=0)


def _extra(ctrl):
    if ctrl.name != "stochastic":
        return {}
    s = ctrl.settings
    return {"epsilon": s.epsilon, "quantile": s.quantile, "initial_variance": s.initial_variance}


def _evaluate(sc, starts, kind, motions, faces, bound, variance, sigma0, epsilon, quantile):
    """Objective of one joint sequence, by the brute force restricted to it (``inf`` if infeasible)."""
    robot = sc.robot
    one = scenario_from_dict(sc.to_dict(), source="one")
    p = starts.copy()
    pos = []
    for k in range(motions.shape[1]):
        p = step(p, robot.v[motions[:, k]], robot.omega[motions[:, k]], sc.dt)
        pos.append(p[:, :2])
    pos = np.stack(pos, axis=1)  # (N, N_p, 2)
    d2 = ((pos - one.goals[:, None]) ** 2).sum(-1)
    propagation, stage_cost, margin = _strategies(kind, bound, variance, sigma0, epsilon, quantile)
    unc = propagation.propagate(motions)
    cost, single = stage_cost.stage(d2, unc).sum(), margin.single(unc)
    normals = face_normals(faces)
    for c, r in zip(one.obstacle_centers, one.obstacle_radii, strict=True):
        if np.any(polytope_margin(pos, c, r + R_ROB, normals) < single):
            return math.inf, None
    for i, j in itertools.combinations(range(len(starts)), 2):
        pair = margin.pair(unc[i], unc[j])
        for a, b in ((i, j), (j, i)):
            if np.any(polytope_margin(pos[a], pos[b], 2 * R_ROB, normals) < pair):
                return math.inf, None
    return float(cost), None


def test_terminal_cost_is_part_of_the_exact_objective():
    sc = load_scenario("thesis")
    guide = GeodesicGuide(sc, inflation=R_ROB + (0.15 + R_ROB) * (1 / math.cos(math.pi / 8) - 1))
    poses = np.array([[0.05, 0.62, 1.0], [0.2, 0.55, -2.0], [-0.6, -0.95, 0.3]])
    ctrl = NominalMPC(sc, horizon=5, terminal_cost=True, terminal_weight=3.0)
    expected, _ = brute_force(sc, poses, "nominal", 5, 8, guide=guide, weight=3.0)
    assert ctrl.plan(poses).cost == pytest.approx(expected, abs=1e-9, rel=0)


def test_coupled_groups_of_four_match_brute_force():
    # Four robots on a 0.13 m square, each backing (motion 1 drives backwards) towards the
    # goal beyond the opposite corner: every pair is coupled and the plans collide unless solved jointly.
    back = np.array([-3, -1, 3, 1]) * np.pi / 4
    starts = np.array([[0.0, 0.0, back[0]], [0.13, 0.0, back[1]], [0.0, 0.13, back[2]], [0.13, 0.13, back[3]]])
    goals = np.array([[0.6, 0.6], [-0.5, 0.6], [0.6, -0.5], [-0.5, -0.5]])
    sc = _scenario(starts, goals, [(np.array([0.07, -0.3]), 0.1)])
    expected, _ = brute_force(sc, starts, "nominal", 4, 8)
    plan = NominalMPC(sc, horizon=4).plan(starts)
    assert plan.cost == pytest.approx(expected, abs=1e-9, rel=0)
    assert plan.info["groups"], "the case must exercise the branch-and-bound"


# -- settings -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("cls", "settings", "field"),
    [
        (NominalMPC, {"horizon": 0}, "horizon"),
        (NominalMPC, {"horizon": 2.5}, "horizon"),
        (NominalMPC, {"faces": 2}, "faces"),
        (NominalMPC, {"blocking": 9}, "blocking"),
        (NominalMPC, {"blocking": 0}, "blocking"),
        (NominalMPC, {"prune": "yes"}, "prune"),
        (NominalMPC, {"terminal_cost": 1}, "terminal_cost"),
        (NominalMPC, {"terminal_weight": -1.0}, "terminal_weight"),
        (NominalMPC, {"time_limit": 0.0}, "time_limit"),
        (NominalMPC, {"node_limit": 0}, "node_limit"),
        (NominalMPC, {"horizon": 40}, "horizon"),
        (NominalMPC, {"epsilon": 0.1}, "epsilon"),
        (RobustMPC, {"disturbance_bound": -0.1}, "disturbance_bound"),
        (RobustMPC, {"disturbance_bound": [0.0, 0.1, 0.2]}, "disturbance_bound"),
        (StochasticMPC, {"epsilon": 0.0}, "epsilon"),
        (StochasticMPC, {"epsilon": 0.7}, "epsilon"),
        (StochasticMPC, {"quantile": "chebyshev"}, "quantile"),
        (StochasticMPC, {"initial_variance": float("nan")}, "initial_variance"),
        (StochasticMPC, {"variance": "big"}, "variance"),
    ],
)
def test_bad_settings_raise_naming_field_and_value(cls, settings, field):
    with pytest.raises(ValueError, match=field) as err:
        cls("thesis", **settings)
    if field in dataclass_fields(cls.settings_class):
        assert repr(next(iter(settings.values()))) in str(err.value)


def test_settings_defaults_come_from_the_scenario_and_keywords_override():
    raw = THESIS.to_dict()
    raw["controllers"] = {"robust": {"horizon": 5, "faces": 6}, "stochastic": {"epsilon": 0.2}}
    sc = scenario_from_dict(raw, source="test").with_overrides(disturbance="multiplicative", magnitude=0.4)
    robust = RobustMPC(sc, faces=None, horizon=6)
    assert (robust.settings.horizon, robust.settings.faces) == (6, 6)
    np.testing.assert_allclose(robust.disturbance_bound, [0.0, 0.4 * 0.17 * 0.1])  # D_M = 0.4 T a_1
    assert StochasticMPC(sc).settings.epsilon == 0.2
    assert StochasticMPC(sc).variance[1] == pytest.approx((0.4 * 0.17 * 0.1) ** 2 / 4)  # bounded disc: r^2 / 4
    assert RobustMPC(sc, disturbance_bound=0.01).disturbance_bound.tolist() == [0.0, 0.01]
    assert NominalMPC("thesis").settings == build_settings(SwitchingSettings, "nominal", THESIS, {})


def test_sequence_table_starts_with_all_spin_and_blocking_holds_motions():
    ctrl = NominalMPC("thesis", horizon=5, blocking=2)
    assert ctrl.problem.sequences.shape == (8, 5)  # 2^ceil(5 / 2)
    assert not ctrl.problem.sequences[0].any()
    assert np.all(ctrl.problem.sequences[:, 0] == ctrl.problem.sequences[:, 1])
    assert np.all(ctrl.problem.sequences[:, 2] == ctrl.problem.sequences[:, 3])


def test_the_public_problem_and_search_are_the_controller_and_check_their_table():
    ctrl = NominalMPC("thesis")
    problem, poses = ctrl.problem, THESIS.starts
    positions = problem.predict(poses)
    costs, feasible = problem.sequence_costs(positions), problem.obstacle_feasible(poses, positions)
    solution = solve(problem, positions, costs, feasible, math.inf)
    plan = ctrl.plan(poses)
    np.testing.assert_array_equal(problem.sequences[solution.choice], plan.motions)
    assert solution.status == plan.status == "optimal"
    np.testing.assert_array_equal(problem.predicted_poses(poses, positions, solution.choice), plan.predicted)
    # a variant passes its own table: "motion m, then spin"
    design, settings = ctrl.strategies(THESIS, ctrl.settings), SwitchingSettings(horizon=2)
    one = SwitchingProblem(THESIS, SwitchingSettings(horizon=3), design, first_motion_table(2, 3))
    np.testing.assert_array_equal(one.sequences, [[0, 0, 0], [1, 0, 0]])
    with pytest.raises(ValueError, match=r"^sequences: expected motion indices in \[0, 2\), got int64 values$"):
        SwitchingProblem(THESIS, settings, design, np.array([[0, 2]]))
    with pytest.raises(ValueError, match=r"^sequences: expected a table \(S >= 1, horizon = 2\), got shape \(1, 3\)$"):
        SwitchingProblem(THESIS, settings, design, np.zeros((1, 3), dtype=np.int64))


# -- fallback, infeasibility ---------------------------------------------------------------


def test_infeasible_step_spins_every_robot_and_is_counted():
    # A prior variance of 1 m^2 tightens every obstacle constraint by 3 m: nothing is feasible.
    ctrl = StochasticMPC("thesis", initial_variance=1.0)
    actions = ctrl.act(THESIS.starts)
    assert set(actions.values()) == {0}
    assert ctrl.stats.fallbacks == 1 and ctrl.stats.statuses["infeasible"] == 1
    assert ctrl.last_plan.status == "infeasible"


def test_robots_inside_each_others_polytope_fall_back():
    # 0.112 m apart along a corner direction of the 8-gon: outside the discs, inside the
    # polytopes; both back (motion 1) towards each other, so no first step gets either out.
    d = 0.112 * np.array([math.cos(math.pi / 8), math.sin(math.pi / 8)])
    poses = np.array([[0.0, 0.0, math.pi / 8 - math.pi], [d[0], d[1], math.pi / 8]])
    sc = _scenario(poses, np.array([[1.0, 0.0], [-1.0, 0.0]]), [])
    expected, _ = brute_force(sc, poses, "nominal", 4, 8)
    assert math.isinf(expected)
    ctrl = NominalMPC(sc, horizon=4)
    assert ctrl.plan(poses).status == "infeasible"
    assert ctrl.act(poses) == {"robot_0": 0, "robot_1": 0}
    assert ctrl.stats.fallbacks == 1


def test_time_limit_returns_a_feasible_plan_and_says_so():
    sc = load_scenario("crowd")
    # Six robots in a 2 x 3 cluster, 0.126 m apart (outside each other's 8-gons), all heading
    # into each other: the joint problem needs the branch-and-bound, which has no time at all.
    x, y = np.meshgrid([-0.126, 0.0, 0.126], [-0.063, 0.063])
    poses = np.stack([x.ravel(), y.ravel(), np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])], axis=1)
    plan = NominalMPC(sc, time_limit=1e-9).plan(poses)
    assert plan.status == "time_limit"
    cost, _ = _evaluate(sc, poses, "nominal", plan.motions, 8, None, None, 0.0, 0.1, "cantelli")
    assert math.isfinite(cost)
    assert cost == pytest.approx(plan.cost, abs=1e-9, rel=0)


# -- closed loop ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(3))
def test_robust_keeps_true_positions_outside_the_polytopes(seed):
    sc = load_scenario("gap").with_overrides(disturbance="multiplicative", distribution="bounded", magnitude=0.4)
    ctrl = RobustMPC(sc)
    rng = np.random.default_rng(seed)
    poses = sc.starts.copy()
    normals = face_normals(8)
    for _ in range(150):
        motions = np.array(list(ctrl.act(poses).values()))
        noise = draw_noise(rng, (sc.n_robots,), "bounded")
        poses = disturbed_step(poses, sc.robot.v[motions], sc.robot.omega[motions], sc.dt, sc.disturbance, noise)
        robots, obstacles = min_clearances(poses[:, :2], sc.obstacle_centers, sc.obstacle_radii, R_ROB)
        assert robots.min() >= 0 and obstacles.min() >= 0
        obstacle_margin = polytope_margin(
            poses[:, None, :2], sc.obstacle_centers[None], sc.obstacle_radii[None] + R_ROB, normals
        )
        assert obstacle_margin.min() >= 0
        assert polytope_margin(poses[0, :2], poses[1, :2], 2 * R_ROB, normals) >= 0
    assert ctrl.stats.fallbacks == 0


# -- one robot, two steps, by hand ---------------------------------------------------------


def _spin_and_straight(obstacle: bool = True):
    """One robot at the origin heading +x, goal (1, 0); motions: spin and straight ahead.

    Straight at v_max = 0.2 m/s moves 0.02 m per step, so the sequence (1, 1) visits (0.02, 0) and
    (0.04, 0), 0.98 and 0.96 m from the goal; (1, 0) stays at (0.02, 0). An obstacle of radius
    0.1 at (0.21, 0) leaves, at (0.04, 0), face 4 (normal -x) of the 8-gon of radius
    0.1 + 0.055 a margin of 0.21 - 0.04 - 0.155 = 0.015 m, and 0.035 m at (0.02, 0).
    """
    raw = THESIS.to_dict()
    raw["robot"]["motions"] = [[1.0, -1.0], [1.0, 1.0]]
    raw.update(
        robots=[{"start": [0.0, 0.0, 0.0], "goal": [1.0, 0.0]}],
        obstacles=[{"center": [0.21, 0.0], "radius": 0.1}] if obstacle else [],
        controllers={},
    )
    return scenario_from_dict(raw, source="hand")


def test_one_robot_two_steps_worked_out_by_hand():
    sc = _spin_and_straight()
    pose = sc.starts.copy()
    # Nominal: (1, 1) is feasible (margin 0.015 >= 0), cost (9) 0.98^2 + 0.96^2 = 1.882.
    plan = NominalMPC(sc, horizon=2).plan(pose)
    assert plan.motions.tolist() == [[1, 1]] and plan.cost == pytest.approx(1.882, abs=1e-12)
    # Robust, D_M = 0.01 for the straight motion: R_t = (0.01, 0.02) on (1, 1), whose margin 0.015
    # at step 2 is below 0.02; (1, 0) has R_t = (0.01, 0.01) <= 0.035, cost (13) 2 (0.98 + 0.01)^2.
    plan = RobustMPC(sc, horizon=2, disturbance_bound=[0.0, 0.01]).plan(pose)
    assert plan.motions.tolist() == [[1, 0]] and plan.cost == pytest.approx(2 * 0.99**2, abs=1e-12)
    # Stochastic, Sigma_D = 1e-4 m^2: Cantelli f(0.1) = 3 asks 3 sqrt(2e-4) = 0.042 > 0.015 at step 2
    # of (1, 1); (1, 0) needs 3 sqrt(1e-4) = 0.03 <= 0.035, cost (16) 2 (0.98^2 + 2e-4) = 1.9212.
    plan = StochasticMPC(sc, horizon=2, variance=[0.0, 1e-4]).plan(pose)
    assert plan.motions.tolist() == [[1, 0]] and plan.cost == pytest.approx(1.9212, abs=1e-12)
    # The Gaussian quantile 1.2816 still asks 0.0181 > 0.015 at step 2 of (1, 1).
    plan = StochasticMPC(sc, horizon=2, variance=[0.0, 1e-4], quantile="gaussian").plan(pose)
    assert plan.motions.tolist() == [[1, 0]]
    # Without the obstacle the chance margin is gone and (1, 1) wins: 0.98^2 + 0.96^2 + 2 (1e-4 + 2e-4).
    plan = StochasticMPC(_spin_and_straight(obstacle=False), horizon=2, variance=[0.0, 1e-4]).plan(pose)
    assert plan.motions.tolist() == [[1, 1]] and plan.cost == pytest.approx(1.882 + 6e-4, abs=1e-12)


@pytest.mark.parametrize(
    "motions", [[[1.0, -1.0], [-0.7, -1.0]], [[1.0, -1.0], [-0.7, -1.0], [0.4, 1.0]]], ids=["M=2", "M=3"]
)
def test_rotated_sequence_table_equals_exact_stepping_of_every_sequence(motions):
    # The engine steps eq. (8) once at heading 0 and rotates the table to each robot's pose;
    # stepping every sequence from every pose with swarm_env.dynamics.step must give the same.
    raw = THESIS.to_dict()
    raw["robot"]["motions"] = motions
    sc = scenario_from_dict(raw, source="test")
    ctrl = NominalMPC(sc, horizon=4)
    poses = np.array([[0.3, -0.2, 2.5], [-1.0, 0.7, -0.4], [1.1, 1.2, 0.0]])
    got = ctrl.problem.predict(poses)  # (N, S, N_p, 2)
    assert got.shape == (3, len(motions) ** 4, 4, 2)
    p = np.broadcast_to(poses[:, None], (3, len(ctrl.problem.sequences), 3)).copy()
    for k in range(4):
        m = ctrl.problem.sequences[:, k]
        p = step(p, sc.robot.v[m], sc.robot.omega[m], sc.dt)
        np.testing.assert_allclose(got[:, :, k], p[..., :2], atol=1e-12)


@pytest.mark.parametrize("seed", CASES[:20])
def test_robust_ablation_halves_are_the_brute_force_optimum_of_their_own_design(seed):
    """``cost="nominal"`` keeps tightening (14) with cost (9); ``tightening=False`` keeps cost (13) with (10)."""
    n, horizon, faces, blocking, starts, goals, obstacles, magnitude = random_case(seed)
    settings = {"horizon": horizon, "faces": faces, "blocking": blocking}
    sc = _scenario(
        starts, goals, obstacles, {"kind": "multiplicative", "distribution": "bounded", "magnitude": magnitude}
    )
    bound = magnitude * np.abs(THESIS.robot.v) * THESIS.dt
    for kind, extra in (("robust_tightening_only", {"cost": "nominal"}), ("robust_cost_only", {"tightening": False})):
        expected, _ = brute_force(sc, starts, kind, horizon, faces, blocking, bound=bound)
        plan = RobustMPC(sc, **settings, **extra).plan(starts)  # the default budget never binds here
        if math.isinf(expected):
            assert plan.status == "infeasible", kind
            continue
        assert plan.status == "optimal", (kind, plan.info)
        assert plan.cost == pytest.approx(expected, abs=1e-9, rel=0), kind


def test_robust_without_both_halves_plans_as_the_nominal_mpc():
    """Nominal cost and no tightening leave the robust MPC with nothing of its own: the nominal plan."""
    sc = THESIS.with_overrides(disturbance="multiplicative", distribution="bounded", magnitude=0.4)
    stripped = RobustMPC(sc, cost="nominal", tightening=False)
    nominal = NominalMPC(sc)
    for k in range(5):
        poses = sc.starts + np.array([0.05 * k, -0.03 * k, 0.4 * k])
        a, b = stripped.plan(poses), nominal.plan(poses)
        np.testing.assert_array_equal(a.motions, b.motions)
        assert a.cost == pytest.approx(b.cost, abs=1e-12)
    with pytest.raises(ValueError, match="cost: expected one of \\('worst_case', 'nominal'\\), got 'squared'"):
        RobustMPC(sc, cost="squared")
    with pytest.raises(ValueError, match="tightening"):
        RobustMPC(sc, tightening="yes")
