"""A BenchMARL policy behind the common controller interface (``swarm-eval --controller benchmarl:PATH``).

``python -m train.benchmarl_run`` trains MAPPO (or IPPO) on :class:`swarm_env.benchmarl.ParkingTask`
and writes ``DIR/policy.pt``: the shared actor's weights and what rebuilds it. BenchMARL's
actor for discrete motions is a torchrl ``MultiAgentMLP`` with one parameter set shared by
all robots (``share_param_policy``), logits into a ``Categorical``; with shared parameters
it is one plain MLP applied to each robot's observation, so this loader rebuilds it as a
``torch.nn.Sequential`` with the same layer indices and needs torch only (no torchrl, no
BenchMARL at evaluation time). As :mod:`train.policy` does, each robot's observation comes
from the env's own code (:class:`swarm_env.task.Task`).

A policy trained with the env's action masks (``swarm-benchmarl --action-mask``: BenchMARL's
actor is then a ``MaskedCategorical`` in collection and in the PPO loss) keeps them here: each
step it takes the highest-logit motion among those :class:`swarm_env.masks.ActionMasker`
allows on the evaluated scenario (its disturbance bound), as ``maskable-ppo:PATH`` does, and
samples among them only. A file without the ``action_mask`` entry acts unmasked.

``policy.pt`` (``torch.load(..., weights_only=True)``)::

    {"schema": "swarm_env-benchmarl/1", "algorithm": "mappo", "scenario": "thesis",
     "obs_dim": 29, "n_motions": 2, "task": {"n_neighbors": 3, "n_obstacles_observed": 3},
     "goal_features": True, "action_mask": False, "num_cells": [64, 64], "activation": "Tanh",
     "state_dict": {"0.weight": ..., "0.bias": ..., "2.weight": ...}, "versions": {...}}
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from swarm_env.evaluation.controller import Controller, Plan, build_settings
from swarm_env.masks import ActionMasker
from swarm_env.scenario import Scenario
from swarm_env.task import Task, TaskSettings
from swarm_env.validation import check_bool

#: The ``schema`` of the files this loader reads.
SCHEMA = "swarm_env-benchmarl/1"
#: Activations the saved network may name (those of ``torch.nn`` taking no argument).
ACTIVATIONS = ("Tanh", "ReLU", "ELU", "LeakyReLU", "SiLU", "GELU")
#: Entries added by :func:`goal_features` to the env's observation.
N_GOAL_FEATURES = 3


def goal_features(observation: torch.Tensor) -> torch.Tensor:
    """The observation ``(..., obs_dim)`` with the goal's unit direction and log-distance appended.

    The same three features as :class:`train.policy.GoalFeatures` (the PPO reference's
    network): raw goal coordinates shrink from metres to the 5 cm tolerance, so an MLP sees
    almost the same input in every direction near the goal; ``(x, y) / d`` keeps the direction
    at full scale and ``log d`` resolves the distance near zero (entries 2-4 are ``x, y, d``).
    """
    goal, distance = observation[..., 2:4], observation[..., 4:5].clamp_min(1e-4)
    return torch.cat([observation, goal / distance, torch.log(distance)], dim=-1)


def actor_network(num_cells: list[int], activation: str, n_inputs: int, n_motions: int) -> torch.nn.Sequential:
    """The shared actor MLP, laid out as torchrl's ``MLP`` (linear layers at the even indices).

    Raises:
        ValueError: an unknown ``activation`` or a non-positive layer width.
    """
    if activation not in ACTIVATIONS:
        raise ValueError(f"activation: expected one of {list(ACTIVATIONS)}, got {activation!r}")
    if not num_cells or any(not isinstance(c, int) or c <= 0 for c in num_cells):
        raise ValueError(f"num_cells: expected a non-empty list of positive integers, got {num_cells!r}")
    layers: list[torch.nn.Module] = []
    width = n_inputs
    for cells in num_cells:
        layers += [torch.nn.Linear(width, cells), getattr(torch.nn, activation)()]
        width = cells
    layers.append(torch.nn.Linear(width, n_motions))
    return torch.nn.Sequential(*layers)


def load_policy_file(path: str | Path) -> dict[str, Any]:
    """The contents of a ``policy.pt`` (or of ``DIR/policy.pt`` for a run directory).

    Raises:
        ValueError: a missing file, a file torch cannot read safely, or one of another schema.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "policy.pt"
    if not path.is_file():
        raise ValueError(f"model: file not found: {str(path)!r} (python -m train.benchmarl_run writes DIR/policy.pt)")
    try:
        saved = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - any unreadable file is a bad argument
        raise ValueError(f"model: {str(path)!r} is not a torch file ({err})") from None
    if not isinstance(saved, dict) or saved.get("schema") != SCHEMA:
        found = saved.get("schema") if isinstance(saved, dict) else type(saved).__name__
        raise ValueError(f"model: {str(path)!r} has schema {found!r}, expected {SCHEMA!r}")
    return saved


