"""The safety shield: proposals kept when safe, minimal exact overrides otherwise, no collision behind it."""

import dataclasses
import itertools
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from baselines.mpc import NominalMPC
from baselines.random_policy import RandomController
from baselines.shield import Shield, ShieldedController, ShieldSettings
from swarm_env import builtin_scenarios, load_scenario, random_scenario
from swarm_env.dynamics import step
from swarm_env.evaluation import run_episode
from swarm_env.evaluation.cli import build_parser, main
from swarm_env.evaluation.controller import Plan
from swarm_env.evaluation.sweep import build, grid, run_sweep
from swarm_env.geometry import face_normals, polytope_margin

BOUNDED = {"disturbance": "multiplicative", "distribution": "bounded", "magnitude": 0.4}


def _safe(scenario, poses, motions, bound, faces=8):
    """Independent check of SPEC 10's safe set for a joint motion: one step of eq. (8), margins (14)."""
    robot = scenario.robot
    nxt = step(poses, robot.v[motions], robot.omega[motions], scenario.dt)[:, :2]
    d = bound[motions]
    normals = face_normals(faces)
    moving = robot.v[motions] != 0
    for i in np.flatnonzero(moving):
        for c, r in zip(scenario.obstacle_centers, scenario.obstacle_radii, strict=True):
            if polytope_margin(nxt[i], c, r + robot.radius, normals) < d[i]:
                return False
    for i, j in itertools.combinations(range(len(poses)), 2):
        if polytope_margin(nxt[i], nxt[j], 2 * robot.radius, normals) < d[i] + d[j]:
            return False
    return True


def _brute_force(scenario, poses, proposed, bound):
    """Fewest overrides among all M^N safe joint motions, and the best one-step cost among those."""
    best = None
    for motions in itertools.product(range(scenario.robot.n_motions), repeat=len(poses)):
        motions = np.array(motions)
        if not _safe(scenario, poses, motions, bound):
            continue
        nxt = step(poses, scenario.robot.v[motions], scenario.robot.omega[motions], scenario.dt)[:, :2]
        key = (int((motions != proposed).sum()), float(((nxt - scenario.goals) ** 2).sum()))
        best = key if best is None or key < best else best
    return best


def _crowded(seed):
    """A scenario and poses where robots and obstacles are close: many proposals are unsafe."""
    scenario = random_scenario(4, 3, seed=seed, arena_size=2.0, min_spacing=0.13).with_overrides(**BOUNDED)
    rng = np.random.default_rng(seed)
    poses = scenario.starts.copy()
    poses[:, 2] = rng.uniform(-np.pi, np.pi, len(poses))
    return scenario, poses


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), proposal=st.integers(0, 15))
def test_safe_proposals_pass_unchanged_and_unsafe_ones_get_the_fewest_overrides(seed, proposal):
    scenario, poses = _crowded(seed)
    engine = Shield(scenario)
    proposed = np.array([(proposal >> i) & 1 for i in range(4)])
    motions, status, _ = engine.shield(poses, proposed, None)
    assert status == "optimal"
    assert _safe(scenario, poses, motions, engine.disturbance_bound)
    if _safe(scenario, poses, proposed, engine.disturbance_bound):
        np.testing.assert_array_equal(motions, proposed)
    overrides, cost = _brute_force(scenario, poses, proposed, engine.disturbance_bound)
    assert int((motions != proposed).sum()) == overrides
    nxt = step(poses, scenario.robot.v[motions], scenario.robot.omega[motions], scenario.dt)[:, :2]
    assert float(((nxt - scenario.goals) ** 2).sum()) == pytest.approx(cost, abs=1e-9)


