"""The safety table of the shield and the masks (SPEC 14): each cell that says "holds", tried to break.

Bounded noise of either kind moves a robot that applied motion ``m`` at most ``D_M(m)`` from its
nominal position, in any direction (multiplicative: the disc of radius ``magnitude |v_m| T``;
additive: ``magnitude T`` in every motion, spinning included). So these rollouts draw the error
themselves, inside that disc: uniform, or adversarial (its full length, towards the robot's
nearest obstacle or robot). Every check is written here from the discs alone (centre distances),
apart from the polytopes the shield and the masks reason with.

With ``H`` the horizon and ``D = D_M(spin)`` (0 under multiplicative noise):

- after every step the shield approves, no robot collides, and from there spinning cannot
  collide for ``H - 1`` more steps whatever the noise: clearance ``>= (H - 1) D`` to every
  obstacle and ``>= 2 (H - 1) D`` between robots;
- so a collision needs ``H`` consecutive steps at which the shield found no safe joint motion;
- the masks alike, per robot (obstacles) and per pair (robots): a robot that took a motion
  the rule proved safe keeps that clearance, a pair where either did keeps it, and a collision
  needs ``H`` consecutive steps at which the robot (for a pair: both) had no such motion.
"""

from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from baselines.cbf import CBFController
from baselines.distributed import DistributedMPC
from baselines.greedy import GreedyController
from baselines.mpc import NominalMPC, RobustMPC, StochasticMPC
from baselines.random_policy import RandomController
from baselines.shield import ShieldedController
from swarm_env import builtin_scenarios, load_scenario, parallel_env, random_scenario
from swarm_env.dynamics import step
from swarm_env.evaluation.controller import APPLIED_STATUSES, SAFE_MOTION, Controller, Plan
from swarm_env.geometry import min_clearances
from swarm_env.masks import ActionMasker

KINDS = {
    "none": {"disturbance": "none"},
    "multiplicative": {"disturbance": "multiplicative", "distribution": "bounded", "magnitude": 0.4},
    "additive": {"disturbance": "additive", "distribution": "bounded", "magnitude": 0.05},
}
#: Rounding between the polytope code and the disc checks here (m): far below any clearance.
TOL = 1e-9


def _clearances(scenario, positions):
    """Disc clearances of positions ``(N, 2)``: ``(N, K)`` to each obstacle, ``(N, N)`` between robots (inf: i = j)."""
    r = scenario.robot.radius
    pair = np.linalg.norm(positions[:, None] - positions[None], axis=-1) - 2 * r
    np.fill_diagonal(pair, np.inf)
    gap = np.linalg.norm(positions[:, None] - scenario.obstacle_centers[None], axis=-1)
    return gap - scenario.obstacle_radii - r, pair


