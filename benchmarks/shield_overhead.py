"""Safety-shield overhead per control step (SPEC section 10), against the 100 ms real-time budget.

For each case, closed-loop episodes of a proposer (the uniformly random policy; the
collision-unaware greedy law, whose proposals the shield often overrides) run behind
:class:`baselines.shield.ShieldedController` under bounded multiplicative disturbance 0.4, and
the time of the shield alone (the exact minimal-override search,
``ShieldedController.shield_ms``) is collected per step. Targets: median <= 1 ms at N = 3 and
<= 10 ms at N = 12.

    python benchmarks/shield_overhead.py
"""

from __future__ import annotations

import argparse
import platform

import numpy as np

from baselines.shield import ShieldedController
from swarm_env import load_scenario
from swarm_env.evaluation import make_controller, run_episode

CASES = (
    ("thesis", 3, 1.0),
    ("crowd", 6, None),
    ("random:N=12,obstacles=4,seed=5,arena=6", 12, 10.0),
    ("random:N=24,obstacles=6,seed=5,arena=8", 24, None),
)
BOUNDED = {"disturbance": "multiplicative", "distribution": "bounded", "magnitude": 0.4}


def measure(name: str, proposer: str, steps: int, seeds: int) -> tuple[np.ndarray, float]:
    """Shield times (ms) over ``seeds`` episodes and the share of robot-steps overridden."""
    scenario = load_scenario(name).with_overrides(**BOUNDED)
    times, overridden, robot_steps = [], 0, 0
    for seed in range(seeds):
        shielded = ShieldedController(make_controller(proposer, scenario))
        record = run_episode(shielded, scenario, seed, max_steps=steps).record
        times += shielded.shield_ms
        overridden += record["overridden_robot_steps"]
        robot_steps += record["steps"] * scenario.n_robots
    return np.asarray(times), overridden / max(robot_steps, 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--seeds", type=int, default=2)
    args = parser.parse_args()
    print(f"{platform.machine()}, Python {platform.python_version()}; shield time per step (ms)")
    print("| scenario | N | proposer | steps | overridden | median | p95 | max | target (median) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, n, target in CASES:
        for proposer in ("random", "greedy"):
            t, share = measure(name, proposer, args.steps, args.seeds)
            goal = f"<= {target:g}" if target is not None else ""
            print(
                f"| {name} | {n} | {proposer} | {len(t)} | {share:.1%} | {np.median(t):.3f} "
                f"| {np.percentile(t, 95):.3f} | {t.max():.2f} | {goal} |"
            )


if __name__ == "__main__":
    main()
