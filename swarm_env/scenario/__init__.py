"""Scenarios: the data model, files and names, and the seeded generators (SPEC sections 4 and 9).

- :mod:`~swarm_env.scenario.model`: :class:`RobotModel`, :class:`Scenario` and the validator
  :func:`scenario_from_dict`.
- :mod:`~swarm_env.scenario.files`: :func:`load_scenario` (built-in name, TOML path or
  generator name) and the built-in scenarios (entry-point group ``swarm_env.scenarios``).
- :mod:`~swarm_env.scenario.names`: the grammar ``NAME:key=value,...`` of generator names,
  :func:`expand_scenarios`, and :class:`ScenarioGenerator` (entry-point group
  ``swarm_env.generators``).
- :mod:`~swarm_env.scenario.random_layout`: :func:`random_scenario` (``random:...``).
- :mod:`~swarm_env.scenario.thesis_like`: :func:`thesis_like_scenario` (``thesis_like:...``).
"""

from swarm_env.scenario.files import builtin_scenarios, load_scenario
from swarm_env.scenario.model import SAFE_MOTION, RobotModel, Scenario, scenario_from_dict
from swarm_env.scenario.names import NameField, ScenarioGenerator, expand_scenarios, generator_names
from swarm_env.scenario.random_layout import default_arena_size, random_scenario
from swarm_env.scenario.thesis_like import thesis_like_scenario

__all__ = [
    "SAFE_MOTION",
    "NameField",
    "RobotModel",
    "Scenario",
    "ScenarioGenerator",
    "builtin_scenarios",
    "default_arena_size",
    "expand_scenarios",
    "generator_names",
    "load_scenario",
    "random_scenario",
    "scenario_from_dict",
    "thesis_like_scenario",
]
