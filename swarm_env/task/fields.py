"""The observation and the global state, described once as tuples of fields.

The field tuples :data:`OWN_FIELDS`, :data:`NEIGHBOR_FIELDS` and :data:`OBSTACLE_FIELDS` (and
:data:`STATE_FIELDS` for the global state) fix the index layout
(:meth:`swarm_env.task.TaskSettings.layout`), the ``Box`` bounds
(:class:`swarm_env.task.ObservationBounds`) and the table of the documentation page
(:func:`observation_table`, in :class:`swarm_env.env.ParkingEnv`).
"""

from __future__ import annotations

from typing import NamedTuple


class Field(NamedTuple):
    """One entry of an observation (or of the global state).

    Attributes:
        name: short identifier.
        meaning: what the entry holds (Markdown, for the documentation table).
        source: where the task takes it from: a block of the observation table (``cos``,
            ``sin``, ``frame_x``, ``frame_y``, ``value``) or the constant ``present`` (1).
        bound: the kind of range, a key of :meth:`ObservationBounds.range`.
    """

    name: str
    meaning: str
    source: str
    bound: str


#: The robot's own entries, first in every observation; the goal is the gathered column 0.
OWN_FIELDS = (
    Field("cos", "``cos(theta)`` of the robot's heading", "cos", "unit"),
    Field("sin", "``sin(theta)``", "sin", "unit"),
    Field("goal_x", "goal ``x`` in the robot frame (m)", "frame_x", "offset"),
    Field("goal_y", "goal ``y`` in the robot frame (m)", "frame_y", "offset"),
    Field("goal_distance", "distance to the goal ``|p - goal|`` (m)", "value", "distance"),
)
#: One slot per observed neighbour, nearest (smallest clearance) first.
NEIGHBOR_FIELDS = (
    Field("x", "neighbour ``j``: ``x`` in the robot frame (m)", "frame_x", "offset"),
    Field("y", "neighbour ``j``: ``y`` in the robot frame (m)", "frame_y", "offset"),
    Field(
        "clearance",
        "neighbour ``j``: clearance ``|p_i - p_j| - 2 R`` (m), negative = collision",
        "value",
        "robot_clearance",
    ),
    Field("present", "neighbour ``j`` present (1) or padding (0)", "present", "flag"),
)
#: One slot per observed obstacle, nearest surface first.
OBSTACLE_FIELDS = (
    Field("x", "obstacle ``k``: centre ``x`` in the robot frame (m)", "frame_x", "offset"),
    Field("y", "obstacle ``k``: centre ``y`` in the robot frame (m)", "frame_y", "offset"),
    Field(
        "clearance",
        "obstacle ``k``: clearance ``|p - c| - R_obs - R`` (m), negative = collision",
        "value",
        "obstacle_clearance",
    ),
    Field("present", "obstacle ``k`` present (1) or padding (0)", "present", "flag"),
)
#: The global state, per robot (robot-major: robot ``i`` holds entries ``6i .. 6i + 5``).
STATE_FIELDS = (
    Field("cos", "``cos(theta_i)``", "cos", "unit"),
    Field("sin", "``sin(theta_i)``", "sin", "unit"),
    Field("x", "``x_i``, world frame (m)", "x", "x"),
    Field("y", "``y_i``, world frame (m)", "y", "y"),
    Field("goal_x", "goal ``x`` of robot ``i``, world frame (m)", "goal_x", "x"),
    Field("goal_y", "goal ``y`` of robot ``i``, world frame (m)", "goal_y", "y"),
)
#: Range of each bound kind as written in the documentation table.
RANGE_TEXT = {
    "unit": "[-1, 1]",
    "offset": "[-L, L]",
    "distance": "[0, L]",
    "robot_clearance": "[-2R, L]",
    "obstacle_clearance": "[-R_obs - R, L]",
    "flag": "{0, 1}",
    "x": "[x_lo, x_hi]",
    "y": "[y_lo, y_hi]",
}
#: Blocks of the observation table that :class:`swarm_env.task.Task` gathers into, by name.
BLOCKS = ("x", "y", "value", "frame_x", "frame_y", "cos", "sin")


def observation_table() -> str:
    """The Markdown table (index, meaning, range) of the observation, from the field tuples."""
    own, slot = len(OWN_FIELDS), len(NEIGHBOR_FIELDS)
    rows = ["| index | meaning | range |", "|---|---|---|"]
    rows += [f"| {i} | {f.meaning} | {RANGE_TEXT[f.bound]} |" for i, f in enumerate(OWN_FIELDS)]
    for i, f in enumerate(NEIGHBOR_FIELDS):
        where = " (``j = 0 .. n_neighbors - 1``)" if i == 0 else ""
        rows.append(f"| {own + i} + {slot}j | {f.meaning}{where} | {RANGE_TEXT[f.bound]} |")
    for i, f in enumerate(OBSTACLE_FIELDS):
        where = " (``k < n_obstacles_observed``)" if i == 0 else ""
        rows.append(f"| {own + i} + D + {len(OBSTACLE_FIELDS)}k | {f.meaning}{where} | {RANGE_TEXT[f.bound]} |")
    return "\n".join(rows)


def state_table() -> str:
    """The Markdown table of the global state's per-robot entries, from :data:`STATE_FIELDS`."""
    width = len(STATE_FIELDS)
    rows = ["| index | meaning | range |", "|---|---|---|"]
    rows += [f"| {width}i + {k} | {f.meaning} | {RANGE_TEXT[f.bound]} |" for k, f in enumerate(STATE_FIELDS)]
    return "\n".join(rows)
