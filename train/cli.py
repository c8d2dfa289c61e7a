"""``swarm-train``'s command line: parses :class:`train.ppo.TrainSettings` and runs PPO / MaskablePPO
(:func:`train.ppo.train`) or DAgger (:func:`train.dagger.train_dagger`).

Its own module so that both trainers can share :mod:`train.ppo`'s pieces without importing each
other; ``python -m train.cli`` is ``swarm-train``.
"""

from __future__ import annotations

import sys
from pathlib import Path

from swarm_env.evaluation.flags import dataclass_from_args
from train.ppo import RL_INSTALL, RL_MODULES, TrainSettings, build_parser, train


def _set_one_torch_thread() -> None:
    """Torch on one CPU thread for the whole command (SPEC section 7): faster for these small networks."""
    import torch

    torch.set_num_threads(1)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``swarm-train``."""
    ns = build_parser().parse_args(argv)
    try:
        args = dataclass_from_args(TrainSettings, ns)
        _set_one_torch_thread()
        if args.algo == "dagger":
            from train.dagger import train_dagger  # torch and SB3 load only when a run starts

            record = train_dagger(args)
        else:
            record = train(args)
    except ModuleNotFoundError as err:
        package = (err.name or "").partition(".")[0]
        if package not in RL_MODULES:
            raise
        print(f"swarm-train: error: {package!r} is not installed; install the rl extra: {RL_INSTALL}", file=sys.stderr)
        return 2
    except ValueError as err:
        print(f"swarm-train: error: {err}", file=sys.stderr)
        return 2
    if args.algo == "dagger":
        print(
            f"swarm-train: dagger: {record['timesteps_done']} robot-steps, {record['expert_calls']} expert calls in "
            f"{record['wall_time_s']} s; model in {Path(args.out) / 'model.zip'} (maskable-ppo:PATH)"
        )
        return 0
    final = record["final_evaluation"]
    print(
        f"swarm-train: {record['timesteps_done']} robot-steps in {record['wall_time_s']} s "
        f"({record['robot_steps_per_s']} /s); final evaluation on {record['scenario_name']}: "
        f"success {final['success_rate']:.0%}, collisions {final['collision_rate']:.0%}, "
        f"parked {final['parked_fraction']:.0%}; model in {Path(args.out) / 'model.zip'}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
