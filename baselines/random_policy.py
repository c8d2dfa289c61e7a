"""The random controller: each robot draws a motion uniformly, from a generator seeded per episode.

The floor of the comparisons (SPEC section 10): with ``swarm-eval --shield`` it shows what
safety alone buys, with no notion of the goal.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.evaluation.controller import Controller, Plan, build_settings
from swarm_env.scenario import Scenario
from swarm_env.validation import check_int


@dataclass(frozen=True)
class RandomSettings:
    """Settings of :class:`RandomController`."""

    seed_offset: int = 0
    """Added to the episode's seed to seed the motion generator (a second stream for the same episodes)."""

    def __post_init__(self) -> None:
        check_int("seed_offset", self.seed_offset, 0)


class RandomController(Controller):
    """Uniform motions for every robot, every step: ``sigma_i(k) ~ U{0, ..., M - 1}``."""

    name = "random"
    settings_class = RandomSettings

    def __init__(self, scenario: Scenario | str | Path, **settings: Any) -> None:
        super().__init__(scenario)
        self.settings = build_settings(self.settings_class, self.name, self.scenario, settings)
        self._rng = np.random.default_rng(self.settings.seed_offset)

    def seed(self, seed: int) -> None:
        self._rng = np.random.default_rng([seed, self.settings.seed_offset])

    def plan(self, poses: np.ndarray) -> Plan:
        motions = self._rng.integers(self.scenario.robot.n_motions, size=(len(poses), 1))
        return Plan(motions.astype(np.int64), float("nan"), "feasible")

    def probabilities(self, poses: np.ndarray) -> np.ndarray:
        """``(N, M)`` probability of each motion (uniform), for a safety shield's tie-break."""
        n_motions = self.scenario.robot.n_motions
        return np.full((len(poses), n_motions), 1.0 / n_motions)