@dataclass(frozen=True)
class BenchMARLSettings:
    """Settings of the BenchMARL controller.

    Attributes:
        model: path of the ``policy.pt`` written by ``python -m train.benchmarl_run`` (or its directory).
        deterministic: take the most probable motion (``False``: sample, seeded per episode).
    """

    model: str
    deterministic: bool = True

    def __post_init__(self) -> None:
        check_bool("deterministic", self.deterministic)


class BenchMARLController(Controller):
    """A policy trained with BenchMARL: the shared actor on every robot's observation, each step."""

    name = "benchmarl"
    settings_class = BenchMARLSettings
    argument = "model"

    def __init__(self, scenario: Scenario | str | Path, model: str | Path, **settings: Any) -> None:
        """Load the actor and check it fits the scenario.

        Args:
            scenario: the task the policy controls.
            model: ``policy.pt`` path or the run directory holding it.
            **settings: ``deterministic``; any other is rejected by name.

        Raises:
            ValueError: missing or unreadable file, or a policy whose observation size or
                number of motions does not match the scenario (naming both).
        """
        super().__init__(scenario)
        self.settings = build_settings(self.settings_class, self.name, self.scenario, {"model": str(model), **settings})
        saved = load_policy_file(model)
        self.algorithm = str(saved["algorithm"])
        self.task = Task(self.scenario, TaskSettings(**saved["task"]), 1)
        obs_dim, n_motions = self.task.settings.obs_dim, self.scenario.robot.n_motions
        if int(saved["obs_dim"]) != obs_dim or int(saved["n_motions"]) != n_motions:
            raise ValueError(
                f"model: {str(model)!r} observes {saved['obs_dim']} entries and chooses among {saved['n_motions']} "
                f"motions, but scenario {self.scenario.name!r} gives {obs_dim} and has {n_motions}"
            )
        self.goal_features = bool(saved["goal_features"])
        n_inputs = obs_dim + (N_GOAL_FEATURES if self.goal_features else 0)
        self.network = actor_network(list(saved["num_cells"]), str(saved["activation"]), n_inputs, n_motions)
        self.network.load_state_dict(saved["state_dict"])
        self.network.eval()
        # Trained on masked categoricals: its logits of disallowed motions were never trained down.
        self.masker = ActionMasker(self.scenario) if bool(saved.get("action_mask", False)) else None
        self._generator = torch.Generator().manual_seed(0)

    def seed(self, seed: int) -> None:
        """Seed the sampling of motions (used when ``deterministic=False``)."""
        self._generator = torch.Generator().manual_seed(int(seed))

    def observations(self, poses: np.ndarray) -> np.ndarray:
        """Per-robot observations ``(N, obs_dim)`` at ``poses`` ``(N, 3)``, the env's own code."""
        batch = np.asarray(poses, dtype=np.float64)[None]  # (1, N, 3)
        return self.task.observe(batch, self.task.measure(batch))[0]

    def logits(self, poses: np.ndarray) -> torch.Tensor:
        """``(N, M)``: the actor's logits for each robot at ``poses``."""
        obs = torch.from_numpy(np.ascontiguousarray(self.observations(poses)))
        if self.goal_features:
            obs = goal_features(obs)
        # One thread: a network this small is slower on several, and evaluation workers share the cores.
        before = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            with torch.no_grad():
                return self.network(obs)
        finally:
            torch.set_num_threads(before)

    def action_masks(self, poses: np.ndarray) -> np.ndarray | None:
        """``(N, M)`` bool: the motions each robot may take at ``poses``; None for a policy trained without masks."""
        if self.masker is None:
            return None
        return self.masker(np.asarray(poses, dtype=np.float64)[None])[0].astype(bool)

    def masked_logits(self, poses: np.ndarray) -> torch.Tensor:
        """``(N, M)``: :meth:`logits` with the disallowed motions at ``-inf`` (unchanged without masks)."""
        logits = self.logits(poses)
        masks = self.action_masks(poses)
        if masks is None:
            return logits
        return logits.masked_fill(~torch.from_numpy(masks), -torch.inf)

    def plan(self, poses: np.ndarray) -> Plan:
        """One (allowed) motion per robot from the shared actor; cost = sum of squared goal distances, eq. (9)."""
        logits = self.masked_logits(poses)
        if self.settings.deterministic:
            motions = logits.argmax(dim=-1)
        else:
            # Inverse CDF on one uniform per robot: torch.multinomial with a generator costs ~10 ms a call here.
            cdf = torch.softmax(logits, dim=-1).cumsum(dim=-1)
            uniform = torch.rand(len(cdf), 1, generator=self._generator)
            if self.masker is not None:
                # On the total mass, so that rounding cannot step past the last allowed motion into a masked one.
                uniform = uniform * cdf[:, -1:]
            motions = (cdf < uniform).sum(dim=-1).clamp_max(cdf.shape[-1] - 1)
        cost = float(np.sum((np.asarray(poses)[:, :2] - self.scenario.goals) ** 2))
        return Plan(motions.numpy().astype(np.int64).reshape(-1, 1), cost, "feasible")

    def probabilities(self, poses: np.ndarray) -> np.ndarray:
        """``(N, M)``: the actor's probability of each (allowed) motion for each robot (a safety shield's tie-break)."""
        return torch.softmax(self.masked_logits(poses), dim=-1).numpy().astype(np.float64)
