"""PPO on the parking ParallelEnv with RLlib: one policy shared by all robots, new API stack.

RLlib reaches the PettingZoo env through its own ``ParallelPettingZooEnv`` wrapper; every
robot maps to the module ``"shared"``. ``ray[rllib]`` pins gymnasium 1.2.2, so it lives in a
venv of its own::

    python3 -m venv .venv-rllib
    .venv-rllib/bin/pip install torch==2.13.0
    .venv-rllib/bin/pip install "ray[rllib]==2.60.0" torch==2.13.0 -e .
    .venv-rllib/bin/python examples/rllib_ppo.py --iterations 5

Each iteration prints the episode return (summed over robots) and the number of env steps.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import Any

from swarm_env.evaluation.flags import add_dataclass_arguments, dataclass_from_args

SHARED = "shared"


@dataclass(frozen=True)
class Args:
    """Settings of the run (each one a flag)."""

    iterations: int = 10
    """training iterations (each collects ``train_batch`` env steps)"""
    scenario: str = "thesis"
    """scenario: a built-in name, a TOML path or a ``random:...`` name"""
    max_steps: int = 200
    """episode length in steps (short episodes: more of them per batch)"""
    train_batch: int = 1000
    """env steps collected per iteration"""
    minibatch: int = 250
    """PPO minibatch size (env steps)"""
    epochs: int = 3
    """PPO epochs over each batch"""
    lr: float = 3e-4
    """Adam learning rate"""
    seed: int = 0
    """seed of RLlib and of the env runners' envs"""

    def __post_init__(self) -> None:
        for name in ("iterations", "max_steps", "train_batch", "minibatch", "epochs"):
            value = getattr(self, name)
            if value < 1:
                raise ValueError(f"{name}: expected an integer >= 1, got {value!r}")
        if self.minibatch > self.train_batch:
            raise ValueError(f"minibatch: expected at most train_batch = {self.train_batch}, got {self.minibatch}")
        if not self.lr > 0:
            raise ValueError(f"lr: expected a positive number, got {self.lr!r}")


def make_env(config: dict[str, Any]) -> Any:
    """The ParallelEnv in RLlib's wrapper (imported here: env runners build it in their process)."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from swarm_env.parking_v0 import parallel_env

    return ParallelPettingZooEnv(parallel_env(config["scenario"], max_steps=config["max_steps"]))


def build_config(args: Args) -> Any:
    """The PPO config: new API stack, one ``RLModule`` shared by every robot."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.tune.registry import register_env

    register_env("swarm_env_parking", make_env)
    return (
        PPOConfig()
        .api_stack(enable_rl_module_and_learner=True, enable_env_runner_and_connector_v2=True)
        .environment("swarm_env_parking", env_config={"scenario": args.scenario, "max_steps": args.max_steps})
        .framework("torch")
        .env_runners(num_env_runners=0)  # sample in the driver: two cores are shared
        .learners(num_learners=0)
        .multi_agent(policies={SHARED}, policy_mapping_fn=lambda agent_id, episode, **kwargs: SHARED)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={SHARED: RLModuleSpec()}))
        .training(
            train_batch_size_per_learner=args.train_batch,
            minibatch_size=args.minibatch,
            num_epochs=args.epochs,
            lr=args.lr,
        )
        .debugging(seed=args.seed)
    )


def train(args: Args) -> list[dict[str, float]]:
    """Run ``args.iterations`` PPO iterations; one summary per iteration."""
    import ray

    # "local": an instance of our own, even where a cluster runs (joining one refuses num_cpus)
    ray.init(address="local", num_cpus=1, include_dashboard=False, ignore_reinit_error=True, log_to_driver=False)
    algo = build_config(args).build_algo()
    summaries = []
    try:
        for i in range(args.iterations):
            result = algo.train()
            runners = result["env_runners"]
            summary = {
                "iteration": i + 1,
                "episode_return_mean": float(runners.get("episode_return_mean", float("nan"))),
                "env_steps": int(result["num_env_steps_sampled_lifetime"]),
            }
            summaries.append(summary)
            print(
                f"iteration {summary['iteration']}: episode return {summary['episode_return_mean']:.2f}, "
                f"env steps {summary['env_steps']}",
                flush=True,
            )
    finally:
        algo.stop()
        ray.shutdown()
    return summaries


def main(argv: list[str] | None = None) -> None:
    """Parse the flags of :class:`Args` and train."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_dataclass_arguments(parser, Args)
    train(dataclass_from_args(Args, parser.parse_args(argv)))


if __name__ == "__main__":
    main()