def test_ties_follow_the_policy_probability():
    scenario = load_scenario("three_motions").with_overrides(**BOUNDED)
    engine = Shield(scenario)
    poses = scenario.starts.copy()
    # robot 0 1 cm below the first obstacle's disc, heading -10 degrees: the right-hand backward arc
    # (motion 1) enters the tightened octagon, the mirrored one (motion 2) and spinning do not
    centre, radius = scenario.obstacle_centers[0], scenario.obstacle_radii[0]
    poses[0] = [centre[0], centre[1] - (radius + scenario.robot.radius + 0.01), -0.175]
    proposed = np.array([1, 0, 0])
    safe = [m for m in range(3) if _safe(scenario, poses, np.array([m, 0, 0]), engine.disturbance_bound)]
    assert 1 not in safe and len(safe) >= 2, "the setup must leave a choice between overrides"
    for favourite in safe:
        preference = np.full((3, 3), 0.1)
        preference[0, favourite] = 0.8
        motions, _, _ = engine.shield(poses, proposed, preference)
        assert motions[0] == favourite and (motions[1:] == 0).all()


def test_the_nominal_mpc_episode_is_the_same_with_and_without_the_shield():
    scenario = load_scenario("thesis")
    plain = run_episode(NominalMPC(scenario, time_limit=30.0), scenario, seed=0)  # exact at every step, any load
    shielded = run_episode(ShieldedController(NominalMPC(scenario, time_limit=30.0)), scenario, seed=0)
    np.testing.assert_array_equal(plain.trajectory, shielded.trajectory)
    assert shielded.record["overridden_robot_steps"] == 0 and plain.record["success"]


@pytest.mark.slow
def test_random_motions_behind_the_shield_never_collide():
    names = [*builtin_scenarios(), *(f"random:N=5,obstacles=3,seed={k},arena=2.5" for k in range(900, 906))]
    tasks = grid(["random"], [(n, [n]) for n in names], range(4), lambda _: {}, BOUNDED, 400, "shield")
    lines = run_sweep(tasks, show_progress=False)
    assert len(lines) == 4 * len(names)
    assert sum(line["collisions"] for line in lines) == 0
    assert min(line["min_robot_clearance"] for line in lines if line["min_robot_clearance"] is not None) >= 0
    assert min(line["min_obstacle_clearance"] for line in lines if line["min_obstacle_clearance"] is not None) >= 0
    assert sum(line["overridden_robot_steps"] for line in lines) > 0  # the shield did have work to do
    unshielded = run_sweep([t.__class__(**{**t.__dict__, "wrapper": None}) for t in tasks], show_progress=False)
    assert sum(line["collisions"] > 0 for line in unshielded) > 0  # the random policy alone does collide


def test_the_spinning_floor_is_always_available_under_multiplicative_disturbance():
    scenario = load_scenario("crowd").with_overrides(**BOUNDED)
    shielded = ShieldedController(RandomController(scenario))
    assert shielded.engine.disturbance_bound[0] == 0.0 and shielded.name == "random+shield"
    episode = run_episode(shielded, scenario, seed=1, max_steps=200)
    assert episode.record["collisions"] == 0 and episode.record["fallbacks"] == 0


ADDITIVE = {"disturbance": "additive", "distribution": "bounded", "magnitude": 0.05}  # D = 0.005 m per step


class _Failing(NominalMPC):
    """A proposer whose every plan fails (``status``), or raises when ``status`` is ``None``."""

    def __init__(self, scenario, status):
        super().__init__(scenario)
        self.failure = status

    def plan(self, poses):
        if self.failure is None:
            raise RuntimeError("no plan")
        return Plan.fallback(len(poses), status=self.failure, reason="the proposer's own failure")


def _beside_an_obstacle(scenario, gap):
    """Robot 0 ``gap`` m outside the first obstacle's octagon, right below it, facing it (backing off moves away)."""
    poses = scenario.starts.copy()
    centre = scenario.obstacle_centers[0]
    rho = scenario.obstacle_radii[0] + scenario.robot.radius
    poses[0] = [centre[0], centre[1] - rho - gap, np.pi / 2]
    return poses


