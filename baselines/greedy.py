"""The greedy controller: the seed's auxiliary switching law alone, collision-unaware.

Each robot applies ``argmin_sigma DeltaV_sigma`` (section 3.4) with its goal as the reference.
It parks a lone robot (global practical stability of the law) and is the floor every MPC
should beat on scenarios where robots or obstacles are in the way.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.auxiliary import SwitchedAffine, auxiliary_motions
from swarm_env.evaluation.controller import Controller, Plan, build_settings
from swarm_env.scenario import Scenario


@dataclass(frozen=True)
class GreedySettings:
    """The greedy controller has no tuning knobs; the dataclass keeps the interface uniform."""


class GreedyController(Controller):
    """Auxiliary switching law towards each robot's goal (no constraints)."""

    name = "greedy"
    settings_class = GreedySettings

    def __init__(self, scenario: Scenario | str | Path, **settings: Any) -> None:
        super().__init__(scenario)
        self.settings = build_settings(self.settings_class, self.name, self.scenario, settings)
        self.system = SwitchedAffine.from_robot(self.scenario.robot, self.scenario.dt)

    def plan(self, poses: np.ndarray) -> Plan:
        motions = auxiliary_motions(poses, self.scenario.goals, self.system)
        cost = float(np.sum((poses[:, :2] - self.scenario.goals) ** 2))
        return Plan(motions[:, None].astype(np.int64), cost, "optimal")
