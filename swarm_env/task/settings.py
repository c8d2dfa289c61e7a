"""The task's settings and the env's keyword arguments (observation, reward and episode end).

:class:`TaskSettings` holds what the env's keyword arguments set besides the scenario's own
fields; :func:`resolve` splits those arguments between the two and validates them.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from swarm_env.scenario import Scenario, load_scenario
from swarm_env.scenario.model import MAX_STEPS
from swarm_env.task.fields import NEIGHBOR_FIELDS, OBSTACLE_FIELDS, OWN_FIELDS, Field
from swarm_env.validation import check_bool, check_choice, check_int, check_number

#: Keyword overrides forwarded to :meth:`Scenario.with_overrides`.
SCENARIO_OVERRIDES = ("max_steps", "dt", "goal_tolerance", "disturbance", "distribution", "magnitude", "heading")
COLLISION_MODES = ("terminate", "continue")
#: Most neighbour (or obstacle) slots of an observation: 4 numbers each, padded beyond the team.
MAX_SLOTS = 1000


@dataclass(frozen=True)
class TaskSettings:
    """Observation, reward and episode-end settings shared by the env and the batched sim.

    Attributes:
        collision: ``"terminate"`` ends the episode for the team at the first collision;
            ``"continue"`` lets robots overlap (no contact physics) and keeps penalising.
        n_neighbors: other robots observed per robot (the nearest ones; padded).
        n_obstacles_observed: obstacles observed per robot (the nearest surfaces; padded).
        progress_weight: reward per unit of progress, progress being the decrease of the
            distance to the goal in units of the largest displacement of one step ``a_1 T``.
        park_bonus: reward on entering the goal tolerance; the same amount is taken back on
            leaving it, so oscillating across the boundary earns nothing.
        time_penalty: cost per step for each robot not parked (the team wants to finish).
        collision_penalty: cost per step for each robot in collision (true geometry).
        clearance_weight: clearance shaping, the most it costs a robot per step: each robot,
            parked or not, pays ``clearance_weight * (1 - min(max(c, 0), clearance_margin) /
            clearance_margin)`` at every step, ``c`` its smallest clearance (m) to another robot
            or an obstacle at the sampling instant (:class:`~swarm_env.task.Measurements`).
            Zero at ``c >= clearance_margin``, rising linearly to the full weight at contact,
            and the full weight in any overlap (``c < 0``). ``0`` (the default) leaves the
            term out of the computation altogether, so the default reward is that of the env
            without it, bit for bit. Unlike the progress and parking terms it is not a
            potential difference: it changes which paths are best, not only how fast they
            are learnt.
        clearance_margin: the clearance (m, ``> 0``) from which the shaping costs nothing.
        action_mask: put the allowed motions of every robot in the infos (``action_mask``,
            ``int8`` of length ``M``; :mod:`swarm_env.masks`, SPEC section 10).
    """

    collision: str = "terminate"
    n_neighbors: int = 3
    n_obstacles_observed: int = 3
    progress_weight: float = 1.0
    park_bonus: float = 10.0
    time_penalty: float = 0.01
    collision_penalty: float = 20.0
    clearance_weight: float = 0.0
    clearance_margin: float = 0.1
    action_mask: bool = False

    def __post_init__(self) -> None:
        check_choice("collision", self.collision, COLLISION_MODES)
        check_bool("action_mask", self.action_mask)
        for name in ("n_neighbors", "n_obstacles_observed"):
            if check_int(name, getattr(self, name), 0) > MAX_SLOTS:
                raise ValueError(f"{name}: at most {MAX_SLOTS} observation slots, got {getattr(self, name)}")
        for name in ("progress_weight", "park_bonus", "time_penalty", "collision_penalty", "clearance_weight"):
            check_number(name, getattr(self, name))
        check_number("clearance_margin", self.clearance_margin, positive=True)

    @property
    def obs_dim(self) -> int:
        """Length of the per-robot observation vector."""
        return (
            len(OWN_FIELDS) + len(NEIGHBOR_FIELDS) * self.n_neighbors + len(OBSTACLE_FIELDS) * self.n_obstacles_observed
        )

    def layout(self) -> tuple[tuple[Field, int | None], ...]:
        """``(field, slot)`` of every observation index; ``slot`` is ``None`` for own fields.

        Neighbour slots are ``0 .. n_neighbors - 1``, obstacle slots follow them.
        """
        own = [(f, None) for f in OWN_FIELDS]
        neighbors = [(f, j) for j in range(self.n_neighbors) for f in NEIGHBOR_FIELDS]
        obstacles = [(f, self.n_neighbors + k) for k in range(self.n_obstacles_observed) for f in OBSTACLE_FIELDS]
        return tuple(own + neighbors + obstacles)


_SETTING_NAMES = tuple(f.name for f in fields(TaskSettings))
KNOWN_ARGUMENTS = ("max_cycles",) + SCENARIO_OVERRIDES + _SETTING_NAMES


def resolve(scenario: str | Scenario, where: str, overrides: dict[str, Any]) -> tuple[Scenario, TaskSettings]:
    """Scenario (after overrides) and task settings from the env's keyword arguments.

    Args:
        scenario: anything :func:`load_scenario` accepts.
        where: name of the caller, for error messages.
        overrides: ``max_steps`` (or PettingZoo's ``max_cycles``), the disturbance fields,
            ``dt``, ``goal_tolerance`` and the fields of :class:`TaskSettings`.

    Raises:
        ValueError: an unknown argument, both ``max_steps`` and ``max_cycles``, or an
            invalid value (named).
    """
    base = load_scenario(scenario)
    for key in overrides:
        if key not in KNOWN_ARGUMENTS:
            raise ValueError(f"{where}: unknown argument {key!r}; expected one of {', '.join(KNOWN_ARGUMENTS)}")
    scenario_kw = {k: v for k, v in overrides.items() if k in SCENARIO_OVERRIDES}
    if "max_cycles" in overrides:
        if "max_steps" in overrides:
            raise ValueError(f"{where}: give max_steps or its alias max_cycles, not both")
        cycles = scenario_kw["max_steps"] = check_int("max_cycles (max_steps)", overrides["max_cycles"], 1)
        if cycles > MAX_STEPS:
            raise ValueError(f"max_cycles (max_steps): at most {MAX_STEPS}, got {cycles}")
    resolved = base.with_overrides(**scenario_kw) if scenario_kw else base
    settings = TaskSettings(**{k: v for k, v in overrides.items() if k in _SETTING_NAMES})
    return resolved, settings
