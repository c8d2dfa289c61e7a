"""``swarm-train``: PPO (stable-baselines3) with one policy shared by all robots.

Read top to bottom, CleanRL style: the settings dataclass (its fields are the flags), the
callbacks (progress bar, training-episode charts, periodic evaluation with the shared
evaluator), then :func:`main`, which builds the adapter, trains, checkpoints and saves
``DIR/model.zip`` and ``DIR/settings.json``.

Example::

    swarm-train --algo ppo --scenario thesis --timesteps 2000000 --out runs/thesis --seed 1
    swarm-eval --controller ppo:runs/thesis/model.zip --scenario thesis

Timesteps are robot-steps: one step of a copy of ``N`` robots counts ``N`` (SB3 counts
sub-environment steps, and every robot is one sub-environment, :mod:`train.adapter`).
TensorBoard logs go to ``DIR/tb`` (SB3's ``rollout/``, ``train/`` tags plus ``charts/...``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize
from tqdm.auto import tqdm

from swarm_env.evaluation.runner import evaluate, summarize
from swarm_env.scenario import Scenario, load_scenario
from train.adapter import ParkingVecEnv, RandomScenarios, held_out_scenarios
from train.policy import GoalFeatures, PPOController

ALGORITHMS = ("ppo",)
CURRICULA = ("none", "random")


def _flag(default: Any, help: str, **extra: Any) -> Any:  # noqa: A002 - argparse's own word
    return field(default=default, metadata={"help": help, **extra})


@dataclass(frozen=True)
class TrainSettings:
    """Everything a training run depends on; each field is a ``--flag`` (``_`` -> ``-``)."""

    out: str = _flag("", "output directory: model.zip, settings.json, tb/ logs, checkpoints/", required=True)
    algo: str = _flag("ppo", "RL algorithm; only 'ppo' is implemented", choices=ALGORITHMS)
    scenario: str = _flag("thesis", "training and evaluation scenario: built-in name, TOML path or random:...")
    timesteps: int = _flag(2_000_000, "total robot-steps of experience (SB3 total_timesteps)")
    seed: int = _flag(0, "seeds torch, the action sampler, every episode copy and the curriculum")
    n_envs: int = _flag(16, "episode copies stepped together; SB3 sees n_envs * N sub-environments")
    curriculum: str = _flag("none", "'random': each copy's scenario drawn from the generator", choices=CURRICULA)
    curriculum_max_obstacles: int = _flag(3, "curriculum: most obstacles of a random scenario (fewest: 0)")
    curriculum_arena: float = _flag(4.0, "curriculum: side of the random arena (m)")
    curriculum_mix: float = _flag(0.0, "curriculum: probability that a copy draws --scenario instead of a random one")
    disturbance: str | None = _flag(None, "override the disturbance kind (training and evaluation)")
    magnitude: float | None = _flag(None, "override the disturbance magnitude")
    train_max_steps: int | None = _flag(None, "episode length in training (default: the scenario's max_steps)")
    n_steps: int = _flag(256, "PPO rollout length per sub-environment")
    batch_size: int = _flag(1024, "PPO minibatch size")
    n_epochs: int = _flag(5, "PPO epochs per rollout")
    learning_rate: float = _flag(3e-4, "Adam learning rate (linearly annealed to 0 when --anneal-lr)")
    anneal_lr: bool = _flag(True, "anneal the learning rate linearly to 0")
    gamma: float = _flag(0.99, "discount factor")
    gae_lambda: float = _flag(0.95, "GAE lambda")
    clip_range: float = _flag(0.2, "PPO clipping parameter")
    ent_coef: float = _flag(0.01, "entropy bonus coefficient")
    vf_coef: float = _flag(0.5, "value loss coefficient")
    max_grad_norm: float = _flag(0.5, "gradient clipping norm")
    net_arch: str = _flag("64,64", "hidden layer sizes of the policy and value MLPs, comma separated")
    goal_features: bool = _flag(True, "add the goal's unit direction and log-distance to the network input")
    normalize_reward: bool = _flag(True, "scale rewards by a running std of the return (VecNormalize, rewards only)")
    eval_every: int = _flag(200_000, "robot-steps between evaluations with the shared evaluator (0: only at the end)")
    eval_episodes: int = _flag(2, "episodes per evaluation (seeds 0, 1, ...)")
    eval_random: int = _flag(0, "also evaluate on this many held-out random scenarios (N of --scenario, 2 obstacles)")
    eval_max_steps: int | None = _flag(None, "episode cap of the evaluations (default: the scenario's max_steps)")
    checkpoint_every: int = _flag(500_000, "robot-steps between checkpoints in DIR/checkpoints (0: none)")
    progress: bool = _flag(True, "show a progress bar")

    def __post_init__(self) -> None:
        if self.algo not in ALGORITHMS:
            raise ValueError(f"algo: only {ALGORITHMS} is implemented, got {self.algo!r}")
        if self.curriculum not in CURRICULA:
            raise ValueError(f"curriculum: expected one of {CURRICULA}, got {self.curriculum!r}")
        if not self.out:
            raise ValueError("out: an output directory is required")
        for name in ("timesteps", "n_envs", "n_steps", "batch_size", "n_epochs", "eval_episodes"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: must be >= 1, got {getattr(self, name)!r}")
        for name in ("eval_every", "checkpoint_every", "seed", "curriculum_max_obstacles", "eval_random"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)!r}")
        if not all(part.strip().isdigit() and int(part) > 0 for part in self.net_arch.split(",")):
            raise ValueError(f"net_arch: expected comma-separated positive sizes, got {self.net_arch!r}")

    @property
    def hidden(self) -> list[int]:
        return [int(part) for part in self.net_arch.split(",")]


def build_parser() -> argparse.ArgumentParser:
    """The flags of :class:`TrainSettings`, with the field metadata as help."""
    parser = argparse.ArgumentParser(prog="swarm-train", description=__doc__.splitlines()[0])
    for f in dataclasses.fields(TrainSettings):
        flag = "--" + f.name.replace("_", "-")
        meta = dict(f.metadata)
        help_text = meta.pop("help")
        if f.type in ("bool", bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default, help=help_text)
            continue
        kind = {"int": int, "float": float, "str": str}.get(str(f.type).split(" ")[0], str)
        if "None" in str(f.type):
            kind = {"int | None": int, "float | None": float, "str | None": str}[str(f.type)]
        if not meta.get("required"):
            help_text += f" (default: {f.default})"
        parser.add_argument(flag, type=kind, default=f.default, help=help_text, **meta)
    return parser


# --------------------------------------------------------------------------- callbacks


class ProgressBar(BaseCallback):
    """A tqdm bar over robot-steps (SB3's own bar needs ``rich``, not a dependency here)."""

    def __init__(self, total: int) -> None:
        super().__init__()
        self.total = total
        self.bar: tqdm | None = None

    def _on_training_start(self) -> None:
        self.bar = tqdm(total=self.total, unit="robot-step", unit_scale=True, desc="swarm-train", smoothing=0.05)

    def _on_step(self) -> bool:
        assert self.bar is not None
        self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        assert self.bar is not None
        self.bar.close()


class EpisodeCharts(BaseCallback):
    """``charts/train_parked_fraction`` and ``charts/train_collision_rate`` over ended training episodes."""

    def __init__(self) -> None:
        super().__init__()
        self.parked: list[float] = []
        self.collided: list[float] = []

    def _on_step(self) -> bool:
        dones, infos = self.locals["dones"], self.locals["infos"]
        for k in np.flatnonzero(dones):
            self.parked.append(float(infos[k]["parked"]))
            self.collided.append(float(infos[k]["collided"]))
        return True

    def _on_rollout_end(self) -> None:
        if self.parked:
            self.logger.record("charts/train_parked_fraction", float(np.mean(self.parked)))
            self.logger.record("charts/train_collision_rate", float(np.mean(self.collided)))
            self.parked, self.collided = [], []


class SharedEvaluation(BaseCallback):
    """Every ``every`` robot-steps: the current policy through :func:`swarm_env.evaluation.runner.evaluate`.

    Logs ``charts/eval_success_rate``, ``charts/eval_collision_rate``,
    ``charts/eval_parked_fraction`` (robots within tolerance at the end) and
    ``charts/eval_final_distance`` (mean, m); with held-out random scenarios, the same under
    ``charts/eval_random_...`` (one episode each).
    """

    def __init__(
        self, scenario: Scenario, every: int, episodes: int, max_steps: int | None, held_out: list[Scenario]
    ) -> None:
        super().__init__()
        self.scenario = scenario
        self.held_out = held_out
        self.every = every
        self.episodes = episodes
        self.max_steps = max_steps
        self.next_at = every if every else None
        self.history: list[dict[str, Any]] = []

    def _on_step(self) -> bool:
        if self.next_at is not None and self.num_timesteps >= self.next_at:
            self.next_at += self.every
            self.run()
        return True

    def _measure(self, scenarios: list[Scenario], episodes: int) -> dict[str, float]:
        records = []
        for scenario in scenarios:
            controller = PPOController(scenario, model=self.model)
            result, _ = evaluate(
                controller, scenario, episodes=episodes, seed=0, max_steps=self.max_steps, show_progress=False
            )
            records += result["episodes"]
        distances = np.concatenate([e["final_distance"] for e in records])
        summary = summarize(records)
        return {
            "success_rate": float(summary["success_rate"]),
            "collision_rate": float(summary["collision_rate"]),
            "parked_fraction": float(np.mean(distances <= self.scenario.goal_tolerance)),
            "final_distance": float(distances.mean()),
        }

    def run(self) -> dict[str, Any]:
        entry: dict[str, Any] = {"timesteps": int(self.num_timesteps)}
        entry.update(self._measure([self.scenario], self.episodes))
        if self.held_out:
            entry.update({f"random_{k}": v for k, v in self._measure(self.held_out, 1).items()})
        self.history.append(entry)
        for key, value in entry.items():
            if key != "timesteps":
                self.logger.record(f"charts/eval_{key}", value)
        self.logger.dump(self.num_timesteps)
        return entry


# --------------------------------------------------------------------------- learning curve

#: (panel title, [(TensorBoard tag, label)]) of the learning-curve figure.
CURVE_PANELS = (
    ("episode return per robot (training)", [("rollout/ep_rew_mean", "mean return")]),
    (
        "training episodes",
        [("charts/train_parked_fraction", "robots parked at the end"), ("charts/train_collision_rate", "collided")],
    ),
    (
        "shared evaluator (deterministic policy)",
        [
            ("charts/eval_success_rate", "success, --scenario"),
            ("charts/eval_collision_rate", "collision, --scenario"),
            ("charts/eval_random_success_rate", "success, held-out random"),
            ("charts/eval_random_collision_rate", "collision, held-out random"),
        ],
    ),
)


def plot_learning_curve(tb_dir: str | Path, path: str | Path, title: str = "") -> Path:
    """Draw the TensorBoard scalars of a run (:data:`CURVE_PANELS`) against robot-steps as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    runs = sorted({p.parent for p in Path(tb_dir).rglob("events.out.tfevents.*")})
    if not runs:
        raise ValueError(f"tb_dir: no TensorBoard event files under {str(tb_dir)!r}")
    accumulator = EventAccumulator(str(runs[-1]), size_guidance={"scalars": 0})
    accumulator.Reload()
    tags = set(accumulator.Tags()["scalars"])
    fig, axes = plt.subplots(1, len(CURVE_PANELS), figsize=(5 * len(CURVE_PANELS), 3.6))
    for ax, (panel, series) in zip(axes, CURVE_PANELS, strict=True):
        for tag, label in series:
            if tag in tags:
                events = accumulator.Scalars(tag)
                marker = "." if "eval" in tag else None
                ax.plot([e.step for e in events], [e.value for e in events], label=label, marker=marker)
        ax.set_title(panel, fontsize=10)
        ax.set_xlabel("robot-steps")
        ax.grid(alpha=0.3)
        if "return" not in panel:
            ax.set_ylim(-0.05, 1.05)
        if ax.lines:
            ax.legend(fontsize=8)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- main


def make_env(args: TrainSettings, scenario: Scenario) -> ParkingVecEnv:
    """The training adapter: the fixed scenario, or random scenarios with its number of robots."""
    overrides: dict[str, Any] = {}
    if args.disturbance is not None:
        overrides["disturbance"] = args.disturbance
    if args.magnitude is not None:
        overrides["magnitude"] = args.magnitude
    if args.train_max_steps is not None:
        overrides["max_steps"] = args.train_max_steps
    source: Scenario | RandomScenarios = scenario
    if args.curriculum == "random":
        source = RandomScenarios(
            n_robots=scenario.n_robots,
            max_obstacles=args.curriculum_max_obstacles,
            arena_size=args.curriculum_arena,
            mix_in=scenario,
            mix_in_probability=args.curriculum_mix,
        )
    return ParkingVecEnv(source, copies=args.n_envs, **overrides)


def train(args: TrainSettings) -> dict[str, Any]:
    """Run one training; returns what ``settings.json`` records besides the settings."""
    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scenario = load_scenario(args.scenario)
    overrides = {k: v for k, v in (("disturbance", args.disturbance), ("magnitude", args.magnitude)) if v is not None}
    if overrides:
        scenario = scenario.with_overrides(**overrides)

    adapter = make_env(args, scenario)
    env = VecMonitor(adapter)
    if args.normalize_reward:
        env = VecNormalize(env, norm_obs=False, norm_reward=True, gamma=args.gamma)
    policy_kwargs: dict[str, Any] = {"net_arch": args.hidden, "activation_fn": torch.nn.Tanh}
    if args.goal_features:
        policy_kwargs["features_extractor_class"] = GoalFeatures
    lr = (lambda progress: args.learning_rate * progress) if args.anneal_lr else args.learning_rate
    model = PPO(
        "MlpPolicy",
        env,
        learning_rate=lr,
        n_steps=args.n_steps,
        batch_size=args.batch_size,
        n_epochs=args.n_epochs,
        gamma=args.gamma,
        gae_lambda=args.gae_lambda,
        clip_range=args.clip_range,
        ent_coef=args.ent_coef,
        vf_coef=args.vf_coef,
        max_grad_norm=args.max_grad_norm,
        policy_kwargs=policy_kwargs,
        tensorboard_log=str(out / "tb"),
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    # The observation layout the policy was trained on travels inside model.zip.
    model.swarm_task = adapter.task_settings_dict()

    held_out = held_out_scenarios(args.eval_random, n_robots=scenario.n_robots) if args.eval_random else []
    evaluation = SharedEvaluation(scenario, args.eval_every, args.eval_episodes, args.eval_max_steps, held_out)
    callbacks: list[BaseCallback] = [EpisodeCharts(), evaluation]
    if args.checkpoint_every:
        per_call = adapter.num_envs
        callbacks.append(
            CheckpointCallback(max(args.checkpoint_every // per_call, 1), str(out / "checkpoints"), name_prefix="ppo")
        )
    if args.progress:
        callbacks.append(ProgressBar(args.timesteps))

    start = time.perf_counter()
    model.learn(
        total_timesteps=args.timesteps,
        callback=CallbackList(callbacks),
        tb_log_name=f"ppo_{scenario.name.split(':')[0]}_seed{args.seed}",
    )
    wall = time.perf_counter() - start
    model.save(out / "model.zip")
    done = evaluation.history and evaluation.history[-1]["timesteps"] == model.num_timesteps
    final = evaluation.history[-1] if done else evaluation.run()
    record = {
        "settings": dataclasses.asdict(args),
        "scenario_name": scenario.name,
        "num_envs": adapter.num_envs,
        "timesteps_done": int(model.num_timesteps),
        "wall_time_s": round(wall, 1),
        "robot_steps_per_s": round(model.num_timesteps / wall, 1),
        "task": model.swarm_task,
        "evaluations": evaluation.history,
        "final_evaluation": final,
    }
    (out / "settings.json").write_text(json.dumps(record, indent=2) + "\n")
    plot_learning_curve(out / "tb", out / "learning_curve.png", title=f"PPO on {scenario.name}, seed {args.seed}")
    env.close()
    return record


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``swarm-train``."""
    parser = build_parser()
    ns = parser.parse_args(argv)
    try:
        args = TrainSettings(**vars(ns))
        record = train(args)
    except ValueError as err:
        print(f"swarm-train: error: {err}", file=sys.stderr)
        return 2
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
