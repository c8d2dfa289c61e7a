"""``swarm-benchmarl``: train BenchMARL MAPPO (or IPPO) on the parking task and save the policy for ``benchmarl:PATH``.

Read top to bottom: the settings dataclass (each field a ``--flag``, its docstring the help,
:mod:`swarm_env.evaluation.flags`), the goal-feature transform, the learning-curve callback,
the experiment, the export. Needs the ``benchmarl`` extra (torch's CPU wheel first)::

    swarm-benchmarl --evaluate          # the committed results/mappo: the MAPPO reference run, then its evaluation
    swarm-benchmarl --evaluate-only     # the evaluation of the committed policy alone (resumable)
    swarm-benchmarl --action-mask --seed 1 --out results/mappo_masked/seed1 --evaluate   # masked, one seed
    python -m train.benchmarl_run --frames 96 --n-envs 4 --frames-per-batch 48 --out /tmp/mappo
    swarm-eval --controller benchmarl:results/mappo/policy.pt --scenario thesis

Writes ``DIR/policy.pt`` (the shared actor, :mod:`train.benchmarl_policy`), ``DIR/settings.json``
(these settings, the versions, wall time, the curve), ``DIR/learning_curve.csv`` and
``DIR/learning_curve.png``; BenchMARL's own folder goes to ``DIR/benchmarl/``. ``DIR`` is
``results/mappo`` unless ``--out`` says otherwise; the defaults are the reference run's.
``--evaluate`` then runs the policy through the shared evaluator on the RL comparison's
conditions (:func:`train.comparison.evaluate_mappo`). torch runs on one thread (SPEC section 7).
One "frame" is one step of one episode copy (N robot-steps).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path
from typing import Any, Literal

import torch
from benchmarl.algorithms import IppoConfig, MappoConfig
from benchmarl.experiment import Callback, Experiment, ExperimentConfig
from benchmarl.models import MlpConfig
from tensordict import TensorDictBase
from torchrl.data import Unbounded
from torchrl.envs import EnvBase, Transform
from torchrl.modules import MultiAgentMLP

from swarm_env.benchmarl import ParkingTask, ParkingTaskClass
from swarm_env.evaluation.flags import add_dataclass_arguments, dataclass_from_args
from swarm_env.torchrl import GROUP
from swarm_env.validation import check_bool, check_choice, check_int, check_number
from train.benchmarl_policy import N_GOAL_FEATURES, SCHEMA, goal_features
from train.comparison import evaluate_mappo

Algorithm = Literal["mappo", "ippo"]
ALGORITHMS = ("mappo", "ippo")
#: The packages whose versions a run records.
PACKAGES = ("benchmarl", "torchrl", "tensordict", "torch", "numpy", "swarm_env")


@dataclass(frozen=True)
class RunSettings:
    """Everything a BenchMARL run depends on; each field is a ``--flag`` (``_`` -> ``-``), its docstring the help."""

    out: str = "results/mappo"
    """output directory: policy.pt, settings.json, learning_curve.csv/.png, benchmarl/"""
    algo: Algorithm = "mappo"
    """mappo (centralised critic on the env's state) or ippo (each robot's own observation)"""
    scenario: str = "thesis"
    """a ParkingTask member (built-in scenario), lower case"""
    frames: int = 1_500_000
    """total frames (steps of one episode copy, N robot-steps each), rounded up to whole batches"""
    seed: int = 0
    """seeds torch, BenchMARL and the episode copies"""
    n_envs: int = 60
    """episode copies in the native batched env"""
    frames_per_batch: int = 6000
    """frames collected per PPO iteration"""
    minibatch_size: int = 1000
    """frames per PPO minibatch (each holds N robots)"""
    epochs: int = 5
    """PPO passes over each batch"""
    lr: float = 3e-4
    """Adam learning rate of the actor and the critic"""
    gamma: float = 0.99
    """discount factor"""
    lmbda: float = 0.95
    """GAE lambda"""
    clip_epsilon: float = 0.2
    """PPO clipping parameter"""
    entropy_coef: float = 0.01
    """entropy bonus coefficient"""
    num_cells: str = "64,64"
    """hidden layer sizes of the actor and the critic MLPs, comma separated"""
    goal_features: bool = True
    """append the goal's unit direction and log-distance to each observation (train.benchmarl_policy)"""
    collision: str = "terminate"
    """training episodes: terminate at the first collision, or continue"""
    max_steps: int | None = None
    """episode length in training; unset: the scenario's max_steps"""
    action_mask: bool = False
    """train with the env's action masks (swarm_env.masks) in the policy's categorical; the policy keeps them"""

    def __post_init__(self) -> None:
        check_choice("algo", self.algo, ALGORITHMS)
        check_choice("scenario", self.scenario, [m.name.lower() for m in ParkingTask])
        check_choice("collision", self.collision, ("terminate", "continue"))
        check_bool("action_mask", self.action_mask)
        if not self.out:
            raise ValueError("out: an output directory is required, got ''")
        for name in ("frames", "n_envs", "frames_per_batch", "minibatch_size", "epochs"):
            check_int(name, getattr(self, name), 1)
        check_int("seed", self.seed, 0)
        if self.max_steps is not None:
            check_int("max_steps", self.max_steps, 1)
        for name in ("lr", "clip_epsilon"):
            check_number(name, getattr(self, name), positive=True)
        for name in ("gamma", "lmbda", "entropy_coef"):
            if not 0.0 <= check_number(name, getattr(self, name)) <= 1.0:
                raise ValueError(f"{name}: expected a number in [0, 1], got {getattr(self, name)!r}")
        if self.frames_per_batch % self.n_envs:
            raise ValueError(
                f"frames_per_batch: expected a multiple of n_envs={self.n_envs}, got {self.frames_per_batch}"
            )
        if not all(part.strip().isdigit() and int(part) > 0 for part in self.num_cells.split(",")):
            raise ValueError(f"num_cells: expected comma-separated positive sizes, got {self.num_cells!r}")

    @property
    def hidden(self) -> list[int]:
        """Hidden layer sizes from :attr:`num_cells`."""
        return [int(part) for part in self.num_cells.split(",")]


