"""PPO training throughput on one core: robot-steps per second on the thesis scenario.

Learns ``--timesteps`` robot-steps with the settings of ``swarm-train`` (16 copies x 3 robots,
``n_steps = 256``, minibatch 1024, 5 epochs) and prints the rate against the issue's target
(2,000 robot-steps/s) and against a peer in the same run: the same PPO on SB3's
``DummyVecEnv`` of ``CartPole-v1`` with as many sub-environments (a cheap gymnasium env, so
the peer measures PPO's own cost). Also prints the adapter alone (random actions).

Run::

    python benchmarks/train_throughput.py [--timesteps 20000] [--curriculum]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize

from train.adapter import ParkingVecEnv, RandomScenarios
from train.policy import GoalFeatures

TARGET = 2000.0
PPO_KW = {"n_steps": 256, "batch_size": 1024, "n_epochs": 5, "device": "cpu", "seed": 0}


def ppo_rate(env: VecEnv, timesteps: int, features: bool) -> float:
    """Robot-steps (sub-environment steps) per second of ``PPO.learn``."""
    kwargs = {"net_arch": [64, 64], "activation_fn": torch.nn.Tanh}
    if features:
        kwargs["features_extractor_class"] = GoalFeatures
    model = PPO("MlpPolicy", env, policy_kwargs=kwargs, **PPO_KW)
    start = time.perf_counter()
    model.learn(timesteps)
    return model.num_timesteps / (time.perf_counter() - start)


def adapter_rate(env: ParkingVecEnv, calls: int = 2000) -> float:
    """Robot-steps per second of the adapter with random motions (no learning)."""
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 2, (calls, env.num_envs))
    env.reset()
    start = time.perf_counter()
    for a in actions:
        env.step(a)
    return calls * env.num_envs / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=20_000, help="robot-steps to learn per measurement")
    parser.add_argument("--copies", type=int, default=16, help="episode copies (sub-environments = copies x 3)")
    parser.add_argument("--curriculum", action="store_true", help="also measure the random-scenario curriculum")
    args = parser.parse_args()
    torch.set_num_threads(1)

    def parking(source) -> VecEnv:
        return VecNormalize(VecMonitor(ParkingVecEnv(source, args.copies)), norm_obs=False)

    rows = [("PPO, thesis (swarm-train settings)", ppo_rate(parking("thesis"), args.timesteps, True))]
    if args.curriculum:
        rows.append(("PPO, random curriculum", ppo_rate(parking(RandomScenarios()), args.timesteps, True)))
    peer_env = make_vec_env(lambda: gym.make("CartPole-v1"), n_envs=3 * args.copies, seed=0)
    peer = ppo_rate(peer_env, args.timesteps, False)
    rows.append(("peer: PPO, CartPole-v1 DummyVecEnv", peer))
    rows.append(("adapter alone, thesis, random motions", adapter_rate(ParkingVecEnv("thesis", args.copies))))

    print(f"torch threads: {torch.get_num_threads()}; {3 * args.copies} sub-environments; {args.timesteps} robot-steps")
    print(f"| measurement | robot-steps/s | vs target {TARGET:.0f} | vs peer |")
    print("|---|---|---|---|")
    for label, rate in rows:
        print(f"| {label} | {rate:,.0f} | {rate / TARGET:.1f}x | {rate / peer:.2f}x |")


if __name__ == "__main__":
    main()
