"""``swarm-train --algo dagger``: behaviour cloning, then DAgger, with a registered controller as the expert.

Round 0 is behaviour cloning: the expert drives every episode and labels each state it visits.
Rounds ``1..R`` are DAgger (Ross, Gordon and Bagnell, 2011): at each step of an episode the
expert's motion is executed with probability ``beta ** r`` and the learner's otherwise, and the
expert labels every state visited either way; after each round the learner is fitted to all
labels so far. A label is each robot's own motion in the expert's joint plan
(:meth:`swarm_env.evaluation.controller.Controller.act`, the first motion of its switching
sequence, with the controller's safe fallback), so any registered controller can teach: by
default the exact nominal MPC, the stochastic MPC on episodes with a disturbance.

Masks apply throughout: the simulators compute the env's action masks (``action_mask=True``,
:mod:`swarm_env.masks`), a motion a mask forbids is never executed (the expert's is replaced by
spinning, the env's safe motion; the learner only picks allowed ones), and the learner is
fitted by cross-entropy of its *masked* logits. Labels a mask forbids and states with a single
allowed motion (no gradient under masked logits) are counted and left out.

The learner is the network of ``--algo maskable-ppo`` (a sb3-contrib MaskablePPO policy shared
by all robots, same ``--net-arch`` and ``--goal-features``), so the run's ``DIR/model.zip``
loads as ``maskable-ppo:DIR/model.zip`` in ``swarm-eval`` and seeds RL with
``swarm-train --algo maskable-ppo --init DIR/model.zip`` (or ``--algo ppo``:
:func:`train.policy.load_policy_weights`). Episodes come from :class:`train.curriculum.Curriculum`, shaped by
``--curriculum-robots``, ``--curriculum-max-obstacles``, ``--curriculum-mix`` and
``--curriculum-disturbances`` (the arena is scaled per ``N``; ``--curriculum-arena`` belongs to
the fixed-``N`` curriculum of ``--curriculum random``); ``--disturbance``, ``--distribution``
and ``--magnitude``, when given, replace every episode's disturbance.

Budget: ``--timesteps`` robot-steps of rollouts in all, split evenly over the ``R + 1`` rounds;
the record (``DIR/settings.json``) gives the wall time, robot-steps and expert calls (one joint
plan per team step) of each round.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

import numpy as np

from swarm_env.evaluation.controller import Controller
from swarm_env.evaluation.registry import make_controller
from swarm_env.scenario import SAFE_MOTION, Scenario
from train.curriculum import Curriculum

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

    from train.ppo import TrainSettings

#: Generator seeds of the layouts evaluated between rounds: in no curriculum and no evaluated set.
VALIDATION_SEED_BASE = 500_000


class Labels(NamedTuple):
    """Labelled states, one row per robot-step: what the learner is fitted to.

    Attributes:
        observations: ``(K, obs_dim)`` float32, the env's per-robot observations.
        masks: ``(K, M)`` bool, the env's action masks at those states.
        motions: ``(K,)`` int64, the expert's motion for that robot.
    """

    observations: np.ndarray
    masks: np.ndarray
    motions: np.ndarray

    @classmethod
    def concatenate(cls, parts: list[Labels]) -> Labels:
        """All rows of ``parts``, in order."""
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in cls._fields))


class EpisodeSource(Protocol):
    """Where :func:`collect` takes its episodes from: :class:`train.curriculum.Curriculum` or any other source."""

    def draw(self, rng: np.random.Generator) -> tuple[Scenario, str]:
        """One episode's scenario and the name of its disturbance."""


