"""Solve time per control step of the tube MPC (SPEC 5.4, section 8).

1. Thesis scenario, no disturbance, ``D_p = 0.4 T a_1``, ``N_p = 20``: one closed-loop episode
   until every robot is parked; median / p95 / max of ``Controller.act`` (auxiliary law,
   carrot, parameter update and the cvxpy solve) against the target median of 5 ms, and the
   solver's own time (``problem.solver_stats.solve_time``).
2. ``N = 12`` robots from ``random_scenario`` (3 obstacles, 6 m arena): p95 against the
   real-time budget ``T = 100 ms``.

Peer in the same run: the same controller with OSQP first (``solver="osqp"``).

Run: ``python benchmarks/tube_solve_time.py [--steps 300] [--seed 0]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from baselines.tube import TubeMPC
from swarm_env.dynamics import disturbed_step
from swarm_env.scenario import Scenario, load_scenario, random_scenario

TARGET_MEDIAN_MS = 5.0
BUDGET_MS = 100.0


def episode(controller: TubeMPC, scenario: Scenario, steps: int) -> tuple[np.ndarray, np.ndarray, int | None]:
    """Closed loop for ``steps`` steps or until parked: act times (ms), solver times (ms), parked step."""
    controller.reset()
    poses = scenario.starts.copy()
    v, omega = scenario.robot.v, scenario.robot.omega
    solver_ms = []
    parked = None
    for k in range(steps):
        actions = controller.act(poses)
        stats = controller.problem.solver_stats
        solver_ms.append(1e3 * stats.solve_time if stats is not None and stats.solve_time is not None else np.nan)
        modes = np.array([actions[a] for a in controller.agents])
        poses = disturbed_step(poses, v[modes], omega[modes], scenario.dt, scenario.disturbance, None)
        if np.all(np.linalg.norm(poses[:, :2] - scenario.goals, axis=1) <= scenario.goal_tolerance):
            parked = k + 1
            break
    return np.asarray(controller.stats.solve_times_ms), np.asarray(solver_ms), parked


def report(label: str, act_ms: np.ndarray, solver_ms: np.ndarray, limit: str, ok: bool) -> None:
    print(
        f"{label:<28} steps {len(act_ms):5d}  act median {np.median(act_ms):6.2f}  p95 {np.percentile(act_ms, 95):6.2f}"
        f"  max {act_ms.max():7.2f} ms  | solver median {np.nanmedian(solver_ms):5.2f} ms  | {limit}: "
        f"{'OK' if ok else 'OVER'}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300, help="control steps of the N = 12 episode")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random N = 12 layout")
    args = parser.parse_args()

    thesis = load_scenario("thesis")
    medians = {}
    for solver in ("clarabel", "osqp"):
        start = time.perf_counter()
        controller = TubeMPC(thesis, solver=solver)
        build = time.perf_counter() - start
        act_ms, solver_ms, parked = episode(controller, thesis, thesis.max_steps)
        medians[solver] = float(np.median(act_ms))
        fallbacks = controller.stats.fallbacks
        print(f"thesis / {solver}: build {build:.2f} s, parked at step {parked}, fallbacks {fallbacks}")
        median_ok = np.median(act_ms) <= TARGET_MEDIAN_MS
        report(f"thesis N=3 ({solver})", act_ms, solver_ms, f"median <= {TARGET_MEDIAN_MS} ms", median_ok)
    print(f"thesis: clarabel / osqp median ratio {medians['clarabel'] / medians['osqp']:.2f}")

    crowd = random_scenario(n_robots=12, n_obstacles=3, seed=args.seed, arena_size=6.0)
    for solver in ("clarabel", "osqp"):
        controller = TubeMPC(crowd, solver=solver)
        act_ms, solver_ms, _ = episode(controller, crowd, args.steps)
        p95 = np.percentile(act_ms, 95)
        report(f"random N=12 ({solver})", act_ms, solver_ms, f"p95 <= T = {BUDGET_MS:.0f} ms", p95 <= BUDGET_MS)
        print(f"  fallbacks {controller.stats.fallbacks}, p95 / budget {p95 / BUDGET_MS:.3f}")


if __name__ == "__main__":
    main()
