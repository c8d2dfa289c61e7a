"""Memory per 1,000 robots of the batched simulator (swarm_env.batched.BatchedParking).

Two figures per scenario: the state the simulator keeps between steps (poses, noise blocks,
counters, the last measurements), and the peak of everything numpy allocates while it steps
(state plus the temporaries of one step), both measured with ``tracemalloc`` and divided by
the number of robots.

Run::

    .bench/bin/python benchmarks/memory.py
"""

from __future__ import annotations

import argparse
import gc
import tracemalloc

import numpy as np

from swarm_env.batched import BatchedParking


def measure(scenario: str, robots: int, steps: int = 5) -> tuple[int, float, float]:
    """``(num_envs, kept bytes, peak bytes)`` per 1,000 robots for about ``robots`` robots."""
    gc.collect()
    tracemalloc.start()
    sim = BatchedParking(scenario, 1, disturbance="multiplicative", distribution="gaussian")
    num_envs = max(1, robots // sim.n_robots)
    del sim
    gc.collect()
    tracemalloc.reset_peak()
    base = tracemalloc.get_traced_memory()[0]
    sim = BatchedParking(scenario, num_envs, disturbance="multiplicative", distribution="gaussian")
    sim.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, sim.scenario.robot.n_motions, (num_envs, sim.n_robots))
    for _ in range(steps):
        sim.step(actions)
    gc.collect()
    kept = tracemalloc.get_traced_memory()[0] - base
    peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()
    total = num_envs * sim.n_robots
    return num_envs, kept * 1000 / total, peak * 1000 / total


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=100_000, help="robots simulated per scenario")
    args = parser.parse_args(argv)
    print(f"{'scenario':34s} {'B':>7} {'kept / 1k robots':>18} {'peak / 1k robots':>18}")
    for scenario in ("thesis", "random:N=12,obstacles=4,seed=0,arena=5"):
        num_envs, kept, peak = measure(scenario, args.robots)
        print(f"{scenario:34s} {num_envs:>7} {kept / 2**20:15.2f} MiB {peak / 2**20:15.2f} MiB")
    print("(kept: state between steps, incl. the 64-step noise block; peak: during a step)")


if __name__ == "__main__":
    main()