class GoalFeatureTransform(Transform):
    """Appends :func:`train.benchmarl_policy.goal_features` to ``("robot", "observation")``."""

    def __init__(self) -> None:
        super().__init__(in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "observation")])

    def _apply_transform(self, observation: torch.Tensor) -> torch.Tensor:
        return goal_features(observation)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Any) -> Any:
        # Direction in [-1, 1], log-distance in [log 1e-4, log L]: unbounded is enough for an MLP's input.
        old = observation_spec[GROUP, "observation"]
        shape = old.shape[:-1] + (old.shape[-1] + N_GOAL_FEATURES,)
        observation_spec[GROUP, "observation"] = Unbounded(shape=shape, dtype=old.dtype, device=old.device)
        return observation_spec


class GoalFeatureTask(ParkingTaskClass):
    """The parking task with :class:`GoalFeatureTransform` on every env BenchMARL builds."""

    def get_env_transforms(self, env: EnvBase) -> list[Transform]:
        return [GoalFeatureTransform()]


class Curve(Callback):
    """Per collected batch: frames so far, episodes ended, their mean return per robot, mean reward."""

    def __init__(self) -> None:
        super().__init__()
        self.rows: list[dict[str, float]] = []
        self.start = time.perf_counter()

    def on_batch_collected(self, batch: TensorDictBase) -> None:
        done = batch["next", "done"][..., 0]
        returns = batch["next", GROUP, "episode_reward"].mean(dim=(-2, -1))  # (..., N, 1) -> per robot
        ended = int(done.sum())
        self.rows.append(
            {
                "frames": float(self.experiment.total_frames),  # already counts this batch
                "seconds": time.perf_counter() - self.start,
                "episodes": float(ended),
                "mean_return": float(returns[done].mean()) if ended else float("nan"),
                "mean_reward": float(batch["next", GROUP, "reward"].mean()),
            }
        )


def build_experiment(args: RunSettings, callbacks: list[Callback]) -> Experiment:
    """The BenchMARL experiment of ``args`` (no BenchMARL evaluation or loggers: the shared evaluator measures)."""
    config = ExperimentConfig.get_from_yaml()
    config.max_n_frames = args.frames
    config.on_policy_collected_frames_per_batch = args.frames_per_batch
    config.on_policy_n_envs_per_worker = args.n_envs
    config.on_policy_minibatch_size = args.minibatch_size
    config.on_policy_n_minibatch_iters = args.epochs
    config.lr, config.gamma = args.lr, args.gamma
    config.share_policy_params = True
    config.evaluation = False
    config.render = False
    config.loggers = []
    config.create_json = False
    config.checkpoint_at_end = False
    folder = Path(args.out) / "benchmarl"
    folder.mkdir(parents=True, exist_ok=True)
    config.save_folder = str(folder)
    algorithm = (MappoConfig if args.algo == "mappo" else IppoConfig).get_from_yaml()
    algorithm = dataclasses.replace(
        algorithm, clip_epsilon=args.clip_epsilon, entropy_coef=args.entropy_coef, lmbda=args.lmbda
    )
    mlp = MlpConfig(num_cells=args.hidden, layer_class=torch.nn.Linear, activation_class=torch.nn.Tanh)
    env = {"scenario": args.scenario, "collision": args.collision}
    if args.max_steps is not None:
        env["max_steps"] = args.max_steps
    if args.action_mask:
        # The task hands the masks to BenchMARL, whose MAPPO / IPPO actor is then a MaskedCategorical
        # for both collection and the PPO loss.
        env["action_mask"] = True
    name = args.scenario.upper()
    task = GoalFeatureTask(name, env) if args.goal_features else ParkingTaskClass(name, env)
    return Experiment(
        task=task,
        algorithm_config=algorithm,
        model_config=mlp,
        critic_model_config=mlp,
        seed=args.seed,
        config=config,
        callbacks=callbacks,
    )


