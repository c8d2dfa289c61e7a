"""Sweep throughput: the same episodes with 1 and with 2 worker processes, in one run.

Runs ``--episodes`` episodes of one controller (default: the robust MPC on the thesis scenario
under bounded multiplicative disturbance 0.4, full length) through
:func:`swarm_env.evaluation.sweep.run_sweep`, alternating ``workers = 1`` and ``workers = N``
in rounds, and prints episodes/s of each, the speed-up, and the time a 1,000-episode sweep
takes at each rate. Worker start-up (spawned processes import the package) is inside the
timing, as a user's sweep pays it. Outcomes are checked equal between the two.

    python benchmarks/sweep_throughput.py --episodes 40 --rounds 2
"""

from __future__ import annotations

import argparse
import platform
import time

from swarm_env.evaluation.sweep import default_workers, grid, run_sweep

TIMING = {"solve_time_ms", "step_solve_ms"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default="robust")
    parser.add_argument("--scenario", default="thesis")
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--workers", type=int, default=default_workers(), help="the parallel side (default: cores)")
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    disturbance = {"disturbance": "multiplicative", "distribution": "bounded", "magnitude": 0.4}
    tasks = grid(
        [args.controller], [(args.scenario, [args.scenario])], range(args.episodes), lambda _: {}, disturbance, None
    )
    print(f"{platform.machine()}, Python {platform.python_version()}, {default_workers()} cores")
    best: dict[int, float] = {}
    outcomes: dict[int, list] = {}
    for _ in range(args.rounds):
        for workers in (1, args.workers):
            start = time.perf_counter()
            lines = run_sweep(tasks, workers=workers, show_progress=False)
            elapsed = time.perf_counter() - start
            best[workers] = min(best.get(workers, float("inf")), elapsed)
            outcomes[workers] = [{k: v for k, v in line.items() if k not in TIMING} for line in lines]
            print(f"  workers={workers}: {elapsed:.1f} s for {args.episodes} episodes")
    if outcomes[1] != outcomes[args.workers]:
        raise SystemExit("outcomes differ between worker counts")
    for workers, seconds in best.items():
        rate = args.episodes / seconds
        print(f"workers={workers}: {rate:.2f} episodes/s; 1,000 episodes in {1000 / rate / 60:.1f} min")
    print(f"speed-up {args.workers} workers / 1: {best[1] / best[args.workers]:.2f}x (target >= 1.6x on 2 cores)")


if __name__ == "__main__":
    main()
