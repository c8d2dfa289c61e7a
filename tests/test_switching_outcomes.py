"""Closed-loop outcomes of the switching MPCs at ``N_p = 8``, as the seed judges them.

Episodes run through the shared evaluator (:func:`swarm_env.evaluation.runner.run_episode`: the
PettingZoo env, its seeded disturbance, collisions on the true geometry, violations of the
polytopes of eq. (10) on the true positions). To keep the suite fast, the 20-seed runs are
shortened where the outcome is decided early: robust episodes run 600 steps (the seed's robust
controller does not park; it is the collision count that is judged), random-scenario episodes
400 steps (collisions are judged, parking only reported). Full-length numbers are in the README.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from baselines.mpc import NominalMPC, RobustMPC, StochasticMPC, SwitchingMPC
from swarm_env.evaluation.runner import run_episode
from swarm_env.scenario import Scenario, load_scenario, random_scenario

THESIS = load_scenario("thesis")

# Every test here runs full closed-loop episodes (seconds to a minute each).
pytestmark = pytest.mark.slow


def run(ctrl: SwitchingMPC, sc: Scenario, seed: int = 0, max_steps: int | None = None) -> SimpleNamespace:
    """One evaluated episode, with the record's fields as attributes."""
    record = run_episode(ctrl, sc, seed, max_steps=max_steps).record
    return SimpleNamespace(
        parked_step=record["parked_step"],
        collisions=record["collisions"],
        violation_rate=record["constraint_violation_rate"],
        fallbacks=record["fallbacks"],
        final_distance=np.array(record["final_distance"]),
    )


def test_nominal_parks_the_thesis_robots_without_collision():
    out = run(NominalMPC(THESIS, horizon=8), THESIS)
    assert out.collisions == 0 and out.fallbacks == 0
    assert out.parked_step is not None and out.parked_step < THESIS.max_steps


def test_robust_never_collides_under_bounded_multiplicative_disturbance():
    sc = THESIS.with_overrides(disturbance="multiplicative", distribution="bounded", magnitude=0.4)
    ctrl = RobustMPC(sc, horizon=8)
    outcomes = [run(ctrl, sc, seed, max_steps=600) for seed in range(20)]
    assert sum(o.collisions for o in outcomes) == 0
    # The tightening (14) keeps the true positions outside the polytopes, not only the discs.
    assert max(o.violation_rate for o in outcomes) == 0.0
    assert sum(o.fallbacks for o in outcomes) == 0
    # The seed: "too conservative: fails to reach the goals"; reported, not asserted.
    print(f"robust: parked within 600 steps in {sum(o.parked_step is not None for o in outcomes)}/20")


def test_stochastic_parks_in_most_seeds_with_violations_below_epsilon():
    sc = THESIS.with_overrides(disturbance="multiplicative", distribution="gaussian", magnitude=0.4)
    epsilon = 0.1
    ctrl = StochasticMPC(sc, horizon=8, epsilon=epsilon)
    outcomes = [run(ctrl, sc, seed) for seed in range(20)]
    parked = sum(o.parked_step is not None and o.collisions == 0 for o in outcomes)
    assert parked >= 15
    rate = float(np.mean([o.violation_rate for o in outcomes]))
    assert rate <= epsilon
    print(f"stochastic: parked {parked}/20, empirical per-step violation rate {rate:.5f} (epsilon {epsilon})")


def test_terminal_cost_lets_the_stochastic_controller_park_every_seed():
    # Without it some seeds stall behind an obstacle (README); the geodesic cost-to-go removes
    # those local minima of the short horizon.
    sc = THESIS.with_overrides(disturbance="multiplicative", distribution="gaussian", magnitude=0.4)
    ctrl = StochasticMPC(sc, horizon=8, terminal_cost=True)
    outcomes = [run(ctrl, sc, seed) for seed in range(20)]
    assert all(o.parked_step is not None and o.collisions == 0 for o in outcomes)


@pytest.mark.parametrize("name", ["swap", "gap", "crowd"])
def test_nominal_generalises_to_the_builtin_scenarios(name):
    sc = load_scenario(name)
    out = run(NominalMPC(sc, horizon=8), sc)
    assert out.collisions == 0
    assert out.parked_step is not None, out.final_distance


def test_nominal_never_collides_on_random_scenarios():
    parked = 0
    for seed in range(20):
        sc = random_scenario(3 + seed % 4, 2 + seed % 3, seed=seed)
        out = run(NominalMPC(sc, horizon=8), sc, seed, max_steps=400)
        assert out.collisions == 0, seed
        assert out.violation_rate == 0.0, seed
        parked += out.parked_step is not None
    print(f"nominal on random scenarios: parked within 400 steps in {parked}/20")
