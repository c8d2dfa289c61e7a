"""Tutorial: add a controller that ``swarm-eval`` finds by name and the shared evaluator measures.

A controller is a :class:`~swarm_env.evaluation.controller.Controller` subclass with a ``name``,
a frozen settings dataclass (its fields become ``swarm-eval`` flags, each field's docstring the
flag's help, and the keys of a scenario's ``[controllers.<name>]`` table) and ``plan(poses)``:
the ``(N, 3)`` poses in, a :class:`~swarm_env.evaluation.controller.Plan` of motion indices
out. The evaluator owns the episode loop, the safe fallback, the records and the statistics; a
controller adds numbers to the episode record by name through ``Plan.info["metrics"]`` (a
:class:`~swarm_env.evaluation.controller.Metric` each, with how the steps add up) and drawings
to the episode figures through ``Plan.info["overlays"]``.

Two controllers here: :class:`GoalSeeker`, written from scratch, and :class:`CautiousMPC`, a
variant of the switching MPC built on the engine's public API (a new design is a settings
class and :meth:`~baselines.mpc.SwitchingMPC.strategies`; here a constant extra clearance on
every polytope constraint). Put them in a module of your package and name each in one line of
the package's ``pyproject.toml`` (here the module is this file, ``add_controller``; in a package
of yours, ``your_package.module:GoalSeeker``)::

    [project.entry-points."swarm_env.controllers"]
    goal-seeker = "add_controller:GoalSeeker"
    cautious = "add_controller:CautiousMPC"

Once the package is installed, ``swarm-eval --help`` lists both with their flags,
``swarm-eval --controller goal-seeker --lookahead 5`` runs one, and ``--shield`` wraps it like
any other. Run this file to evaluate both on the thesis scenario without installing anything.
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.mpc import SwitchingMPC
from baselines.settings import SwitchingSettings
from baselines.strategies import Margin, Propagation, StageCost, Strategies
from swarm_env.dynamics import step
from swarm_env.evaluation.controller import Controller, Metric, Plan, build_settings
from swarm_env.scenario import SAFE_MOTION, Scenario
from swarm_env.validation import check_int, check_number


@dataclass(frozen=True)
class GoalSeekerSettings:
    """Settings of :class:`GoalSeeker` (``[controllers.goal-seeker]`` of a scenario)."""

    lookahead: int = 3
    """Steps each motion is held when comparing where the motions lead."""

    def __post_init__(self) -> None:
        check_int("lookahead", self.lookahead, 1)


class GoalSeeker(Controller):
    """Each robot takes the motion that, held for ``lookahead`` steps, ends nearest its goal."""

    name = "goal-seeker"
    settings_class = GoalSeekerSettings

    def __init__(self, scenario: Scenario | str | Path, **settings: Any) -> None:
        super().__init__(scenario)
        self.settings = build_settings(self.settings_class, self.name, self.scenario, settings)

    def plan(self, poses: np.ndarray) -> Plan:
        robot, sc = self.scenario.robot, self.scenario
        ends = np.repeat(poses[None], robot.n_motions, axis=0)  # (M, N, 3): one row per motion
        for _ in range(self.settings.lookahead):
            ends = step(ends, robot.v[:, None], robot.omega[:, None], sc.dt)
        distance = np.linalg.norm(ends[..., :2] - sc.goals, axis=-1)  # (M, N)
        motions = np.argmin(distance, axis=0)
        parked = np.linalg.norm(poses[:, :2] - sc.goals, axis=-1) <= sc.goal_tolerance
        motions[parked] = SAFE_MOTION
        moving = int(np.count_nonzero(motions != SAFE_MOTION))
        info = {"metrics": {"moving_share": Metric(moving, "rate")}}  # the share of robot-steps spent moving
        return Plan(motions[:, None].astype(np.int64), float(distance.min(axis=0).sum()), "feasible", info=info)


@dataclass(frozen=True)
class CautiousSettings(SwitchingSettings):
    """Settings of :class:`CautiousMPC`: the switching settings and the cushion."""

    cushion: float = 0.02
    """Extra clearance (m) every polytope constraint keeps, around obstacles and other robots alike."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_number("cushion", self.cushion)


@dataclass(frozen=True)
class Cushion(Margin):
    """A constant tightening of every constraint of eq. (10): ``c`` per robot, ``2 c`` per pair."""

    cushion: float = 0.0

    def single(self, uncertainty: np.ndarray) -> np.ndarray:
        return np.full(np.shape(uncertainty), self.cushion)

    def pair(self, uncertainty_i: np.ndarray, uncertainty_j: np.ndarray) -> np.ndarray:
        return np.full(np.broadcast_shapes(np.shape(uncertainty_i), np.shape(uncertainty_j)), 2.0 * self.cushion)


class CautiousMPC(SwitchingMPC):
    """The nominal switching MPC (cost (9), no uncertainty) keeping ``cushion`` more clearance."""

    name = "cautious"
    settings_class = CautiousSettings

    def strategies(self, scenario: Scenario, settings: CautiousSettings) -> Strategies:
        return Strategies(Propagation(), StageCost(), Cushion(settings.cushion))


if __name__ == "__main__":
    from swarm_env import load_scenario
    from swarm_env.evaluation import evaluate

    scenario = load_scenario("thesis")
    for controller in (GoalSeeker(scenario, lookahead=5), CautiousMPC(scenario, cushion=0.05)):
        result, _ = evaluate(controller, scenario, episodes=1, max_steps=200, show_progress=False)
        record = result["episodes"][0]
        extra = f", moving {record['moving_share']:.0%} of robot-steps" if "moving_share" in record else ""
        print(f"{controller.name}: final distances {record['final_distance']} m{extra}")
