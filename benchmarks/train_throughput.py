"""PPO training throughput on one core: robot-steps per second on the thesis scenario.

Learns ``--timesteps`` robot-steps with the settings of ``swarm-train`` (16 copies x 3 robots,
``n_steps = 256``, minibatch 1024, 5 epochs) and prints the rate against the issue's target
(2,000 robot-steps/s) and against a peer in the same run: the same PPO on SB3's
``DummyVecEnv`` of ``CartPole-v1`` with as many sub-environments (a cheap gymnasium env, so
the peer measures PPO's own cost). Also prints the adapter alone (random actions).

``--safety`` adds what safe training costs, under the seed's multiplicative disturbance
(bounded, 0.4): MaskablePPO on the adapter with ``action_mask=True``, PPO behind the shield
(:class:`train.safety.ShieldedVecEnv`), and the adapter alone with masks, and with masks and
the shield.

Run::

    python benchmarks/train_throughput.py [--timesteps 20000] [--curriculum] [--safety]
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


MULT = {"disturbance": "multiplicative", "distribution": "bounded", "magnitude": 0.4}


def ppo_rate(env: VecEnv, timesteps: int, features: bool, algorithm: type = PPO) -> float:
    """Robot-steps (sub-environment steps) per second of ``algorithm.learn`` (PPO or MaskablePPO)."""
    kwargs = {"net_arch": [64, 64], "activation_fn": torch.nn.Tanh}
    if features:
        kwargs["features_extractor_class"] = GoalFeatures
    model = algorithm("MlpPolicy", env, policy_kwargs=kwargs, **PPO_KW)
    start = time.perf_counter()
    model.learn(timesteps)
    return model.num_timesteps / (time.perf_counter() - start)


def adapter_rate(env: VecEnv, calls: int = 2000) -> float:
    """Robot-steps per second of the adapter with random motions (no learning)."""
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 2, (calls, env.num_envs))
    env.reset()
    start = time.perf_counter()
    for a in actions:
        env.step(a)
    return calls * env.num_envs / (time.perf_counter() - start)


def safety_rows(copies: int, timesteps: int) -> list[tuple[str, float]]:
    """Rates of safe training under multiplicative 0.4 on the thesis scenario (``--safety``)."""
    from sb3_contrib import MaskablePPO

    from train.safety import ShieldedVecEnv

    def masked() -> ParkingVecEnv:
        return ParkingVecEnv("thesis", copies, action_mask=True, **MULT)

    def wrapped(env: VecEnv) -> VecEnv:
        return VecNormalize(VecMonitor(env), norm_obs=False)

    return [
        ("MaskablePPO, thesis, mult 0.4, masks", ppo_rate(wrapped(masked()), timesteps, True, MaskablePPO)),
        ("PPO + shield, thesis, mult 0.4", ppo_rate(wrapped(ShieldedVecEnv(masked())), timesteps, True)),
        ("adapter alone, mult 0.4, random motions", adapter_rate(ParkingVecEnv("thesis", copies, **MULT))),
        ("adapter alone, mult 0.4, masks", adapter_rate(masked())),
        ("adapter alone, mult 0.4, masks + shield", adapter_rate(ShieldedVecEnv(masked()))),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=20_000, help="robot-steps to learn per measurement")
    parser.add_argument("--copies", type=int, default=16, help="episode copies (sub-environments = copies x 3)")
    parser.add_argument("--curriculum", action="store_true", help="also measure the random-scenario curriculum")
    parser.add_argument("--safety", action="store_true", help="also measure masks, MaskablePPO and the shield")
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
    if args.safety:
        rows += safety_rows(args.copies, args.timesteps)

    print(f"torch threads: {torch.get_num_threads()}; {3 * args.copies} sub-environments; {args.timesteps} robot-steps")
    print(f"| measurement | robot-steps/s | vs target {TARGET:.0f} | vs peer |")
    print("|---|---|---|---|")
    for label, rate in rows:
        print(f"| {label} | {rate:,.0f} | {rate / TARGET:.1f}x | {rate / peer:.2f}x |")


if __name__ == "__main__":
    main()