def _errors(scenario, positions, bound, rng, noise):
    """``(N, 2)`` errors of length ``<= bound`` ``(N,)``: uniform or Gaussian in the disc, or towards the nearest."""
    n = len(positions)
    if noise == "uniform":
        angle, radius = rng.uniform(0, 2 * np.pi, n), bound * np.sqrt(rng.uniform(size=n))
        return radius[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    if noise == "gaussian":  # std bound / 3 per axis, cut at 3 sigma: the event the Gaussian cell is about
        error = rng.normal(size=(n, 2)) * (bound / 3)[:, None]
        length = np.linalg.norm(error, axis=-1)
        return error * np.minimum(1.0, bound / np.maximum(length, 1e-300))[:, None]
    obstacle, pair = _clearances(scenario, positions)
    things = np.concatenate([scenario.obstacle_centers, positions])  # (K + N, 2)
    nearest = things[np.concatenate([obstacle, pair], axis=1).argmin(axis=1)]
    towards = nearest - positions
    length = np.linalg.norm(towards, axis=-1, keepdims=True)
    return bound[:, None] * np.divide(towards, length, out=np.zeros_like(towards), where=length > 0)


class _Seeker(Controller):
    """An adversarial proposer: each robot the motion that ends nearest (in clearance) to an obstacle or robot."""

    name = "seeker"

    def plan(self, poses):
        sc, n = self.scenario, len(poses)
        options = np.stack(
            [step(poses, sc.robot.v[m], sc.robot.omega[m], sc.dt)[:, :2] for m in range(sc.robot.n_motions)]
        )
        worst = np.empty((n, sc.robot.n_motions))
        for m, nxt in enumerate(options):
            obstacle, _ = _clearances(sc, nxt)
            pair = np.linalg.norm(nxt[:, None] - poses[None, :, :2], axis=-1) - 2 * sc.robot.radius
            np.fill_diagonal(pair, np.inf)
            worst[:, m] = np.minimum(obstacle.min(axis=1, initial=np.inf), pair.min(axis=1))
        return Plan(worst.argmin(axis=1)[:, None].astype(np.int64), float("nan"), "feasible")


class _Failing(Controller):
    """A proposer that never has a plan: every step is applied as all-spin, through the shield."""

    name = "failing"

    def plan(self, poses):
        return Plan.fallback(len(poses), status="infeasible")


PROPOSERS = {"random": RandomController, "seeker": _Seeker, "failing": _Failing, "greedy": GreedyController}


@dataclass
class Tally:
    """What the rollouts tried: states, shield outcomes (or masked choices) and collisions."""

    states: int = 0
    approved: int = 0
    unchecked: int = 0
    overridden: int = 0
    collisions: int = 0


def _advance(scenario, poses, motions, rng, noise):
    """One step of eq. (8) for ``motions`` ``(N,)``, then the bounded error of each robot's motion."""
    robot = scenario.robot
    bound = scenario.disturbance.displacement_bound(robot.v, scenario.dt)[motions]
    nxt = step(poses, robot.v[motions], robot.omega[motions], scenario.dt)
    nxt[:, :2] += _errors(scenario, nxt[:, :2], bound, rng, noise)
    return nxt


def _spin_drift(scenario):
    return float(scenario.disturbance.displacement_bound(scenario.robot.v, scenario.dt)[SAFE_MOTION])


def shield_rollout(scenario, proposer, horizon, steps, noise, seed, poses=None, tally=None):
    """Run ``proposer`` behind the shield, asserting both claims at every step; returns the tally."""
    tally = Tally() if tally is None else tally
    shielded = ShieldedController(PROPOSERS[proposer](scenario), horizon=horizon)
    shielded.reset()
    shielded.seed(seed)
    rng = np.random.default_rng(seed)
    poses = scenario.starts.copy() if poses is None else poses
    drift, unchecked_run = _spin_drift(scenario), 0
    for t in range(steps):
        plan = shielded.plan(poses)
        approved = plan.info["shield_status"] in APPLIED_STATUSES
        motions = plan.motions[:, 0] if plan.status in APPLIED_STATUSES else np.zeros(len(poses), dtype=np.int64)
        poses = _advance(scenario, poses, motions, rng, noise)
        obstacle, pair = _clearances(scenario, poses[:, :2])
        unchecked_run = 0 if approved else unchecked_run + 1
        where = f"{scenario.name}, {proposer}, H = {horizon}, {noise} noise, seed {seed}, step {t}"
        if approved:
            assert obstacle.min(initial=np.inf) >= (horizon - 1) * drift - TOL, where
            assert pair.min() >= 2 * (horizon - 1) * drift - TOL, where
        collided = obstacle.min(initial=np.inf) < 0 or pair.min() < 0
        if collided:
            assert unchecked_run >= horizon, where
        tally.states += 1
        tally.approved += approved
        tally.unchecked += not approved
        tally.overridden += int(plan.info["overridden"].sum())
        tally.collisions += collided
    return tally


def mask_rollout(scenario, chooser, horizon, steps, noise, seed, poses=None, tally=None):
    """Robots choosing among their masks' motions (``chooser``: uniform or seeker), both claims at every step."""
    tally = Tally() if tally is None else tally
    masker = ActionMasker(scenario, horizon=horizon)
    seeker = _Seeker(scenario)
    rng = np.random.default_rng(seed)
    poses = scenario.starts.copy() if poses is None else poses
    n = len(poses)
    drift, forced_run = _spin_drift(scenario), np.zeros(n, dtype=np.int64)
    for t in range(steps):
        safe = masker.safe(poses[None])[0]
        allowed = masker(poses[None])[0].astype(bool)
        if chooser == "uniform":
            motions = np.array([rng.choice(np.flatnonzero(row)) for row in allowed])
        else:  # the seeker's favourite where allowed, else its worst allowed alternative
            wanted = seeker.plan(poses).motions[:, 0]
            motions = np.where(allowed[np.arange(n), wanted], wanted, allowed.argmax(axis=1))
        genuine = safe[np.arange(n), motions]
        poses = _advance(scenario, poses, motions, rng, noise)
        obstacle, pair = _clearances(scenario, poses[:, :2])
        forced_run = np.where(genuine, 0, forced_run + 1)
        where = f"{scenario.name}, masks ({chooser}), H = {horizon}, {noise} noise, seed {seed}, step {t}"
        near = obstacle.min(axis=1, initial=np.inf)
        assert (near[genuine] >= (horizon - 1) * drift - TOL).all(), where
        either = genuine[:, None] | genuine[None, :]
        assert (pair[either] >= 2 * (horizon - 1) * drift - TOL).all(), where
        assert (forced_run[near < 0] >= horizon).all(), where
        i, j = np.nonzero(pair < 0)
        assert (np.minimum(forced_run[i], forced_run[j]) >= horizon).all(), where
        tally.states += 1
        tally.approved += int(genuine.all())
        tally.unchecked += int((~genuine).any())
        tally.collisions += bool((near < 0).any() or len(i))
    return tally


def _crowded(seed, n_robots, kind):
    """Robots and obstacles close together in a 2 m arena, random headings: many proposals are unsafe."""
    scenario = random_scenario(n_robots, 3, seed=seed, arena_size=2.0, min_spacing=0.13).with_overrides(**KINDS[kind])
    poses = scenario.starts.copy()
    poses[:, 2] = np.random.default_rng(seed).uniform(-np.pi, np.pi, n_robots)
    return scenario, poses


@settings(max_examples=100, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n_robots=st.integers(3, 6),
    kind=st.sampled_from(sorted(KINDS)),
    horizon=st.integers(1, 3),
    proposer=st.sampled_from(sorted(PROPOSERS)),
    noise=st.sampled_from(["adversarial", "gaussian", "uniform"]),
)
def test_the_shield_s_claims_hold_from_fuzzed_crowded_states(seed, n_robots, kind, horizon, proposer, noise):
    scenario, poses = _crowded(seed, n_robots, kind)
    tally = shield_rollout(scenario, proposer, horizon, 30, noise, seed, poses)
    if kind != "additive":
        assert tally.collisions == 0 and tally.unchecked == 0  # spinning is always safe: every step approved


@settings(max_examples=100, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n_robots=st.integers(3, 6),
    kind=st.sampled_from(sorted(KINDS)),
    horizon=st.integers(1, 3),
    chooser=st.sampled_from(["seeker", "uniform"]),
    noise=st.sampled_from(["adversarial", "gaussian", "uniform"]),
)
def test_the_masks_claims_hold_from_fuzzed_crowded_states(seed, n_robots, kind, horizon, chooser, noise):
    scenario, poses = _crowded(seed, n_robots, kind)
    tally = mask_rollout(scenario, chooser, horizon, 30, noise, seed, poses)
    if kind != "additive":
        assert tally.collisions == 0 and tally.unchecked == 0


def test_the_checks_have_work_to_do():
    """Crowded, adversarial: the shield overrides, finds no safe motion at times, and unshielded seekers collide."""
    shielded, masked = Tally(), Tally()
    for seed in range(6):
        scenario, poses = _crowded(seed, 6, "additive")
        shield_rollout(scenario, "seeker", 2, 40, "adversarial", seed, poses, shielded)
        mask_rollout(scenario, "seeker", 2, 40, "adversarial", seed, poses, masked)
    assert shielded.overridden > 0 and shielded.unchecked > 0 and masked.unchecked > 0
    scenario, poses = _crowded(0, 6, "additive")
    rng, seeker, collided = np.random.default_rng(0), _Seeker(scenario), False
    for _ in range(40):
        poses = _advance(scenario, poses, seeker.plan(poses).motions[:, 0], rng, "adversarial")
        obstacle, pair = _clearances(scenario, poses[:, :2])
        collided |= bool(obstacle.min() < 0 or pair.min() < 0)
    assert collided  # the seeker alone does collide


def test_a_longer_mask_horizon_is_the_one_step_rule_with_spinning_s_growth():
    scenario = load_scenario("crowd").with_overrides(**KINDS["additive"])
    np.testing.assert_allclose(ActionMasker(scenario, horizon=3).reach, [0.015, 0.015], rtol=1e-12)
    multiplicative = load_scenario("crowd").with_overrides(**KINDS["multiplicative"])
    assert ActionMasker(multiplicative, horizon=3).reach.tolist() == ActionMasker(multiplicative).bound.tolist()
    with pytest.raises(ValueError, match="horizon: must be > 0, got 0"):
        ActionMasker(scenario, horizon=0)


LAYOUTS = [*builtin_scenarios(), *(f"random:N=6,obstacles=4,seed={k},arena=2.5" for k in range(40, 44))]


@pytest.mark.slow
@pytest.mark.parametrize("name", LAYOUTS)
@pytest.mark.parametrize("kind", sorted(KINDS))
def test_the_claims_hold_on_every_built_in_scenario_and_generated_layouts(name, kind):
    scenario = load_scenario(name).with_overrides(**KINDS[kind])
    shielded, masked = Tally(), Tally()
    for horizon in (1, 3):
        for proposer in PROPOSERS:
            shield_rollout(scenario, proposer, horizon, 250, "adversarial", horizon, tally=shielded)
        for chooser in ("seeker", "uniform"):
            mask_rollout(scenario, chooser, horizon, 250, "adversarial", horizon, tally=masked)
    if kind != "additive":
        assert shielded.collisions == masked.collisions == shielded.unchecked == masked.unchecked == 0


def _collided(env):
    sc = env.scenario
    clear = min_clearances(env.poses[:, :2], sc.obstacle_centers, sc.obstacle_radii, sc.robot.radius)
    return min(float(c.min(initial=np.inf)) for c in clear) < 0


def test_the_shield_s_additive_guarantee_is_for_h_steps_not_forever():
    """The counterexample of the table: greedy behind the one-step shield, thesis, additive 0.05, seed 3."""
    scenario = load_scenario("thesis").with_overrides(**KINDS["additive"])
    shielded = ShieldedController(GreedyController(scenario))
    env = parallel_env(scenario, collision="continue")
    env.reset(seed=3)
    shielded.reset()
    t, unchecked_run, collided = 0, 0, False
    while not collided and t < 200:
        actions = shielded.act(env.poses)
        unchecked_run = 0 if shielded.last_plan.info["shield_status"] in APPLIED_STATUSES else unchecked_run + 1
        env.step(actions)
        t, collided = t + 1, _collided(env)
    assert collided and (t, unchecked_run) == (126, 2)  # after 2 steps without a safe joint motion (H = 1)


def test_the_env_s_one_step_masks_are_not_enough_under_additive_noise():
    """The masks' counterexample: greedy's motion where its mask allows it (else spinning), crowd, additive 0.05."""
    scenario = load_scenario("crowd").with_overrides(**KINDS["additive"])
    greedy = GreedyController(scenario)
    env = parallel_env(scenario, action_mask=True, collision="continue")
    _, infos = env.reset(seed=4)
    t, collided = 0, False
    while not collided and t < 200:
        wanted = greedy.act(env.poses)
        _, _, _, _, infos = env.step({a: m if infos[a]["action_mask"][m] else 0 for a, m in wanted.items()})
        t, collided = t + 1, _collided(env)
    assert collided and t == 95


def controller_rollout(scenario, controller, steps, noise, seed, poses):
    """``controller`` alone in closed loop (its fallback spins) under bounded errors; the steps with a collision."""
    controller.reset()
    controller.seed(seed)
    rng = np.random.default_rng(seed)
    collisions = 0
    for _ in range(steps):
        actions = controller.act(poses)
        poses = _advance(scenario, poses, np.array([actions[a] for a in controller.agents]), rng, noise)
        obstacle, pair = _clearances(scenario, poses[:, :2])
        collisions += bool(obstacle.min(initial=np.inf) < 0 or pair.min() < 0)
    return collisions


#: The controllers whose own constraints claim no collision under bounded multiplicative noise (and none).
SAFE_UNDER_MULTIPLICATIVE = {
    "robust": lambda sc: RobustMPC(sc, horizon=4, time_limit=30.0),
    "cbf": lambda sc: CBFController(sc),
    "distributed-robust": lambda sc: DistributedMPC(sc, strategy="robust", horizon=4),
    # Cantelli at epsilon = 0.1: f = 3, so the first step's margin f sqrt(Sigma_D) = 1.5 D_M (a disc has variance
    # D_M^2 / 4) and a pair's 1.5 sqrt(D_i^2 + D_j^2) are at least the robust D_M and D_i + D_j (f >= 2 sqrt 2).
    "stochastic": lambda sc: StochasticMPC(sc, horizon=4, epsilon=0.1, time_limit=30.0),
}


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    kind=st.sampled_from(["multiplicative", "none"]),
    name=st.sampled_from(sorted(SAFE_UNDER_MULTIPLICATIVE)),
    noise=st.sampled_from(["adversarial", "uniform"]),
)
def test_the_robust_designs_never_collide_from_fuzzed_crowded_states(seed, kind, name, noise):
    scenario, poses = _crowded(seed, 5, kind)
    controller = SAFE_UNDER_MULTIPLICATIVE[name](scenario)
    assert controller_rollout(scenario, controller, 40, noise, seed, poses) == 0


