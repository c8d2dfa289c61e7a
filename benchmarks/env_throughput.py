"""ParallelEnv steps/s: swarm_env's thesis scenario against MPE2's ``simple_spread_v3`` (N = 3).

Both envs step with random actions drawn beforehand (so the timing is the env's ``step``, not
the sampler), without resets (no episode ends within the timed steps), in alternating rounds
of the same run; the best round of each is compared (the least disturbed by other load).

A missing peer (``mpe2==1.1.1``, the bench extra) fails the run: a figure alone says nothing.

Run (peers in their own venv, see benchmarks/README.md)::

    .bench/bin/python benchmarks/env_throughput.py
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Callable

import numpy as np

from swarm_env.parking_v0 import parallel_env


def _timed_steps(env, actions: list[dict]) -> float:
    """Steps per second of ``env.step`` over the prepared ``actions``."""
    start = time.perf_counter()
    for action in actions:
        env.step(action)
    return len(actions) / (time.perf_counter() - start)


def _random_actions(env, n_steps: int, seed: int) -> list[dict]:
    rng = np.random.default_rng(seed)
    agents = list(env.possible_agents)
    sizes = [int(env.action_space(a).n) for a in agents]
    draws = rng.integers(0, np.array(sizes), size=(n_steps, len(agents)))
    return [dict(zip(agents, row.tolist(), strict=True)) for row in draws]


def _ours(n_steps: int) -> tuple[Callable[[], float], str]:
    env = parallel_env("thesis", collision="continue", max_steps=10**9)
    env.reset(seed=0)
    actions = _random_actions(env, n_steps, 0)
    return (lambda: _timed_steps(env, actions)), "swarm_env parking_v0 (thesis, N=3)"


def _mpe2(n_steps: int) -> tuple[Callable[[], float], str]:
    try:
        from mpe2 import simple_spread_v3
    except ImportError as err:
        raise SystemExit(
            f"MPE2 missing ({err}): install the bench extra (mpe2==1.1.1) in its own venv, see benchmarks/README.md"
        ) from None
    env = simple_spread_v3.parallel_env(N=3, max_cycles=10**9, continuous_actions=False)
    env.reset(seed=0)
    actions = _random_actions(env, n_steps, 0)
    return (lambda: _timed_steps(env, actions)), "MPE2 simple_spread_v3 (N=3)"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="steps per round")
    parser.add_argument("--rounds", type=int, default=5, help="alternating rounds per env")
    args = parser.parse_args(argv)
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}")
    runners = [_ours(args.steps), _mpe2(args.steps)]
    best = [0.0] * len(runners)
    for _ in range(args.rounds):
        for k, (run, _name) in enumerate(runners):
            best[k] = max(best[k], run())
    for (_run, name), rate in zip(runners, best, strict=True):
        print(f"{name:40s} {rate:12,.0f} steps/s")
    print(f"ratio swarm_env / MPE2: {best[0] / best[1]:.1f}x (target >= 6x)")


if __name__ == "__main__":
    main()