class Learner(Protocol):
    """What DAgger trains: a shared policy over per-robot observations and masks."""

    def act(self, observations: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """``(K,)`` motions for ``(K, obs_dim)`` observations, each allowed by its ``(K, M)`` mask."""

    def fit(self, labels: Labels) -> dict[str, float]:
        """Fit to ``labels`` (all of them so far); returns numbers for the record."""


def default_expert(scenario: Scenario) -> str:
    """The exact nominal MPC, or the stochastic MPC where the scenario has a disturbance."""
    return "nominal" if scenario.disturbance.kind == "none" else "stochastic"


@dataclass
class _Slot:
    """One episode in progress: its simulator, expert and current observation and masks."""

    sim: Any
    expert: Controller
    observations: np.ndarray  # (N, obs_dim)
    masks: np.ndarray  # (N, M) bool


@dataclass
class Rollouts:
    """What :func:`collect` gathered: the labels and the counts of the rounds' cost and outcome."""

    labels: Labels
    robot_steps: int = 0
    expert_calls: int = 0
    expert_seconds: float = 0.0
    episodes: int = 0
    parked: int = 0
    collided: int = 0
    outside_mask: int = 0
    forced: int = 0


def _start(
    curriculum: EpisodeSource,
    expert: str | None,
    rng: np.random.Generator,
    max_steps: int | None,
    fixed: dict,
    task: dict,
):
    """A new episode slot: a drawn scenario, its simulator (``task``'s settings) reset with a drawn seed, its expert."""
    from swarm_env.batched import BatchedParking

    scenario, _ = curriculum.draw(rng)
    if fixed:
        scenario = scenario.with_overrides(**fixed)
    overrides: dict[str, Any] = {**task, "action_mask": True}
    if max_steps is not None:
        overrides["max_steps"] = max_steps
    sim = BatchedParking(scenario, 1, autoreset=False, **overrides)
    seed = int(rng.integers(2**31))
    obs, infos = sim.reset(seed=seed)
    controller = make_controller(expert or default_expert(sim.scenario), sim.scenario)
    controller.reset()
    controller.seed(seed)
    return _Slot(sim, controller, obs[0], infos["action_mask"][0].astype(bool))


def collect(
    curriculum: EpisodeSource,
    learner: Learner | None,
    expert: str | None,
    robot_steps: int,
    beta: float,
    rng: np.random.Generator,
    slots: int = 8,
    max_steps: int | None = None,
    fixed: dict[str, Any] | None = None,
    task: dict[str, Any] | None = None,
) -> Rollouts:
    """Run episodes of the curriculum until ``robot_steps`` robot-steps, the expert labelling every state.

    Args:
        curriculum: where the episodes come from (a :class:`train.curriculum.Curriculum` or another source).
        learner: the policy executed with probability ``1 - beta`` per step (``None``: only the expert).
        expert: a registered controller name (``None``: :func:`default_expert` per episode).
        robot_steps: robot-steps to collect (episodes still running at the end are cut there).
        beta: probability of executing the expert's motions at a step (all robots of the episode).
        rng: the generator of layouts, seeds and the mixture.
        slots: episodes stepped together (the learner acts on all of them in one call).
        max_steps: episode cap (``None``: the scenario's).
        fixed: disturbance overrides applied to every episode (``None``: the curriculum's).
        task: the env's observation, reward and episode-end arguments (``None``: its defaults;
            :meth:`train.ppo.TrainSettings.task_overrides`).
    """
    running = [_start(curriculum, expert, rng, max_steps, fixed or {}, task or {}) for _ in range(slots)]
    out = Rollouts(Labels(np.zeros((0, 0), np.float32), np.zeros((0, 0), bool), np.zeros(0, np.int64)))
    parts: list[Labels] = []
    while out.robot_steps < robot_steps:
        observations = np.concatenate([s.observations for s in running])
        masks = np.concatenate([s.masks for s in running])
        learned = learner.act(observations, masks) if learner is not None and beta < 1.0 else None
        row = 0
        for k, slot in enumerate(running):
            n = slot.sim.n_robots
            start = time.perf_counter()
            plan = slot.expert.act(slot.sim.poses[0])
            out.expert_seconds += time.perf_counter() - start
            out.expert_calls += 1
            labels = np.array([plan[a] for a in slot.expert.agents], dtype=np.int64)
            parts.append(Labels(slot.observations, slot.masks, labels))
            if learned is None or rng.random() < beta:
                executed = np.where(slot.masks[np.arange(n), labels], labels, SAFE_MOTION)
            else:
                executed = learned[row : row + n]
            row += n
            obs, _, terminated, truncated, infos = slot.sim.step(executed[None])
            out.robot_steps += n
            if terminated[0] or truncated[0]:
                out.episodes += 1
                out.parked += int(infos["parked"][0].all())
                out.collided += int(infos["collided"][0].any())
                running[k] = _start(curriculum, expert, rng, max_steps, fixed or {}, task or {})
            else:
                slot.observations, slot.masks = obs[0], infos["action_mask"][0].astype(bool)
    labels = Labels.concatenate(parts)
    allowed = labels.masks[np.arange(len(labels.motions)), labels.motions]
    informative = labels.masks.sum(axis=1) > 1
    out.outside_mask = int((~allowed).sum())
    out.forced = int((allowed & ~informative).sum())
    keep = allowed & informative
    out.labels = Labels(labels.observations[keep], labels.masks[keep], labels.motions[keep])
    return out


class PolicyLearner:
    """A MaskablePPO model's policy network as the learner: masked argmax to act, cross-entropy to fit.

    Args:
        model: the sb3-contrib MaskablePPO model whose policy is trained in place.
        learning_rate: Adam's step size.
        batch_size: rows per gradient step.
        epochs: passes over the labels per :meth:`fit`.
        seed: seeds the order of the rows.
    """

    def __init__(self, model: BaseAlgorithm, learning_rate: float, batch_size: int, epochs: int, seed: int) -> None:
        import torch

        self.model = model
        self.batch_size = batch_size
        self.epochs = epochs
        self.rng = np.random.default_rng(seed)
        self.optimizer = torch.optim.Adam(model.policy.parameters(), lr=learning_rate)

    def act(self, observations: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """The most probable allowed motion of each row (what ``maskable-ppo:PATH`` executes)."""
        actions, _ = self.model.predict(observations, deterministic=True, action_masks=masks)
        return np.asarray(actions, dtype=np.int64)

    def logits(self, observations: Any) -> Any:
        """``(K, M)`` unmasked logits of the policy at ``(K, obs_dim)`` observations (a tensor)."""
        policy = self.model.policy
        features = policy.extract_features(observations, policy.pi_features_extractor)
        return policy.action_net(policy.mlp_extractor.forward_actor(features))

    def fit(self, labels: Labels) -> dict[str, float]:
        """``epochs`` passes of Adam on the masked cross-entropy; the last pass's mean loss and agreement."""
        import torch

        obs = torch.as_tensor(labels.observations)
        masks = torch.as_tensor(labels.masks)
        motions = torch.as_tensor(labels.motions)
        self.model.policy.set_training_mode(True)
        loss_sum = agree = 0.0
        for _ in range(self.epochs):
            loss_sum = agree = 0.0
            for batch in np.array_split(self.rng.permutation(len(motions)), max(len(motions) // self.batch_size, 1)):
                # The same masking as sb3-contrib's MaskableCategoricalDistribution.
                logits = torch.where(masks[batch], self.logits(obs[batch]), torch.tensor(-1e8))
                loss = torch.nn.functional.cross_entropy(logits, motions[batch], reduction="sum")
                self.optimizer.zero_grad()
                (loss / len(batch)).backward()
                self.optimizer.step()
                loss_sum += float(loss.detach())
                agree += float((logits.argmax(dim=1) == motions[batch]).sum())
        self.model.policy.set_training_mode(False)
        return {"loss": loss_sum / max(len(motions), 1), "agreement": agree / max(len(motions), 1)}


def agreement(learner: Learner, labels: Labels) -> float:
    """Share of ``labels`` rows where the learner picks the expert's motion."""
    return float(np.mean(learner.act(labels.observations, labels.masks) == labels.motions))


def validate(model: BaseAlgorithm, scenarios: list[Scenario], max_steps: int | None) -> dict[str, float]:
    """Success and collision rates of ``maskable-ppo`` on ``scenarios`` (one episode each, seed 0)."""
    from swarm_env.evaluation.report import summarize
    from swarm_env.evaluation.runner import evaluate
    from train.policy import MaskablePPOController

    records = []
    for scenario in scenarios:
        result, _ = evaluate(
            MaskablePPOController(scenario, model=model), scenario, episodes=1, seed=0, max_steps=max_steps,
            show_progress=False,
        )  # fmt: skip
        records += result["episodes"]
    summary = summarize(records)
    return {"success_rate": float(summary["success_rate"]), "collision_rate": float(summary["collision_rate"])}


def fit_round(learner: Learner, parts: list[Labels], rollouts: Rollouts, r: int, beta: float, begin: float) -> dict:
    """Fit ``learner`` to every label so far (``parts`` gains the round's) and return the round's record.

    The record: the round's counts, the learner's agreement with the new labels before the fit, the
    fit's losses and the wall time since ``begin`` (:func:`time.perf_counter`).
    """
    fresh = agreement(learner, rollouts.labels) if len(rollouts.labels.motions) else float("nan")
    parts.append(rollouts.labels)
    fitted = learner.fit(Labels.concatenate(parts))
    return {
        "round": r,
        "beta": beta,
        "robot_steps": rollouts.robot_steps,
        "expert_calls": rollouts.expert_calls,
        "expert_s": round(rollouts.expert_seconds, 1),
        "episodes": rollouts.episodes,
        "parked": rollouts.parked,
        "collided": rollouts.collided,
        "labels": int(len(rollouts.labels.motions)),
        "labels_outside_mask": rollouts.outside_mask,
        "labels_forced": rollouts.forced,
        "agreement_before_fit": round(fresh, 4),
        **{f"fit_{k}": round(v, 4) for k, v in fitted.items()},
        "wall_s": round(time.perf_counter() - begin, 1),
    }


def curriculum_of(args: TrainSettings) -> Curriculum:
    """The curriculum of ``swarm-train``'s ``--curriculum-*`` flags, ``--scenario`` mixed in."""
    return Curriculum(
        robots=tuple(args.curriculum_robots),
        max_obstacles=args.curriculum_max_obstacles,
        mix_in=args.scenario,
        mix_in_probability=args.curriculum_mix,
        disturbances=tuple(args.curriculum_disturbances),
    )


def train_dagger(args: TrainSettings) -> dict[str, Any]:
    """One DAgger run as ``swarm-train`` settings say; writes ``DIR/model.zip`` and ``DIR/settings.json``.

    After each round the policy is evaluated on ``--eval-random`` generated layouts (``N`` of
    ``--scenario``, 2 obstacles, seeds from :data:`VALIDATION_SEED_BASE`: held out from the
    curriculum and from every evaluated set, so nothing is selected on a test layout).

    Raises:
        ValueError: a bad expert, scenario or curriculum, naming it.
    """
    from swarm_env.scenario import random_scenario
    from train.ppo import disturbance_overrides, make_env, make_model, output_dir, training_scenario

    if args.expert is not None:
        make_controller(args.expert, training_scenario(args))  # an unknown name fails before any rollout
    curriculum = curriculum_of(args)
    fixed = disturbance_overrides(args)
    scenario = training_scenario(args)
    adapter, stepped = make_env(args, scenario)
    model, _ = make_model(args, adapter, stepped, Path(args.out))
    learner = PolicyLearner(model, args.learning_rate, args.batch_size, args.dagger_epochs, args.seed)
    held = [
        random_scenario(scenario.n_robots, 2, VALIDATION_SEED_BASE + k).with_overrides(**fixed)
        for k in range(args.eval_random)
    ]
    out, _ = output_dir(args.out)
    rng = np.random.default_rng(args.seed)
    per_round = -(-args.timesteps // (args.dagger_rounds + 1))
    parts: list[Labels] = []
    history: list[dict[str, Any]] = []
    start = time.perf_counter()
    for r in range(args.dagger_rounds + 1):
        begin = time.perf_counter()
        beta = 1.0 if r == 0 else args.dagger_beta**r
        rollouts = collect(
            curriculum, learner if r else None, args.expert, per_round, beta, rng, args.n_envs,
            args.train_max_steps, fixed, args.task_overrides(),
        )  # fmt: skip
        entry = fit_round(learner, parts, rollouts, r, beta, begin)
        if held:
            entry.update({f"validation_{k}": v for k, v in validate(model, held, args.eval_max_steps).items()})
        history.append(entry)
        if args.progress:
            print(f"swarm-train: dagger round {r}: {json.dumps(entry)}", flush=True)
    wall = time.perf_counter() - start
    model.save(out / "model.zip")
    record = {
        "settings": dataclasses.asdict(args),
        "scenario_name": scenario.name,
        "expert": args.expert or "nominal (stochastic under disturbance)",
        "timesteps_done": sum(e["robot_steps"] for e in history),
        "expert_calls": sum(e["expert_calls"] for e in history),
        "wall_time_s": round(wall, 1),
        "task": model.swarm_task,
        "rounds": history,
    }
    (out / "settings.json").write_text(json.dumps(record, indent=2) + "\n")
    return record