def test_the_gaussian_quantile_is_not_enough_under_bounded_noise():
    """f = 1.28 at epsilon = 0.1: the first step's margin 0.64 D_M is less than the error can be."""
    scenario, poses = _crowded(1, 6, "multiplicative")
    controller = StochasticMPC(scenario, horizon=4, quantile="gaussian", time_limit=30.0)
    assert controller_rollout(scenario, controller, 40, "adversarial", 1, poses) == 5


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_the_nominal_mpc_never_collides_without_disturbance_from_fuzzed_crowded_states(seed):
    scenario, poses = _crowded(seed, 5, "none")
    assert (
        controller_rollout(scenario, NominalMPC(scenario, horizon=4, time_limit=30.0), 25, "uniform", seed, poses) == 0
    )


@pytest.mark.parametrize(
    ("name", "seed", "collisions"), [("robust", 1, 19), ("distributed-robust", 1, 17), ("cbf", 7, 1)]
)
def test_under_additive_noise_spinning_drifts_and_the_robust_designs_can_collide(name, seed, collisions):
    """Spinning drifts, their constraints turn infeasible, and the fallback (all spin) guarantees nothing."""
    scenario, poses = _crowded(seed, 6, "additive")
    controller = SAFE_UNDER_MULTIPLICATIVE[name](scenario)
    assert controller_rollout(scenario, controller, 40, "adversarial", seed, poses) == collisions
