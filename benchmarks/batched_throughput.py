"""Batched robot-steps/s: swarm_env's BatchedParking against VMAS ``diff_drive`` on CPU.

``B`` episodes of the thesis scenario (N = 3) step together with random motions drawn
beforehand; VMAS's ``diff_drive`` scenario (its default 2 agents) steps ``B`` environments
with random continuous actions drawn beforehand, torch on one CPU thread (numpy here runs on
one thread too). Rounds alternate between the two in the same run; the best round of each is
kept (the least disturbed by other load) and the ratio printed per ``B``.

A missing peer (``vmas==1.5.2``, the bench extra) fails the run: a figure alone says nothing.

Run (peers in their own venv, see benchmarks/README.md)::

    .bench/bin/python benchmarks/batched_throughput.py
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Callable

import numpy as np

from swarm_env.batched import BatchedParking

POOL = 32  # distinct random action sets, cycled


def _rate(step: Callable[[int], None], robots: int, seconds: float) -> float:
    """Robot-steps per second of ``step`` over about ``seconds``."""
    step(0)  # warm-up
    n, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        step(n % POOL)
        n += 1
    return n * robots / elapsed


def _ours(num_envs: int, disturbance: str) -> tuple[Callable[[int], None], int]:
    kwargs = {} if disturbance == "none" else {"disturbance": "multiplicative", "distribution": "gaussian"}
    sim = BatchedParking("thesis", num_envs, **kwargs)
    sim.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 2, (POOL, num_envs, sim.n_robots))
    return (lambda k: sim.step(actions[k])), num_envs * sim.n_robots


def _vmas(num_envs: int) -> tuple[Callable[[int], None], int]:
    try:
        import torch
        import vmas
    except ImportError as err:
        raise SystemExit(
            f"VMAS missing ({err}): install the bench extra (vmas==1.5.2) in its own venv, see benchmarks/README.md"
        ) from None
    torch.set_num_threads(1)
    env = vmas.make_env("diff_drive", num_envs=num_envs, device="cpu", continuous_actions=True, seed=0)
    env.reset()
    generator = torch.Generator().manual_seed(0)
    pool = [
        [torch.rand((num_envs, env.get_agent_action_size(a)), generator=generator) * 2 - 1 for a in env.agents]
        for _ in range(POOL)
    ]
    return (lambda k: env.step(pool[k])), num_envs * env.n_agents


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024])
    parser.add_argument("--seconds", type=float, default=1.0, help="time per round")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args(argv)
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}")
    header = f"{'B':>6} {'ours, no noise':>16} {'ours, gaussian':>16} {'VMAS diff_drive':>16} {'ratio':>8}"
    print(header + "   (robot-steps/s)")
    for num_envs in args.batches:
        runners = {"none": _ours(num_envs, "none"), "gaussian": _ours(num_envs, "gaussian"), "vmas": _vmas(num_envs)}
        best = dict.fromkeys(runners, 0.0)
        for _ in range(args.rounds):
            for name, (step, robots) in runners.items():
                best[name] = max(best[name], _rate(step, robots, args.seconds))
        ratio = best["none"] / best["vmas"]
        print(f"{num_envs:>6} {best['none']:16,.0f} {best['gaussian']:16,.0f} {best['vmas']:16,.0f} {ratio:7.1f}x")
    print("target: ratio >= 3x at B = 1024")


if __name__ == "__main__":
    main()