def export_policy(experiment: Experiment, args: RunSettings) -> dict[str, Any]:
    """The ``policy.pt`` contents (:mod:`train.benchmarl_policy`) of the experiment's shared actor.

    Raises:
        ValueError: an actor that is not one MLP shared by the robots (nothing else is exported).
    """
    nets = [m for m in experiment.policy.modules() if isinstance(m, MultiAgentMLP)]
    if len(nets) != 1 or not nets[0].share_params or nets[0].centralized:
        raise ValueError(f"policy: expected one shared decentralised MultiAgentMLP, found {nets!r}")
    weights = {
        key.removeprefix("params."): value.detach().clone()
        for key, value in nets[0].state_dict().items()
        if key.endswith((".weight", ".bias"))
    }
    env = experiment.test_env
    obs_dim = env.full_observation_spec_unbatched[GROUP, "observation"].shape[-1]
    return {
        "schema": SCHEMA,
        "algorithm": args.algo,
        "scenario": args.scenario,
        "obs_dim": int(obs_dim) - (N_GOAL_FEATURES if args.goal_features else 0),
        "n_motions": int(env.full_action_spec_unbatched[GROUP, "action"].space.n),
        "task": {
            "n_neighbors": env.base_env.sim.task.settings.n_neighbors,
            "n_obstacles_observed": env.base_env.sim.task.settings.n_obstacles_observed,
        },
        "goal_features": args.goal_features,
        "action_mask": args.action_mask,
        "num_cells": args.hidden,
        "activation": "Tanh",
        "state_dict": weights,
        "versions": versions(),
    }


def versions() -> dict[str, str]:
    """Installed versions of :data:`PACKAGES`."""
    return {name: version(name) for name in PACKAGES}


def write_curve(rows: list[dict[str, float]], out: Path, title: str) -> None:
    """``learning_curve.csv`` and a two-panel ``learning_curve.png`` (return per robot, reward per step)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = list(rows[0]) if rows else []
    lines = [",".join(keys)] + [",".join(f"{row[k]:.6g}" for k in keys) for row in rows]
    (out / "learning_curve.csv").write_text("\n".join(lines) + "\n")
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    frames = [row["frames"] for row in rows]
    for ax, key, label in zip(
        axes,
        ("mean_return", "mean_reward"),
        ("return per robot (ended episodes)", "mean reward per robot-step"),
        strict=True,
    ):
        ax.plot(frames, [row[key] for row in rows])
        ax.set_xlabel("frames (team steps)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out / "learning_curve.png", dpi=100)
    plt.close(fig)


def train(args: RunSettings) -> tuple[Experiment, Curve, float]:
    """The trained experiment, its learning curve and the training wall time (s), torch on one thread."""
    torch.set_num_threads(1)
    curve = Curve()
    experiment = build_experiment(args, [curve])
    start = time.perf_counter()
    experiment.run()
    return experiment, curve, time.perf_counter() - start


def run(args: RunSettings) -> dict[str, Any]:
    """Train, export and record; returns what ``settings.json`` holds."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    experiment, curve, wall = train(args)
    torch.save(export_policy(experiment, args), out / "policy.pt")
    write_curve(curve.rows, out, f"BenchMARL {args.algo.upper()} on {args.scenario}")
    robot_steps = experiment.total_frames * experiment.test_env.base_env.n_robots
    record = {
        "settings": dataclasses.asdict(args),
        "versions": versions(),
        "frames_done": experiment.total_frames,
        "robot_steps_done": robot_steps,
        # The robot-steps under the name of swarm-train's settings.json, where train.multirun reads a run's cost.
        "timesteps_done": robot_steps,
        "wall_time_s": round(wall, 1),
        "frames_per_s": round(experiment.total_frames / wall, 1),
        "curve": curve.rows,
    }
    (out / "settings.json").write_text(json.dumps(record, indent=2) + "\n")
    return record


def build_parser() -> argparse.ArgumentParser:
    """The flags of :class:`RunSettings`."""
    parser = argparse.ArgumentParser(prog="swarm-benchmarl", description=__doc__.splitlines()[0])
    add_dataclass_arguments(parser, RunSettings)
    parser.add_argument(
        "--evaluate",
        action="store_true",
        help="after training, evaluate OUT/policy.pt on the RL comparison's conditions into OUT (resumable)",
    )
    parser.add_argument(
        "--evaluate-only", action="store_true", help="no training: evaluate the policy already at OUT/policy.pt"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    """Command-line entry: parse, train (unless ``--evaluate-only``), evaluate when asked, print where things went."""
    parser = build_parser()
    ns = parser.parse_args(argv)
    try:
        args = dataclass_from_args(RunSettings, ns)
    except ValueError as err:
        parser.error(str(err))
    policy = Path(args.out) / "policy.pt"
    if not ns.evaluate_only:
        record = run(args)
        print(
            f"{record['frames_done']} frames in {record['wall_time_s']} s; "
            f"policy: {policy} (swarm-eval --controller benchmarl:{policy})"
        )
    if ns.evaluate or ns.evaluate_only:
        if not policy.is_file():
            parser.error(f"--evaluate-only: no policy at {str(policy)!r}; train one first")
        for path in evaluate_mappo(policy, Path(args.out)):
            print(f"evaluation: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
