"""Solve time per control step of the switching MPCs (SPEC 5.1-5.3, section 8).

1. Thesis scenario, ``N_p = 8``: one closed-loop episode per controller (nominal without
   disturbance, robust under bounded and stochastic under gaussian multiplicative disturbance
   of magnitude 0.4, the seed's experiments); median / p95 / max of ``Controller.act``.
2. Random scenarios ``N = 3, 6, 12, 24`` (nominal, ``N_p = 8``): p95 against the real-time
   budget ``T = 100 ms``.
3. Peers on states of those runs: a vectorised brute force over all ``256^N`` joint sequences
   (pair tables ``256 x 256`` then one broadcast minimum; only ``N = 3`` fits in memory), and a
   naive MILP in cvxpy + HiGHS (one-hot sequence selection, big-M face binaries per coupled
   pair and step), both checked to reach the engine's objective.

Run: ``python benchmarks/mpc_solve_time.py [--steps 300] [--seeds 2] [--peer-states 10]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from baselines.milp import solve_joint
from baselines.mpc import NominalMPC, RobustMPC, StochasticMPC, SwitchingMPC
from swarm_env.evaluation.runner import run_episode
from swarm_env.scenario import Scenario, load_scenario, random_scenario

BUDGET_MS = 100.0


def closed_loop(ctrl: SwitchingMPC, sc: Scenario, steps: int, seed: int) -> tuple[list[float], list[np.ndarray]]:
    """Run ``steps`` control steps (or until parked) in the shared evaluator's loop.

    Returns the solve times (ms) and the visited states.
    """
    episode = run_episode(ctrl, sc, seed, max_steps=steps)
    return list(ctrl.stats.solve_times_ms), list(episode.trajectory[:-1])


def brute_force(ctrl: SwitchingMPC, poses: np.ndarray) -> float:
    """Joint optimum by exhaustive enumeration: pair tables, then a ``S^N`` broadcast minimum."""
    positions = ctrl.problem.predict(poses)
    costs = np.where(ctrl.problem.obstacle_feasible(poses, positions), ctrl.problem.sequence_costs(positions), np.inf)
    n, s = costs.shape
    total = np.zeros((s,) * n)
    for i in range(n):
        total = total + costs[i].reshape((1,) * i + (s,) + (1,) * (n - i - 1))
    for i in range(n):
        for j in range(i + 1, n):
            unc = ctrl.problem.uncertainty
            ok = ctrl.problem.pair_feasible(
                positions[i][:, None], unc[:, None], positions[j][None, :], unc[None, :]
            )  # (S, S)
            shape = [1] * n
            shape[i] = shape[j] = s
            total = np.where(ok.reshape(shape), total, np.inf)
    return float(total.min())


def _time(fn, *args) -> tuple[float, float]:
    start = time.perf_counter()
    value = fn(*args)
    return (time.perf_counter() - start) * 1e3, value


def _stats(times: list[float]) -> tuple[float, float, float]:
    t = np.asarray(times)
    return float(np.median(t)), float(np.percentile(t, 95)), float(t.max())


def _peer_states(ctrl: SwitchingMPC, states: list[np.ndarray], count: int) -> list[np.ndarray]:
    """States where robots are coupled (the hard ones) first, then evenly spaced ones."""
    coupled = []
    for p in states:
        positions = ctrl.problem.predict(p)
        if ctrl.problem.coupled_pairs(positions, ctrl.problem.obstacle_feasible(p, positions)):
            coupled.append(p)
    chosen = coupled[:: max(1, len(coupled) // max(1, count // 2))][: count // 2]
    chosen += states[:: max(1, len(states) // (count - len(chosen)))][: count - len(chosen)]
    return chosen


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300, help="closed-loop steps per random scenario")
    parser.add_argument("--seeds", type=int, default=2, help="random scenarios per N")
    parser.add_argument("--peer-states", type=int, default=10, help="states per peer measurement")
    args = parser.parse_args()

    thesis = load_scenario("thesis")
    bounded = thesis.with_overrides(disturbance="multiplicative", distribution="bounded", magnitude=0.4)
    gaussian = thesis.with_overrides(disturbance="multiplicative", distribution="gaussian", magnitude=0.4)
    print("## Thesis scenario, N_p = 8 (one closed-loop episode each; ms per control step)\n")
    print("| controller | disturbance | steps | median | p95 | max | target |")
    print("|---|---|---|---|---|---|---|")
    runs = {}
    for cls, sc, label in (
        (NominalMPC, thesis, "none"),
        (RobustMPC, bounded, "bounded 0.4"),
        (StochasticMPC, gaussian, "gaussian 0.4"),
    ):
        ctrl = cls(sc)
        times, states = closed_loop(ctrl, sc, sc.max_steps, seed=0)
        runs[cls.name] = (ctrl, states)
        med, p95, mx = _stats(times)
        ok = "ok" if med <= 2 and p95 <= 10 else "MISSED"
        print(f"| {cls.name} | {label} | {len(times)} | {med:.3f} | {p95:.3f} | {mx:.2f} | {ok} (2 / 10) |")

    print("\n## Random scenarios (nominal, N_p = 8), against T = 100 ms; peers on sampled states\n")
    print(
        "| N | obstacles | steps | median | p95 | max | p95 / T | time limit hit | engine on peer states "
        "| brute force | MILP (HiGHS) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    cases = [(3, 2), (6, 3), (12, 4), (24, 6)]
    for n, k in cases:
        times, hits, samples = [], 0, []
        for seed in range(args.seeds):
            sc = random_scenario(n, k, seed=seed)  # the default arena grows with N: 8 m at N = 24
            ctrl = NominalMPC(sc)
            t, states = closed_loop(ctrl, sc, args.steps, seed)
            times += t
            hits += ctrl.stats.statuses.get("time_limit", 0)
            samples += [(ctrl, p) for p in _peer_states(ctrl, states, max(2, args.peer_states // args.seeds))]
        med, p95, mx = _stats(times)
        engine_t, bf_t, milp_t, agree = [], [], [], True
        for ctrl, p in samples:
            t_e, plan = _time(ctrl.plan, p)
            engine_t.append(t_e)
            if n <= 3:
                t_b, value = _time(brute_force, ctrl, p)
                bf_t.append(t_b)
                agree &= abs(value - plan.cost) <= 1e-9 or not np.isfinite(plan.cost)
            if n <= 6:
                t_m, value = _time(solve_joint, ctrl.problem, p)
                milp_t.append(t_m)
                agree &= abs(value - plan.cost) <= 1e-6 * max(1.0, abs(plan.cost))
        bf = f"{np.median(bf_t):.0f} ms" if bf_t else "n/a (256^N joint)"
        mi = f"{np.median(milp_t):.0f} ms" if milp_t else "not run"
        print(
            f"| {n} | {k} | {len(times)} | {med:.2f} | {p95:.2f} | {mx:.1f} | {p95 / BUDGET_MS:.2f} | {hits} "
            f"| {np.median(engine_t):.2f} ms | {bf} | {mi} |"
        )
        if not agree:
            print(f"\nWARNING: a peer disagrees with the engine's objective at N = {n}\n")
    print("\nPeers: median over the sampled states (half of them with coupled robots); both peers")
    print("reach the engine's objective on every sampled state unless a WARNING says otherwise.")


if __name__ == "__main__":
    main()
