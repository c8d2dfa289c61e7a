"""ParallelEnv steps/s: swarm_env's thesis scenario against MPE2's ``simple_spread_v3`` and navground_learning (N = 3).

Every env steps with random actions drawn beforehand (so the timing is the env's ``step``, not
the sampler), without resets (no episode ends within the timed steps), in alternating rounds
of the same run; the best round of each is compared (the least disturbed by other load).

The navground_learning peer is the nearest task its PettingZoo env can express: our thesis
layout (three robots of radius 0.055 m, navground's two-wheel differential drive with
``wheel_axis = 0.105`` m and ``max_speed = 0.2`` m/s, the two obstacles, the goals as
waypoints, ``time_step = 0.1`` s) in navground's simulator, with its default continuous
velocity actions (a ``Box(-1, 1, (2,))`` per agent) and observations from a ``Discs`` sensor
(the two nearest discs) plus the target's direction and distance. It simulates continuous
wheel commands where ours applies finite motions, so the ratio compares two envs' costs per
step, not the same computation.

A missing peer (``mpe2==1.1.1``, ``navground_learning==0.2.0``, the bench extra) fails the run:
a figure alone says nothing.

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


#: The thesis layout as a navground scenario (the agents' behaviour is unused: the actions drive them).
_NAVGROUND_SCENARIO = """
type: ''
obstacles:
  - {position: [0.3, 0.9], radius: 0.15}
  - {position: [-0.6, -0.7], radius: 0.15}
groups:
  - type: thymio
    number: 3
    radius: 0.055
    control_period: 0.1
    kinematics: {type: 2WDiff, wheel_axis: 0.105, max_speed: 0.2}
    behavior: {type: Dummy, optimal_speed: 0.17}
    position: {sampler: sequence, values: [[-1.6, -1.6], [1.2, 1.4], [-1.6, -0.4]]}
    orientation: 0.0
    task:
      type: Waypoints
      tolerance: 0.05
      waypoints: {sampler: sequence, values: [[[1.2, 1.3]], [[-1.6, -0.6]], [[1.2, -0.8]]]}
"""
_NAVGROUND_SENSOR = "{type: Discs, number: 2, range: 5.0, max_speed: 0.2, max_radius: 0.15}"


def _navground_learning(n_steps: int) -> tuple[Callable[[], float], str]:
    try:
        from navground import sim
        from navground.learning import ControlActionConfig, DefaultObservationConfig
        from navground.learning.parallel_env import shared_parallel_env
    except ImportError as err:
        raise SystemExit(
            f"navground_learning missing ({err}): install the bench extra (navground_learning==0.2.0), "
            "see benchmarks/README.md"
        ) from None
    env = shared_parallel_env(
        scenario=sim.load_scenario(_NAVGROUND_SCENARIO),
        sensor=sim.load_state_estimation(_NAVGROUND_SENSOR),
        action=ControlActionConfig(),
        observation=DefaultObservationConfig(flat=True, include_target_direction=True, include_target_distance=True),
        time_step=0.1,
        terminate_if_idle=False,
        terminate_on_success=False,
        terminate_on_failure=False,
    )
    env.reset(seed=0)
    agents = list(env.possible_agents)
    shape = env.action_space(agents[0]).shape
    draws = np.random.default_rng(0).uniform(-1.0, 1.0, size=(n_steps, len(agents), *shape)).astype(np.float32)
    actions = [dict(zip(agents, row, strict=True)) for row in draws]
    return (lambda: _timed_steps(env, actions)), "navground_learning parallel env (N=3)"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="steps per round")
    parser.add_argument("--rounds", type=int, default=5, help="alternating rounds per env")
    args = parser.parse_args(argv)
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}")
    runners = [_ours(args.steps), _mpe2(args.steps), _navground_learning(args.steps)]
    best = [0.0] * len(runners)
    for _ in range(args.rounds):
        for k, (run, _name) in enumerate(runners):
            best[k] = max(best[k], run())
    for (_run, name), rate in zip(runners, best, strict=True):
        print(f"{name:40s} {rate:12,.0f} steps/s")
    print(f"ratio swarm_env / MPE2: {best[0] / best[1]:.1f}x (target >= 6x)")
    print(f"ratio swarm_env / navground_learning: {best[0] / best[2]:.1f}x")


if __name__ == "__main__":
    main()
