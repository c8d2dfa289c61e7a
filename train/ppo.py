"""``swarm-train``: PPO (stable-baselines3), MaskablePPO (sb3-contrib) or DAgger, one policy shared by all robots.

Read top to bottom, CleanRL style: the settings dataclass (its fields are the flags, their
docstrings the help, :mod:`swarm_env.evaluation.flags`), the pieces of a run (adapter, model,
callbacks from :mod:`train.monitoring`, the record), then :func:`train`, which trains,
checkpoints and saves ``DIR/model.zip``, ``DIR/settings.json`` and ``DIR/learning_curve.png``.

This module imports torch and stable-baselines3 (the ``rl`` extra) only when a run starts, so
that ``swarm-train --help`` works without them and a missing extra is one line naming it.

Example::

    swarm-train --algo ppo --scenario thesis --timesteps 2000000 --out runs/thesis --seed 1
    swarm-eval --controller ppo:runs/thesis/model.zip --scenario thesis
    swarm-train --algo maskable-ppo --disturbance multiplicative --magnitude 0.4 --shield --out runs/safe
    swarm-eval --controller maskable-ppo:runs/safe/model.zip --scenario thesis --shield

``--algo maskable-ppo`` builds the adapter with ``action_mask=True`` (:mod:`swarm_env.masks`)
and trains sb3-contrib's MaskablePPO on it: the policy samples only allowed motions. ``--shield``
puts :class:`train.safety.ShieldedVecEnv` on the adapter, so the executed motion is the
shielded one (what the rollout buffer then stores: :mod:`train.safety`); the training-time
evaluation runs behind the shield too. ``--disturbance``, ``--distribution`` and
``--magnitude`` train (and evaluate) under the seed's disturbances.

``--algo dagger`` imitates a registered controller (``--expert``) on the curriculum of
:mod:`train.curriculum` (:mod:`train.dagger`); its ``DIR/model.zip`` is a MaskablePPO model, and
``--init DIR/model.zip`` starts ``ppo`` or ``maskable-ppo`` from its policy network::

    swarm-train --algo dagger --expert nominal --timesteps 300000 --curriculum-mix 0.2 --out runs/dagger
    swarm-train --algo maskable-ppo --init runs/dagger/model.zip --curriculum random --out runs/fine

Timesteps are robot-steps: one step of a copy of ``N`` robots counts ``N`` (SB3 counts
sub-environment steps, and every robot is one sub-environment, :mod:`train.adapter`).
TensorBoard logs go to ``DIR/tb`` (SB3's ``rollout/``, ``train/`` tags plus ``charts/...``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import time
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from swarm_env.disturbances import disturbance_kinds
from swarm_env.evaluation.flags import add_dataclass_arguments
from swarm_env.noise import distribution_names
from swarm_env.scenario import Scenario, load_scenario
from swarm_env.task import TaskSettings
from swarm_env.validation import check_choice, check_int, check_number
from train.curriculum import DISTURBANCES

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecEnv

    from train.adapter import ParkingVecEnv
    from train.monitoring import SharedEvaluation
    from train.policy import PPOController

Algorithm = Literal["ppo", "maskable-ppo", "dagger"]
CollisionMode = Literal["terminate", "continue"]
Curriculum = Literal["none", "random"]
ALGORITHMS: tuple[str, ...] = typing.get_args(Algorithm)
CURRICULA: tuple[str, ...] = typing.get_args(Curriculum)

#: The env's own settings: the defaults of the task flags below, written once (in TaskSettings).
_ENV = TaskSettings()
#: The TaskSettings fields that are flags of swarm-train (action_mask follows from --algo and --shield).
TASK_FIELDS = (
    "collision", "n_neighbors", "n_obstacles_observed", "progress_weight", "park_bonus", "time_penalty",
    "collision_penalty", "clearance_weight", "clearance_margin",
)  # fmt: skip

#: Top-level modules of the ``rl`` extra, and how to install it (torch's CPU wheel first).
RL_MODULES = ("torch", "stable_baselines3", "sb3_contrib", "tensorboard")
RL_INSTALL = "pip install torch==2.13.0 && pip install -e '.[rl]'"


@dataclass(frozen=True)
class TrainSettings:
    """Everything a training run depends on; each field is a ``--flag`` (``_`` -> ``-``), its docstring the help."""

    out: str
    """output directory: model.zip, settings.json, learning_curve.png, tb/ logs, checkpoints/"""
    algo: Algorithm = "ppo"
    """ppo (stable-baselines3), maskable-ppo (sb3-contrib, on the env's action masks) or dagger (imitating --expert)"""
    scenario: str = "thesis"
    """training and evaluation scenario: built-in name, TOML path or random:..."""
    timesteps: int = 2_000_000
    """total robot-steps of experience (SB3 total_timesteps, rounded up to whole rollouts)"""
    seed: int = 0
    """seeds torch, the action sampler, every episode copy and the curriculum"""
    n_envs: int = 16
    """episode copies stepped together; SB3 sees n_envs * N sub-environments"""
    curriculum: Curriculum = "none"
    """random: each copy's scenario drawn from the generator, redrawn at every episode end"""
    curriculum_max_obstacles: int = 3
    """curriculum: most obstacles of a random scenario (fewest: 0)"""
    curriculum_arena: float = 4.0
    """curriculum: side of the random arena (m)"""
    curriculum_mix: float = 0.0
    """curriculum: probability that a copy draws --scenario instead of a random one"""
    curriculum_robots: tuple[int, ...] = (3,)
    """dagger's curriculum: team sizes N drawn per episode (--scenario is mixed in for its N only)"""
    curriculum_disturbances: tuple[str, ...] = ("none",)
    """dagger's curriculum: disturbances drawn per episode (train.curriculum.DISTURBANCES)"""
    expert: str | None = None
    """dagger: the registered controller that labels the states; unset: nominal, stochastic under disturbance"""
    dagger_rounds: int = 4
    """dagger: rounds after behaviour cloning; --timesteps is split evenly over all rounds"""
    dagger_beta: float = 0.5
    """dagger: probability of executing the expert's motion in round 1, beta**r in round r"""
    dagger_epochs: int = 4
    """dagger: passes over all labels so far after each round"""
    init: str | None = None
    """start from the policy network of this model.zip: a dagger run's seeds ppo or maskable-ppo"""
    init_temperature: float = 1.0
    """divide the --init policy's logits by this: the same most probable motions, flatter sampling (train.warmup)"""
    value_warmup: int = 0
    """robot-steps at the start during which only the value network trains (train.warmup; 0: none)"""
    disturbance: str | None = None
    """override the disturbance kind (none, multiplicative, additive, ...) in training and evaluation;
    unset: the scenario's"""
    distribution: str | None = None
    """override the disturbance's noise distribution (bounded, gaussian, ...); unset: the scenario's"""
    magnitude: float | None = None
    """override the disturbance magnitude; unset: the scenario's"""
    shield: bool = False
    """execute the shielded motions in training (SPEC section 10) and evaluate behind the shield"""
    train_max_steps: int | None = None
    """episode length in training; unset: the scenario's max_steps"""
    collision: CollisionMode = _ENV.collision
    """episode end in training: terminate at the first collision, or continue (penalised at every step)"""
    n_neighbors: int = _ENV.n_neighbors
    """robots observed per robot, the nearest ones (zero-padded); saved with the model, evaluation observes the same"""
    n_obstacles_observed: int = _ENV.n_obstacles_observed
    """obstacles observed per robot, the nearest surfaces (zero-padded); saved with the model"""
    progress_weight: float = _ENV.progress_weight
    """reward per step of progress to the goal (in units of the largest one-step displacement)"""
    park_bonus: float = _ENV.park_bonus
    """reward on entering the goal tolerance (taken back on leaving it)"""
    time_penalty: float = _ENV.time_penalty
    """cost per step of each robot not parked"""
    collision_penalty: float = _ENV.collision_penalty
    """cost per step of each robot in collision"""
    clearance_weight: float = _ENV.clearance_weight
    """clearance shaping: most cost per step of each robot, reached at contact (0: no term; TaskSettings)"""
    clearance_margin: float = _ENV.clearance_margin
    """clearance shaping: the clearance (m) from which it costs nothing, the cost linear below it"""
    n_steps: int = 256
    """PPO rollout length per sub-environment"""
    batch_size: int = 1024
    """PPO minibatch size"""
    n_epochs: int = 5
    """PPO epochs per rollout"""
    learning_rate: float = 3e-4
    """Adam learning rate (annealed linearly to 0 with --anneal-lr)"""
    anneal_lr: bool = True
    """anneal the learning rate linearly to 0"""
    gamma: float = 0.99
    """discount factor"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    clip_range: float = 0.2
    """PPO clipping parameter"""
    ent_coef: float = 0.01
    """entropy bonus coefficient"""
    vf_coef: float = 0.5
    """value loss coefficient"""
    max_grad_norm: float = 0.5
    """gradient clipping norm"""
    net_arch: str = "64,64"
    """hidden layer sizes of the policy and value MLPs, comma separated"""
    goal_features: bool = True
    """add the goal's unit direction and log-distance to the network input"""
    normalize_reward: bool = True
    """scale rewards by a running std of the return (VecNormalize, rewards only)"""
    eval_every: int = 500_000
    """robot-steps between evaluations with the shared evaluator (0: only at the end)"""
    eval_episodes: int = 2
    """episodes per evaluation on --scenario (seeds 0, 1, ...)"""
    eval_random: int = 50
    """held-out random layouts (N of --scenario, 2 obstacles, one episode each) per evaluation (0: none)

    Fifty, so that a collision rate moves in steps of 2 %, not 20 %. Each costs one episode of
    up to max_steps (about 1.6 s for 1,500 steps of an untrained policy here).
    """
    eval_max_steps: int | None = None
    """episode cap of the evaluations; unset: the scenario's max_steps"""
    checkpoint_every: int = 500_000
    """robot-steps between checkpoints in DIR/checkpoints (0: none)"""
    progress: bool = True
    """show a progress bar"""

    def __post_init__(self) -> None:
        check_choice("algo", self.algo, ALGORITHMS)
        check_choice("curriculum", self.curriculum, CURRICULA)
        if self.disturbance is not None:
            check_choice("disturbance", self.disturbance, disturbance_kinds(), "kind")
        if self.distribution is not None:
            check_choice("distribution", self.distribution, distribution_names())
        if not self.out:
            raise ValueError("out: an output directory is required, got ''")
        for name in ("timesteps", "n_envs", "n_steps", "batch_size", "n_epochs", "eval_episodes", "dagger_epochs"):
            check_int(name, getattr(self, name), 1)
        counts = ("eval_every", "checkpoint_every", "seed", "curriculum_max_obstacles", "eval_random", "dagger_rounds")
        for name in (*counts, "value_warmup"):
            check_int(name, getattr(self, name), 0)
        for name in ("train_max_steps", "eval_max_steps"):
            if getattr(self, name) is not None:
                check_int(name, getattr(self, name), 1)
        if self.init_temperature != 1.0 and (self.init is None or self.algo == "dagger"):
            raise ValueError(f"init_temperature: needs --init and ppo / maskable-ppo, got {self.init_temperature!r}")
        for name in ("curriculum_arena", "learning_rate", "clip_range", "max_grad_norm", "init_temperature"):
            check_number(name, getattr(self, name), positive=True)
        for name in ("curriculum_mix", "gamma", "gae_lambda", "dagger_beta"):
            if not 0.0 <= check_number(name, getattr(self, name)) <= 1.0:
                raise ValueError(f"{name}: expected a number in [0, 1], got {getattr(self, name)!r}")
        if not all(part.strip().isdigit() and int(part) > 0 for part in self.net_arch.split(",")):
            raise ValueError(f"net_arch: expected comma-separated positive sizes, got {self.net_arch!r}")
        for n in self.curriculum_robots:
            check_int("curriculum_robots", n, 1)
        for name in self.curriculum_disturbances:
            check_choice("curriculum_disturbances", name, tuple(DISTURBANCES), "disturbance")
        if self.expert is not None and self.algo != "dagger":
            raise ValueError(f"expert: only --algo dagger has an expert, got --algo {self.algo}")
        if self.algo == "dagger" and self.value_warmup:
            raise ValueError("value_warmup: dagger trains no value network; --value-warmup is for ppo / maskable-ppo")
        if self.algo == "dagger" and self.shield:
            raise ValueError("shield: dagger trains on the action masks; --shield is for ppo / maskable-ppo")
        TaskSettings(**self.task_overrides())  # names the field and value of a bad one

    def task_overrides(self) -> dict[str, Any]:
        """The env's observation, reward and episode-end arguments these settings give (:class:`TaskSettings`).

        Every field is passed, defaults included: the defaults are the env's own, so a run that
        leaves them unset trains on the env's default task.
        """
        return {name: getattr(self, name) for name in TASK_FIELDS}

    @property
    def hidden(self) -> list[int]:
        """Hidden layer sizes from :attr:`net_arch`."""
        return [int(part) for part in self.net_arch.split(",")]


def build_parser() -> argparse.ArgumentParser:
    """The flags of :class:`TrainSettings` (:func:`swarm_env.evaluation.flags.add_dataclass_arguments`)."""
    parser = argparse.ArgumentParser(
        prog="swarm-train",
        description="PPO, MaskablePPO or DAgger with one policy shared by all robots.",
    )
    add_dataclass_arguments(parser, TrainSettings)
    return parser


# --------------------------------------------------------------------------- the pieces of a run


def disturbance_overrides(args: TrainSettings) -> dict[str, Any]:
    """The disturbance fields the flags set (kind, distribution, magnitude)."""
    fields = (("disturbance", args.disturbance), ("distribution", args.distribution), ("magnitude", args.magnitude))
    return {k: v for k, v in fields if v is not None}


def training_scenario(args: TrainSettings) -> Scenario:
    """The scenario of ``--scenario`` with the disturbance overrides (training and evaluation)."""
    scenario = load_scenario(args.scenario)
    overrides = disturbance_overrides(args)
    return scenario.with_overrides(**overrides) if overrides else scenario


def make_env(args: TrainSettings, scenario: Scenario) -> tuple[ParkingVecEnv, VecEnv]:
    """The training adapter (the fixed scenario, or random scenarios with its number of robots); and the
    env the algorithm steps: the adapter, behind the shield with ``--shield``.

    Action masks are computed for MaskablePPO, and for the shield (its fast path, :mod:`train.safety`).
    """
    from train.adapter import ParkingVecEnv, RandomScenarios
    from train.safety import ShieldedVecEnv

    overrides: dict[str, Any] = {**disturbance_overrides(args), **args.task_overrides()}
    if args.train_max_steps is not None:
        overrides["max_steps"] = args.train_max_steps
    if args.algo in ("maskable-ppo", "dagger") or args.shield:
        overrides["action_mask"] = True
    source: Scenario | RandomScenarios = scenario
    if args.curriculum == "random":
        source = RandomScenarios(
            n_robots=scenario.n_robots,
            max_obstacles=args.curriculum_max_obstacles,
            arena_size=args.curriculum_arena,
            mix_in=scenario,
            mix_in_probability=args.curriculum_mix,
        )
    adapter = ParkingVecEnv(source, copies=args.n_envs, **overrides)
    return adapter, (ShieldedVecEnv(adapter) if args.shield else adapter)


def algorithm_class(algo: str) -> type[BaseAlgorithm]:
    """The SB3 class of ``--algo`` (sb3-contrib's MaskablePPO for ``maskable-ppo`` and ``dagger``)."""
    if algo in ("maskable-ppo", "dagger"):
        from sb3_contrib import MaskablePPO

        return MaskablePPO
    from stable_baselines3 import PPO

    return PPO


def make_model(args: TrainSettings, adapter: ParkingVecEnv, stepped: VecEnv, out: Path) -> tuple[BaseAlgorithm, VecEnv]:
    """The algorithm on ``stepped`` (monitored, rewards normalised when asked); and the wrapped env."""
    import torch
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from train.policy import GoalFeatures

    env: VecEnv = VecMonitor(stepped)
    if args.normalize_reward:
        env = VecNormalize(env, norm_obs=False, norm_reward=True, gamma=args.gamma)
    policy_kwargs: dict[str, Any] = {"net_arch": args.hidden, "activation_fn": torch.nn.Tanh}
    if args.goal_features:
        policy_kwargs["features_extractor_class"] = GoalFeatures
    lr = (lambda progress: args.learning_rate * progress) if args.anneal_lr else args.learning_rate
    model = algorithm_class(args.algo)(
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
    if args.init is not None:
        from train.policy import load_policy_weights
        from train.warmup import soften_policy

        load_policy_weights(model, args.init)
        soften_policy(model.policy, args.init_temperature)
    return model, env


def run_prefix(algo: str) -> str:
    """``--algo`` as a file-name prefix (checkpoints, TensorBoard runs): ``ppo``, ``maskable_ppo``."""
    return algo.replace("-", "_")


def controller_class(algo: str) -> type[PPOController]:
    """The evaluator's controller for models of ``--algo``."""
    from train.policy import MaskablePPOController, PPOController

    return MaskablePPOController if algo in ("maskable-ppo", "dagger") else PPOController


def make_callbacks(
    args: TrainSettings, scenario: Scenario, adapter: ParkingVecEnv, out: Path
) -> tuple[list[BaseCallback], SharedEvaluation]:
    """Episode charts, the shared evaluation, checkpoints and the progress bar, as the settings ask."""
    from stable_baselines3.common.callbacks import CheckpointCallback

    from train.adapter import held_out_scenarios
    from train.monitoring import EpisodeCharts, ProgressBar, SharedEvaluation

    held_out = held_out_scenarios(args.eval_random, n_robots=scenario.n_robots) if args.eval_random else []
    evaluation = SharedEvaluation(
        scenario,
        args.eval_every,
        args.eval_episodes,
        args.eval_max_steps,
        held_out,
        controller=controller_class(args.algo),
        shield=args.shield,
    )
    callbacks: list[BaseCallback] = [EpisodeCharts(), evaluation]
    if args.value_warmup:
        from train.warmup import ValueWarmup

        callbacks.append(ValueWarmup(args.value_warmup))
    if args.checkpoint_every:
        per_call = adapter.num_envs
        callbacks.append(
            CheckpointCallback(
                max(args.checkpoint_every // per_call, 1), str(out / "checkpoints"), name_prefix=run_prefix(args.algo)
            )
        )
    if args.progress:
        # SB3 runs whole rollouts of n_steps calls, each num_envs robot-steps.
        rollout = args.n_steps * adapter.num_envs
        callbacks.append(ProgressBar(-(-args.timesteps // rollout) * rollout))
    return callbacks, evaluation


def output_dir(out: str) -> tuple[Path, Path | None]:
    """``out`` as a directory, created if needed; and the topmost folder this call created (or ``None``).

    Raises:
        ValueError: ``out`` exists and is not a directory.
    """
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise ValueError(f"out: {out!r} exists and is not a directory")
    top = None
    if not path.exists():
        top = path.absolute()
        while not top.parent.exists():
            top = top.parent
    path.mkdir(parents=True, exist_ok=True)
    return path, top


def train(args: TrainSettings) -> dict[str, Any]:
    """Run one training; returns what ``settings.json`` records besides the settings.

    Everything that can be checked (scenario, overrides, adapter, model) is built before
    ``out`` is created, and a run that fails before writing a file removes the ``out`` it
    created. Torch's thread count is the caller's (``swarm-train`` sets one thread).

    Raises:
        ValueError: a bad scenario, override or output directory, naming it.
        ModuleNotFoundError: the ``rl`` extra is not installed.
    """
    # SB3 imports tensorboard only inside learn (and then raises ImportError): fail here instead.
    import tensorboard  # noqa: F401
    from stable_baselines3.common.callbacks import CallbackList

    from train.monitoring import plot_learning_curve

    scenario = training_scenario(args)
    adapter, stepped = make_env(args, scenario)
    model, env = make_model(args, adapter, stepped, Path(args.out))
    callbacks, evaluation = make_callbacks(args, scenario, adapter, Path(args.out))
    out, created = output_dir(args.out)
    start = time.perf_counter()
    try:
        model.learn(
            total_timesteps=args.timesteps,
            callback=CallbackList(callbacks),
            tb_log_name=f"{run_prefix(args.algo)}_{scenario.name.split(':')[0]}_seed{args.seed}",
        )
    except BaseException:
        if created is not None and not any(p.is_file() for p in created.rglob("*")):
            shutil.rmtree(created)
        raise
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
    algorithm = ("MaskablePPO" if args.algo == "maskable-ppo" else "PPO") + (" + shield" if args.shield else "")
    title = f"{algorithm} on {scenario.name}, seed {args.seed}"
    plot_learning_curve(out / "tb", out / "learning_curve.png", title, scenario.name, len(evaluation.held_out))
    env.close()
    return record
