"""TorchRL robot-steps/s: the native batched env against TorchRL's PettingZooWrapper over the ParallelEnv.

Both run the thesis scenario (N = 3) with random motions drawn beforehand, stepped the way
TorchRL's collectors step an env (``step_and_maybe_reset``, so episode ends are reset
inside the timed loop), torch on one CPU thread:

- native: :class:`swarm_env.torchrl.BatchedParkingEnv` with ``B`` episodes in its batch;
- wrapper: ``torchrl.envs.PettingZooWrapper`` over one :func:`swarm_env.parking_v0.parallel_env`
  (what a TorchRL or BenchMARL user gets without the native env), state returned, no masks.

Rounds alternate between the two in the same run; every round is printed, then the best of
each (the least disturbed by other load) and their ratio.

Run (extra ``torchrl``)::

    .venv/bin/python benchmarks/torchrl_throughput.py --num-envs 1024 --rounds 3
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

POOL = 32  # distinct random action sets, cycled


def _imports() -> tuple:
    try:
        import torch
        import torchrl
        from torchrl.envs import PettingZooWrapper
    except ImportError as err:
        raise SystemExit(f"TorchRL missing ({err}): install the torchrl extra (pip install -e '.[torchrl]')") from None
    return torch, torchrl, PettingZooWrapper


def _rate(env, pool: list, robots: int, seconds: float) -> float:
    """Robot-steps per second of ``env`` stepped with the action tensors of ``pool`` for about ``seconds``."""
    td = env.reset()
    td.set(("robot", "action"), pool[0])
    _, td = env.step_and_maybe_reset(td)  # warm-up
    n, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        td.set(("robot", "action"), pool[n % POOL])
        _, td = env.step_and_maybe_reset(td)
        n += 1
    return n * robots / elapsed


def main(argv: list[str] | None = None) -> None:
    """Measure and print both paths, round by round, and the ratio of the best rounds."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--num-envs", type=int, default=1024, help="B of the native env (default: 1024)")
    parser.add_argument("--seconds", type=float, default=3.0, help="length of one timed round (default: 3)")
    parser.add_argument("--rounds", type=int, default=3, help="rounds of each path, alternating (default: 3)")
    args = parser.parse_args(argv)
    torch, torchrl, pettingzoo_wrapper = _imports()
    from swarm_env.parking_v0 import parallel_env
    from swarm_env.torchrl import BatchedParkingEnv

    torch.set_num_threads(1)
    native = BatchedParkingEnv("thesis", num_envs=args.num_envs, seed=0)
    wrapped = pettingzoo_wrapper(
        parallel_env("thesis"), group_map={"robot": ["robot_0", "robot_1", "robot_2"]}, return_state=True, seed=0
    )
    n = native.n_robots
    rng = np.random.default_rng(0)
    native_pool = [torch.from_numpy(rng.integers(0, 2, (args.num_envs, n))) for _ in range(POOL)]
    wrapped_pool = [torch.from_numpy(rng.integers(0, 2, n)) for _ in range(POOL)]
    print(f"python {platform.python_version()}, torch {torch.__version__}, torchrl {torchrl.__version__}, 1 thread")
    best = {"native": 0.0, "wrapper": 0.0}
    for r in range(args.rounds):
        ours = _rate(native, native_pool, args.num_envs * n, args.seconds)
        theirs = _rate(wrapped, wrapped_pool, n, args.seconds)
        best["native"], best["wrapper"] = max(best["native"], ours), max(best["wrapper"], theirs)
        print(f"round {r + 1}: native B={args.num_envs} {ours:,.0f} robot-steps/s, PettingZooWrapper {theirs:,.0f}")
    print(
        f"best: native {best['native']:,.0f} robot-steps/s, PettingZooWrapper {best['wrapper']:,.0f} robot-steps/s, "
        f"ratio {best['native'] / best['wrapper']:.0f}x"
    )


if __name__ == "__main__":
    main()
