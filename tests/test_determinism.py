"""Determinism across processes: the same seed gives the same bits in a fresh interpreter.

Each run is a separate ``python`` process with a different ``PYTHONHASHSEED`` (so set and dict
orders, module import order and any accidental use of unseeded global state differ); the
closed-loop trajectories of a disturbed MPC episode and of random-action env episodes must hash
the same. This is what lets a sweep run episodes in any process, on any worker.
"""

import os
import subprocess
import sys

import pytest

CODE = """
import hashlib, sys
import numpy as np
from swarm_env import load_scenario, parallel_env
from swarm_env.evaluation import make_controller, run_episode

scenario = load_scenario("thesis").with_overrides(
    disturbance="multiplicative", distribution="gaussian", magnitude=0.4, max_steps=40
)
digest = hashlib.sha256()
for seed in (0, 7):
    episode = run_episode(make_controller("stochastic", scenario, time_limit=30.0), scenario, seed=seed)
    digest.update(episode.trajectory.tobytes())
env = parallel_env("crowd", disturbance="additive", distribution="gaussian", magnitude=0.05, max_steps=50)
rng = np.random.default_rng(3)
observations, _ = env.reset(seed=11)
while env.agents:
    observations, *_ = env.step({a: int(rng.integers(env.action_space(a).n)) for a in env.agents})
    digest.update(np.stack([observations[a] for a in sorted(observations)]).tobytes())
print(digest.hexdigest())
"""


def _run(hash_seed: str) -> str:
    env = {**os.environ, "PYTHONHASHSEED": hash_seed, "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        [sys.executable, "-c", CODE], capture_output=True, text=True, env=env, timeout=300, check=False
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip()


@pytest.mark.slow
def test_episodes_hash_the_same_in_fresh_processes():
    first, second = _run("0"), _run("12345")
    assert len(first) == 64 and first == second