@pytest.mark.parametrize("failure", ["infeasible", "error", None])
def test_a_failed_proposal_is_shielded_like_any_unsafe_one(failure):
    scenario = load_scenario("thesis").with_overrides(**ADDITIVE)
    shielded = ShieldedController(_Failing(scenario, failure))
    poses = _beside_an_obstacle(scenario, gap=0.002)
    bound = shielded.engine.disturbance_bound
    np.testing.assert_allclose(bound, [0.005, 0.005], rtol=1e-12)  # spinning drifts too
    centre, rho, normals = (
        scenario.obstacle_centers[0],
        scenario.obstacle_radii[0] + scenario.robot.radius,
        face_normals(8),
    )
    backed = step(poses[0], scenario.robot.v[1], scenario.robot.omega[1], scenario.dt)[:2]
    assert polytope_margin(poses[0, :2], centre, rho, normals) < bound[0]  # spinning there may drift into it
    assert polytope_margin(backed, centre, rho, normals) >= bound[1]  # backing off clears it by D
    plan = shielded.plan(poses)
    assert plan.status == "feasible" and plan.info["inner_status"] == (failure or "error")
    assert plan.motions[:, 0].tolist() == [1, 0, 0] and plan.info["overridden"].tolist() == [True, False, False]
    assert _safe_additive(scenario, poses, plan.motions[:, 0], bound)
    assert shielded.stats.errors == ([] if failure else ["RuntimeError: no plan"])


def test_a_failed_proposal_whose_all_spin_is_safe_keeps_its_status():
    scenario = load_scenario("thesis").with_overrides(**ADDITIVE)
    shielded = ShieldedController(_Failing(scenario, "infeasible"))
    plan = shielded.plan(_beside_an_obstacle(scenario, gap=0.05))
    assert plan.status == "infeasible" and not plan.info["overridden"].any()  # spun, checked, counted as a fallback
    episode = run_episode(shielded, scenario, seed=0, max_steps=5)
    assert episode.record["fallbacks"] == 5 and episode.record["overridden_robot_steps"] == 0


def _safe_additive(scenario, poses, motions, bound, faces=8):
    """Independent check of the one-step safe set when every motion, spinning included, is displaced."""
    robot = scenario.robot
    nxt = step(poses, robot.v[motions], robot.omega[motions], scenario.dt)[:, :2]
    d, normals = bound[motions], face_normals(faces)
    for i in range(len(poses)):
        for c, r in zip(scenario.obstacle_centers, scenario.obstacle_radii, strict=True):
            if polytope_margin(nxt[i], c, r + robot.radius, normals) < d[i]:
                return False
    return all(
        polytope_margin(nxt[i], nxt[j], 2 * robot.radius, normals) >= d[i] + d[j]
        for i, j in itertools.combinations(range(len(poses)), 2)
    )


def test_every_shield_setting_has_a_flag_of_its_own_apart_from_the_controller_s(tmp_path, capsys):
    parser, _ = build_parser(["nominal"])
    options = {o for action in parser._actions for o in action.option_strings}
    assert {f"--shield-{f.name.replace('_', '-')}" for f in dataclasses.fields(ShieldSettings)} <= options
    runs = {
        "mpc": ["--horizon", "3"],  # the MPC's horizon; the shield keeps its own
        "shield": ["--shield-horizon", "2"],
    }
    for label, extra in runs.items():
        out = tmp_path / f"{label}.json"
        argv = ["--controller", "nominal", "--shield", *extra, "--max-steps", "2", "--workers", "1", "--no-progress"]
        assert main([*argv, "--json", str(out)]) == 0
        settings = json.loads(out.read_text())["settings"]
        expected = {"mpc": (3, 1), "shield": (NominalMPC("thesis").settings.horizon, 2)}[label]
        assert (settings["horizon"], settings["shield"]["horizon"]) == expected
    assert main(["--controller", "nominal", "--shield-horizon", "2", "--max-steps", "2"]) == 2
    assert capsys.readouterr().err.strip().endswith("--shield-horizon: needs --shield")
    # a sweep's task carries the wrapper's settings in a table under its name, as a scenario does
    built = build("nominal", load_scenario("thesis"), {"horizon": 3, "shield": {"horizon": 2}}, "shield")
    assert (built.inner.settings.horizon, built.settings.horizon, built.engine.problem.horizon) == (3, 2, 2)
