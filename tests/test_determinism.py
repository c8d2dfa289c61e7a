"""Determinism across processes and machine load: the same seed gives the same bits.

Each run is a separate ``python`` process with a different ``PYTHONHASHSEED`` (so set and dict
orders, module import order and any accidental use of unseeded global state differ); the
closed-loop trajectories of a disturbed MPC episode and of random-action env episodes must hash
the same. This is what lets a sweep run episodes in any process, on any worker. And an episode
run while other processes keep every core busy gives the episode line of an idle run: the
switching engine's budget is a node count, not wall time.
"""

import multiprocessing
import os
import subprocess
import sys
from contextlib import contextmanager

import pytest

from swarm_env.evaluation.sweep import EpisodeTask, default_workers, run_task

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
    episode = run_episode(make_controller("stochastic", scenario), scenario, seed=seed)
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


def _burn(stop) -> None:
    while not stop.is_set():
        pass


@contextmanager
def busy_cores(count: int):
    """``count`` processes spinning on the CPU until the block ends."""
    context = multiprocessing.get_context("fork")
    stop = context.Event()
    burners = [context.Process(target=_burn, args=(stop,)) for _ in range(count)]
    for burner in burners:
        burner.start()
    try:
        yield
    finally:
        stop.set()
        for burner in burners:
            burner.join(timeout=10)
            if burner.is_alive():
                burner.kill()
                burner.join()


@pytest.mark.slow
def test_an_episode_under_load_gives_the_line_of_an_idle_run():
    # crowd, nominal: steps 188 to 191 search 880 to 4,073 nodes, hundreds of ms on a loaded
    # core, so that a wall-clock budget would end their searches early under load
    task = EpisodeTask("nominal", "crowd", "crowd", 0, {}, {}, 195)
    timing = {"solve_time_ms", "step_solve_ms"}
    idle = run_task(task)
    with busy_cores(2 * default_workers()):
        loaded = run_task(task)
    assert {k: v for k, v in loaded.items() if k not in timing} == {k: v for k, v in idle.items() if k not in timing}
    assert idle["statuses"] == {"optimal": 195}
