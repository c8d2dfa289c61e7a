"""The parking task: settings, observation layout, bounds, and the per-step computation.

- :mod:`~swarm_env.task.settings`: :class:`TaskSettings` and :func:`resolve` (the env's
  keyword arguments).
- :mod:`~swarm_env.task.fields`: the observation and global state as field tuples, and the
  tables of the documentation page.
- :mod:`~swarm_env.task.bounds`: :class:`ObservationBounds`, :func:`observation_space`,
  :func:`state_space`.
- :mod:`~swarm_env.task.step`: :class:`Task` (measurement, observation, state, reward and
  episode end of a batch) and its :class:`Measurements`.
"""

from swarm_env.task.bounds import ObservationBounds, observation_space, state_space, step_reach
from swarm_env.task.fields import (
    NEIGHBOR_FIELDS,
    OBSTACLE_FIELDS,
    OWN_FIELDS,
    RANGE_TEXT,
    STATE_FIELDS,
    Field,
    observation_table,
    state_table,
)
from swarm_env.task.settings import COLLISION_MODES, KNOWN_ARGUMENTS, SCENARIO_OVERRIDES, TaskSettings, resolve
from swarm_env.task.step import EPISODES_INNER, Measurements, Task

__all__ = [
    "COLLISION_MODES",
    "EPISODES_INNER",
    "KNOWN_ARGUMENTS",
    "NEIGHBOR_FIELDS",
    "OBSTACLE_FIELDS",
    "OWN_FIELDS",
    "RANGE_TEXT",
    "SCENARIO_OVERRIDES",
    "STATE_FIELDS",
    "Field",
    "Measurements",
    "ObservationBounds",
    "Task",
    "TaskSettings",
    "observation_space",
    "observation_table",
    "resolve",
    "state_space",
    "state_table",
    "step_reach",
]
