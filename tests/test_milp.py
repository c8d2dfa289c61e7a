"""``--solver milp`` (SPEC section 12): the switching program as a MILP equals the engine's optimum."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest

from baselines.milp import MILPGroupSearch, solve_joint
from baselines.mpc import NominalMPC, RobustMPC
from swarm_env.evaluation.runner import run_episode
from swarm_env.scenario import load_scenario

#: A crowded layout: robots start within each other's horizon, so coupled groups are solved.
CROWDED = "random:N=6,obstacles=1,arena=2.5,seed=5"


def _coupled_states(ctrl, count: int) -> list[np.ndarray]:
    """States of the enumeration's closed loop where a coupled group was solved."""
    sc = ctrl.scenario
    episode = run_episode(type(ctrl)(sc, time_limit=10.0), sc, 0, max_steps=220)
    states = []
    for poses in episode.trajectory[:-1]:
        if ctrl.plan(poses).info.get("groups"):
            states.append(poses)
    return states[:count]


@pytest.mark.parametrize("cls", [NominalMPC, RobustMPC])
def test_milp_reaches_the_engine_optimum_on_coupled_states(cls):
    sc = load_scenario(CROWDED).with_overrides(disturbance="multiplicative", distribution="bounded", magnitude=0.4)
    engine = cls(sc, time_limit=10.0)
    milp = cls(sc, time_limit=10.0, solver="milp")
    states = _coupled_states(engine, 3)
    assert states, "the layout must couple robots"
    for poses in states:
        exact = engine.plan(poses)
        by_milp = milp.plan(poses)
        assert by_milp.status == "optimal"
        assert by_milp.cost == pytest.approx(exact.cost, rel=1e-9, abs=1e-9)
        # All coupled pairs at once (no lazy rounds): the same optimum again.
        assert solve_joint(engine.problem, poses) == pytest.approx(exact.cost, rel=1e-9, abs=1e-9)


def test_milp_reproduces_the_engines_closed_loop():
    sc = load_scenario(CROWDED)
    engine, milp = NominalMPC(sc, time_limit=10.0), NominalMPC(sc, time_limit=10.0, solver="milp")
    a = run_episode(engine, sc, 0, max_steps=220)
    b = run_episode(milp, sc, 0, max_steps=220)
    assert milp.stats.statuses["optimal"] == len(b.trajectory) - 1
    np.testing.assert_array_equal(a.trajectory, b.trajectory)


def test_extension_point_adds_a_constraint_the_enumeration_lacks():
    """A user's constraint (the first robot of each group spins throughout) holds in the plan."""
    forced_robots: list[int] = []

    class SpinFirst(MILPGroupSearch):
        def extra_constraints(self, x: dict[int, cp.Variable]) -> list[cp.Constraint]:
            r = self.group[0]
            forced_robots.append(r)
            return [x[r][np.flatnonzero(self.cand[r] == 0)] == 1]

    sc = load_scenario(CROWDED)
    engine = NominalMPC(sc, time_limit=10.0, solver="milp")
    poses = _coupled_states(NominalMPC(sc, time_limit=10.0), 1)[0]
    free = engine.plan(poses)
    engine.group_solver = SpinFirst
    forced = engine.plan(poses)
    assert forced_robots
    assert (forced.motions[forced_robots] == 0).all()
    assert not (free.motions[forced_robots] == 0).all()  # the constraint binds
    assert forced.cost > free.cost


def test_highs_prints_nothing():
    code = (
        "from baselines.mpc import NominalMPC; from swarm_env.evaluation.runner import run_episode;"
        f"c = NominalMPC({CROWDED!r}, solver='milp', time_limit=10.0); run_episode(c, c.scenario, 0, max_steps=220)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "HiGHS" not in out.stdout + out.stderr


def test_the_solve_time_benchmark_uses_this_milp():
    # benchmarks/mpc_solve_time.py keeps no MILP of its own: its peer is solve_joint, and it
    # agrees with the engine on a coupled state.
    path = Path(__file__).resolve().parent.parent / "benchmarks" / "mpc_solve_time.py"
    spec = importlib.util.spec_from_file_location("mpc_solve_time", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    assert bench.solve_joint is solve_joint
    assert not hasattr(bench, "milp") and not hasattr(bench, "cp")
    engine = NominalMPC(CROWDED, time_limit=10.0)
    poses = _coupled_states(engine, 1)[0]
    assert bench.solve_joint(engine.problem, poses) == pytest.approx(engine.plan(poses).cost, rel=1e-9, abs=1e-9)
