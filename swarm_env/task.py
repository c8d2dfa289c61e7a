"""The parking task: settings, observation, global state, reward and episode end.

This module owns what a robot observes, what it is rewarded for and when an episode ends,
for a batch of ``B`` episodes of ``N`` robots (``B = 1`` for the PettingZoo env). The
simulator (:class:`swarm_env.batched.BatchedParking`) moves the robots and calls
:class:`Task` once per step.

The observation is described once, by the field tuples :data:`OWN_FIELDS`,
:data:`NEIGHBOR_FIELDS` and :data:`OBSTACLE_FIELDS` (and the global state by
:data:`STATE_FIELDS`): the index layout, the ``Box`` bounds and the table of the
documentation page (:func:`observation_table`, in :class:`swarm_env.env.ParkingEnv`) are all
derived from them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces

from swarm_env.geometry import DiscClearances
from swarm_env.masks import ActionMasker
from swarm_env.scenario import Scenario, load_scenario
from swarm_env.validation import check_bool, check_choice, check_int, check_number

#: Keyword overrides forwarded to :meth:`Scenario.with_overrides`.
SCENARIO_OVERRIDES = ("max_steps", "dt", "goal_tolerance", "disturbance", "distribution", "magnitude", "heading")
COLLISION_MODES = ("terminate", "continue")
#: Batch size from which the clearances are computed with the episode axis innermost.
EPISODES_INNER = 16
#: Up to this many clearances per step, collisions are found by a count (fast for tiny
#: arrays); beyond, by the column-wise minimum of :func:`_min_last`.
SMALL_BATCH = 256
#: Added to obstacle clearances (m) to sort them after the robots in one pass; clearances
#: closer than its spacing (1e-10 m) may come in either order, a tie for any purpose.
OBSTACLE_KEY = 1.0e6
#: Gaussian noise enters the bounds at this many standard deviations (a 2-D draw beyond
#: it has probability exp(-72), about 5e-32): the normal law has no finite bound.
GAUSSIAN_SIGMAS = 12.0
_ZERO = np.array(0.0)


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
_BLOCKS = ("x", "y", "value", "frame_x", "frame_y", "cos", "sin")  # blocks of the observation table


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
    action_mask: bool = False

    def __post_init__(self) -> None:
        check_choice("collision", self.collision, COLLISION_MODES)
        check_bool("action_mask", self.action_mask)
        for name in ("n_neighbors", "n_obstacles_observed"):
            check_int(name, getattr(self, name), 0)
        for name in ("progress_weight", "park_bonus", "time_penalty", "collision_penalty"):
            check_number(name, getattr(self, name))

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
        scenario_kw["max_steps"] = overrides["max_cycles"]
    resolved = base.with_overrides(**scenario_kw) if scenario_kw else base
    settings = TaskSettings(**{k: v for k, v in overrides.items() if k in _SETTING_NAMES})
    return resolved, settings


# -- bounds ---------------------------------------------------------------------------------


def step_reach(scenario: Scenario) -> float:
    """Largest distance (m) a robot's centre can move in one step, disturbance included.

    A step of eq. (8) is a chord of the motion's arc, at most ``|v| T`` long. The bounded
    disturbances add at most their bound ``D`` (multiplicative: ``magnitude |v| T``;
    additive: ``magnitude T``); a gaussian one is taken at :data:`GAUSSIAN_SIGMAS` standard
    deviations, ``GAUSSIAN_SIGMAS / 3`` times its 3-sigma bound.
    """
    robot, disturbance = scenario.robot, scenario.disturbance
    nominal = np.abs(robot.v) * scenario.dt
    extra = disturbance.displacement_bound(robot.v, scenario.dt) if disturbance.active else np.zeros_like(nominal)
    if disturbance.distribution == "gaussian":
        extra = extra * (GAUSSIAN_SIGMAS / 3.0)
    return float(np.max(nominal + extra))


@dataclass(frozen=True)
class ObservationBounds:
    """The box every robot stays in during an episode, and the ranges derived from it.

    Robots start inside the scenario's arena (grown to hold every start, goal and obstacle
    centre) and move at most :func:`step_reach` per step, so within ``max_steps`` steps they
    stay in the arena grown by the margin ``max_steps * step_reach`` (plus 1 mm and 0.1 %
    for float32 rounding). Every position and offset an observation holds relates two
    points of that box, so ``L`` is its diagonal.

    Attributes:
        x_lo, x_hi, y_lo, y_hi: the grown box (m).
        robot_radius: ``R``.
        max_obstacle_radius: largest ``R_obs`` (0 without obstacles).
    """

    x_lo: float
    x_hi: float
    y_lo: float
    y_hi: float
    robot_radius: float
    max_obstacle_radius: float

    @classmethod
    def of(cls, scenario: Scenario) -> ObservationBounds:
        """The bounds of ``scenario`` over episodes of ``scenario.max_steps`` steps."""
        points = np.concatenate([scenario.starts[:, :2], scenario.goals, scenario.obstacle_centers.reshape(-1, 2)])
        arena = np.array(scenario.arena, dtype=np.float64)
        lo = np.minimum(points.min(axis=0), arena[[0, 2]])
        hi = np.maximum(points.max(axis=0), arena[[1, 3]])
        margin = scenario.max_steps * step_reach(scenario)
        grow = margin + 1e-3 + 1e-3 * float(np.max(hi - lo) + 2 * margin)
        radius = float(np.max(scenario.obstacle_radii)) if scenario.n_obstacles else 0.0
        return cls(lo[0] - grow, hi[0] + grow, lo[1] - grow, hi[1] + grow, scenario.robot.radius, radius)

    @property
    def diagonal(self) -> float:
        """``L``: the largest distance between two points of the box (m)."""
        return math.hypot(self.x_hi - self.x_lo, self.y_hi - self.y_lo)

    def range(self, kind: str) -> tuple[float, float]:
        """``(low, high)`` of a :class:`Field` bound kind."""
        big, r = self.diagonal, self.robot_radius
        ranges = {
            "unit": (-1.0, 1.0),
            "offset": (-big, big),
            "distance": (0.0, big),
            "robot_clearance": (-2.0 * r, big),
            "obstacle_clearance": (-self.max_obstacle_radius - r, big),
            "flag": (0.0, 1.0),
            "x": (self.x_lo, self.x_hi),
            "y": (self.y_lo, self.y_hi),
        }
        return ranges[kind]

    def box(self, kinds: list[str], shape: tuple[int, ...]) -> spaces.Box:
        """A float32 ``Box`` of ``shape`` whose last axis holds entries of the given kinds."""
        low, high = np.array([self.range(k) for k in kinds], dtype=np.float32).T
        return spaces.Box(np.broadcast_to(low, shape), np.broadcast_to(high, shape), shape, np.float32)


def observation_space(scenario: Scenario, settings: TaskSettings, shape: tuple[int, ...] = ()) -> spaces.Box:
    """The observation ``Box`` of ``shape + (obs_dim,)``, finite bounds from :class:`ObservationBounds`."""
    kinds = [f.bound for f, _ in settings.layout()]
    return ObservationBounds.of(scenario).box(kinds, shape + (settings.obs_dim,))


def state_space(scenario: Scenario) -> spaces.Box:
    """The global state ``Box`` ``(6 N,)`` (layout :data:`STATE_FIELDS`, robot-major)."""
    kinds = [f.bound for f in STATE_FIELDS] * scenario.n_robots
    return ObservationBounds.of(scenario).box(kinds, (len(kinds),))


def observation_table(settings: TaskSettings | None = None) -> str:
    """The Markdown table (index, meaning, range) of the observation, from the field tuples."""
    settings = settings or TaskSettings()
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


# -- measurements ---------------------------------------------------------------------------


class Measurements(NamedTuple):
    """What the task needs to know about a batch of poses (computed once per step).

    Attributes:
        goal_rows: ``(2, B, N)`` goal minus position, world frame, x and y rows.
        distance: ``(B, N)`` distance to the goal.
        clearance: ``(B, N, N + K)`` robot-robot (``+inf`` on the diagonal), then
            robot-obstacle clearances.
        parked: ``(B, N)`` within the goal tolerance.
        collided: ``(B, N)`` in collision with a robot or an obstacle (clearance < 0).
    """

    goal_rows: np.ndarray
    distance: np.ndarray
    clearance: np.ndarray
    parked: np.ndarray
    collided: np.ndarray

    # Views made on demand: the step itself never needs them, and each costs a few tenths
    # of a microsecond.
    @property
    def to_goal(self) -> np.ndarray:
        """``(B, N, 2)`` goal minus position, world frame."""
        return self.goal_rows.transpose(1, 2, 0)

    @property
    def robot_clearance(self) -> np.ndarray:
        """``(B, N, N)`` pairwise clearances, ``+inf`` on the diagonal."""
        return self.clearance[..., : self.clearance.shape[-2]]

    @property
    def obstacle_clearance(self) -> np.ndarray:
        """``(B, N, K)`` robot-obstacle clearances."""
        return self.clearance[..., self.clearance.shape[-2] :]


def _min_last(values: np.ndarray) -> np.ndarray:
    """Minimum over a short last axis.

    numpy reduces a last axis of a few entries row by row; chaining ``np.minimum`` over the
    columns is an order of magnitude faster for ``B = 1024`` episodes of a few robots (and
    the same value: the minimum is exact).
    """
    width = values.shape[-1]
    if width > 16 or values.size < 1024:
        return values.min(axis=-1)
    result = values[..., 0]
    for j in range(1, width):
        result = np.minimum(result, values[..., j])
    return result


def _any_last(flags: np.ndarray) -> np.ndarray:
    """``flags.any(axis=-1)``; a count settles the usual none case (an axis reduction costs more)."""
    return flags.any(axis=-1) if np.count_nonzero(flags) else np.zeros(flags.shape[:-1], dtype=bool)


# -- the task ------------------------------------------------------------------------------


class Task:
    """Measurement, observation, reward and episode end of the parking task for a fixed batch size.

    Built once per simulator: the tables that turn one step into a fixed, small number of
    array operations are precomputed here (the single-env step is dominated by numpy's
    per-call overhead, about half a microsecond, not by arithmetic; so fewer, larger calls):

    - robots and obstacles form one entity table, so both kinds of clearance come from one
      :class:`~swarm_env.geometry.DiscClearances` call;
    - the goal and the observed entities are gathered by one ``take`` (the goal as column 0),
      so they are rotated into the robot frame together, by four operations;
    - the observation is assembled by one ``take`` from a flat float32 table, whose padding
      (a zero) and presence flags (a one) are constant entries; which table entry feeds which
      observation index follows from the field tuples (:meth:`TaskSettings.layout`);
    - operands are precomputed at their full shape or as 0-d arrays, results go to
      contiguous buffers, and views of the buffers are made once, so that each call takes
      numpy's fast path (a broadcast, strided or keyword output costs up to three times more).

    Buffers reused across calls hold only intermediate values; every array returned is new.

    Args:
        scenario: the task.
        settings: observation and reward settings.
        num_envs: batch size ``B``.
    """

    def __init__(self, scenario: Scenario, settings: TaskSettings, num_envs: int) -> None:
        self.scenario = scenario
        self.settings = settings
        n, k = scenario.n_robots, scenario.n_obstacles
        self._shape = (num_envs, n)
        self._n = n
        self._small = num_envs * n * (n + k) <= SMALL_BATCH
        # Float64 operands as 0-d arrays: numpy converts a Python float at every call.
        self._tolerance = np.array(scenario.goal_tolerance)
        self.neighbors = min(settings.n_neighbors, n - 1)
        self.obstacles = min(settings.n_obstacles_observed, k)
        self._seen = self.neighbors + self.obstacles
        self._terminate_on_collision = settings.collision == "terminate"
        self.masker = ActionMasker(scenario) if settings.action_mask else None
        self._build_measurement(num_envs)
        self._build_gather(num_envs)
        self._build_observation_index(num_envs)
        self._build_reward()
        goals = np.broadcast_to(scenario.goals, (num_envs, n, 2))
        self._state = np.zeros((num_envs, n, len(STATE_FIELDS)), dtype=np.float32)
        self._state[..., 4:] = goals

    def _build_measurement(self, num_envs: int) -> None:
        """Position buffers, entity table and clearance constants of :meth:`measure`."""
        scenario, n, k = self.scenario, self._n, self.scenario.n_obstacles
        robot = scenario.robot
        entities = n + k
        # Robot positions as x and y rows, contiguous: operands of equal shapes and layouts
        # take numpy's fast path (a strided or broadcast operand costs about twice as much).
        self._positions = np.empty((2, num_envs, n))
        # Entity centres (x and y rows): robots (copied at every call), then obstacles. From
        # EPISODES_INNER episodes on, the episode axis is innermost in memory: the pairwise
        # broadcasting over (B, N, N + K) then runs long loops (same values).
        if num_envs >= EPISODES_INNER:
            self._entities = np.empty((2, entities, num_envs)).transpose(0, 2, 1)
        else:
            self._entities = np.empty((2, num_envs, entities))
        self._entities[:, :, n:] = scenario.obstacle_centers.T[:, None, :]
        self._entity_robots = self._entities[:, :, :n]  # views of persistent buffers, made once
        points = self._positions if num_envs < EPISODES_INNER else self._entity_robots
        # Clearance = centre distance - reach - margin: 2 R_rob - 0 between robots (-inf on
        # the diagonal gives +inf for a robot and itself), R_obs - R_rob to an obstacle; the
        # same two subtractions, in the same order, as robot_ and obstacle_clearances.
        # Constants are stored at the full (B, N, N + K) shape: equal shapes take numpy's fast
        # path, where broadcasting a tiny array costs about a microsecond more per call.
        reach = np.concatenate([np.full((n, n), 2.0 * robot.radius), np.tile(scenario.obstacle_radii, (n, 1))], 1)
        np.fill_diagonal(reach, -np.inf)
        full = (num_envs, n, entities)
        margin = np.broadcast_to(np.concatenate([np.zeros(n), np.full(k, robot.radius)]), full).copy()
        self._clearances = DiscClearances(points, self._entities, np.broadcast_to(reach, full).copy(), margin)
        self._goals_t = np.broadcast_to(scenario.goals.T[:, None, :], (2, num_envs, n)).copy()
        self._group_key = np.broadcast_to(np.concatenate([np.zeros(n), np.full(k, OBSTACLE_KEY)]), full).copy()

    def _build_gather(self, num_envs: int) -> None:
        """Gather table, its index and the sort keys of :meth:`observe`."""
        n, entities = self._n, self._n + self.scenario.n_obstacles
        # Gather table, three rows: x and y (world-frame offsets, float32) and the value
        # (distance to the goal, clearances); per row, first the (B, N, N + K) entity block,
        # then the (B, N) goal block, each contiguous, so that they are written by fast calls.
        pairs = num_envs * n * entities
        self._gather_flat = np.zeros((3, pairs + num_envs * n), dtype=np.float32)
        entity_block = self._gather_flat[:, :pairs].reshape(3, num_envs, n, entities)
        self._goal_block = self._gather_flat[:, pairs:].reshape(3, num_envs, n)
        self._goal_offsets, self._goal_value = self._goal_block[:2], self._goal_block[2]
        self._entity_offsets, self._entity_values = entity_block[:2], entity_block[2]
        entities32 = np.empty((2, num_envs, entities), dtype=np.float32)
        entities32[:, :, n:] = self.scenario.obstacle_centers.T[:, None, :]
        self._robots32 = entities32[:, :, :n]
        self._entity_columns32, self._robot_rows32 = entities32[:, :, None, :], entities32[:, :, :n, None]
        # Entities are ordered by a stable argsort of their clearance, the obstacles keyed past
        # every robot: the other robots first, then the obstacles (the robot itself, +inf, last).
        # Column 0 of what is gathered is the goal, then the picked places of that order.
        picked = np.concatenate([np.arange(self.neighbors), n - 1 + np.arange(self.obstacles)]).astype(np.int64)
        self._picked = picked
        width = 1 + len(picked)
        full = (num_envs, n, entities)
        self._pair_rows = np.broadcast_to((np.arange(num_envs * n) * entities).reshape(num_envs, n, 1), full).copy()
        self._pair_index = np.empty(full, dtype=np.int64)
        self._gather_index = np.empty((num_envs, n, width), dtype=np.int64)
        self._gather_index[..., 0] = pairs + np.arange(num_envs * n).reshape(num_envs, n)
        self._entity_index = self._gather_index[..., 1:]
        prefix = np.array_equal(picked, np.arange(len(picked)))
        self._picked_pairs = self._pair_index[..., : len(picked)] if prefix else None
        # The heading of robot (b, i), repeated for each of its gathered columns: the rotation
        # then multiplies arrays of equal shapes (cos and sin of the copies are the same values).
        self._heading_index = np.repeat(np.arange(num_envs * n), width).reshape(num_envs, n, width)

    def _build_observation_index(self, num_envs: int) -> None:
        """The flat float32 table and, from the field layout, the index of each observation entry."""
        n, width = self._n, 1 + len(self._picked)  # the goal, then the picked entities
        # One flat float32 table that the observation is taken from in one call: one block of
        # (B, N, 1 + seen) per name of _BLOCKS, then a zero (padding) and a one (presence flags).
        block = num_envs * n * width
        self._table = np.zeros(len(_BLOCKS) * block + 2, dtype=np.float32)
        self._table[-1] = 1.0
        zero, one = len(_BLOCKS) * block, len(_BLOCKS) * block + 1
        blocks = self._table[:zero].reshape(len(_BLOCKS), num_envs, n, width)
        self._picked_block = blocks[:3]
        self._frame_x, self._frame_y = blocks[_BLOCKS.index("frame_x")], blocks[_BLOCKS.index("frame_y")]
        self._cos, self._sin = blocks[_BLOCKS.index("cos")], blocks[_BLOCKS.index("sin")]
        # The rotation multiplies (cos, sin) by (dx, dy), then by (dy, dx) (a reversed view):
        # two calls for the four products, each block a contiguous operand.
        self._trig = blocks[_BLOCKS.index("cos") : _BLOCKS.index("sin") + 1]
        self._offsets, self._swapped = blocks[:2], blocks[1::-1]
        self._products = np.empty_like(self._trig)
        self._cos_terms, self._sin_terms = self._products[0], self._products[1]
        where = np.arange(zero).reshape(len(_BLOCKS), num_envs, n, width)  # table index of each block entry
        neighbors = self.settings.n_neighbors
        index = np.full((num_envs, n, self.settings.obs_dim), zero, dtype=np.int64)
        for i, (field, slot) in enumerate(self.settings.layout()):
            if slot is None:
                column = 0
            elif slot < neighbors:
                column = 1 + slot if slot < self.neighbors else None
            else:
                column = 1 + self.neighbors + slot - neighbors if slot - neighbors < self.obstacles else None
            if column is not None:  # else padding: the zero
                index[..., i] = one if field.source == "present" else where[_BLOCKS.index(field.source), ..., column]
        self._observation_index = index

    def _build_reward(self) -> None:
        """Progress gain and the event table of :meth:`reward`."""
        w, robot = self.settings, self.scenario.robot
        self._progress_gain = np.array(
            w.progress_weight / (robot.max_speed * self.scenario.dt if robot.max_speed > 0 else 1.0)
        )
        # Event part of the reward, indexed by 4 collided + 2 parked + parked_before.
        events = np.array([-w.time_penalty, -w.time_penalty - w.park_bonus, w.park_bonus, 0.0])
        self._event_reward = np.concatenate([events, events - w.collision_penalty])

    def measure(self, poses: np.ndarray) -> Measurements:
        """Distances, clearances (SPEC section 3), parked and collided flags of ``poses`` ``(B, N, 3)``."""
        positions = self._positions
        positions[...] = poses[..., :2].transpose(2, 0, 1)
        self._entity_robots[...] = positions
        to_goal = self._goals_t - positions  # (2, B, N): x and y rows
        distance = np.hypot(to_goal[0], to_goal[1])
        clearance = self._clearances()
        if self._small:
            collided = _any_last(clearance < _ZERO)
        else:
            collided = _min_last(clearance) < _ZERO
        return Measurements(to_goal, distance, clearance, distance <= self._tolerance, collided)

    def observe(self, poses: np.ndarray, m: Measurements) -> np.ndarray:
        """Per-robot observation ``(B, N, obs_dim)`` float32 (layout in :class:`swarm_env.env.ParkingEnv`).

        Own heading ``(cos, sin)``, the goal in the robot frame and its distance, then the
        nearest robots and the nearest obstacles (by clearance), each as ``(x, y)`` in the
        robot frame, clearance and a presence flag, zero-padded to a fixed number of slots.
        """
        # The observation is float32, so it is computed in float32 throughout: several times
        # faster trigonometry and half the memory traffic at B = 1024.
        theta = poses[..., 2].astype(np.float32).take(self._heading_index)  # (B, N, 1 + seen)
        cos, sin = self._cos, self._sin
        np.cos(theta, cos)
        np.sin(theta, sin)
        self._goal_offsets[...] = m.goal_rows
        self._goal_value[...] = m.distance
        picked = self._picked_block
        if self._seen:
            self._robots32[...] = poses[..., :2].transpose(2, 0, 1)
            np.subtract(self._entity_columns32, self._robot_rows32, self._entity_offsets)
            self._entity_values[...] = m.clearance
            order = np.add(m.clearance, self._group_key).argsort(axis=-1, kind="stable")
            pairs = np.add(self._pair_rows, order, self._pair_index)  # gather table columns
            if self._picked_pairs is not None:
                self._entity_index[...] = self._picked_pairs
            else:
                pairs.take(self._picked, axis=-1, out=self._entity_index)
            # ndarray.take gathers an order of magnitude faster than fancy indexing here;
            # "clip" (the indices are valid) writes straight into the table, unbuffered.
            self._gather_flat.take(self._gather_index, axis=1, out=picked, mode="clip")
        else:
            picked[...] = self._goal_block[..., None]
        products, cos_terms, sin_terms = self._products, self._cos_terms, self._sin_terms
        np.multiply(self._trig, self._offsets, products)  # cos dx, sin dy
        np.add(cos_terms, sin_terms, self._frame_x)
        np.multiply(self._trig, self._swapped, products)  # cos dy, sin dx
        np.subtract(cos_terms, sin_terms, self._frame_y)
        return self._table.take(self._observation_index)

    def state(self, poses: np.ndarray) -> np.ndarray:
        """Global state ``(B, 6 N)`` float32: per robot ``cos, sin, x, y, goal x, goal y`` (:data:`STATE_FIELDS`)."""
        state = self._state
        np.cos(poses[..., 2], out=state[..., 0], casting="same_kind")
        np.sin(poses[..., 2], out=state[..., 1], casting="same_kind")
        state[..., 2:4] = poses[..., :2]
        return state.reshape(self._shape[0], -1).copy()

    def reward(self, previous: Measurements, current: Measurements) -> np.ndarray:
        """Per-robot reward ``(B, N)`` of one step (documented in :class:`swarm_env.env.ParkingEnv`).

        ``progress_weight * (d_prev - d) / (a_1 T) + park_bonus * (parked - parked_prev)
        - time_penalty * (not parked) - collision_penalty * collided``. The first two terms are
        differences of a potential, so a robot gains nothing by going back and forth. The
        last three depend only on three flags and are looked up in a table of 8 values.
        """
        # Flags viewed as uint8 and added to themselves: additions of equal types and shapes
        # are numpy's fast path (no casts to int64, no scalar operands).
        collided, parked = current.collided.view(np.uint8), current.parked.view(np.uint8)
        events = collided + collided + parked
        events += events
        events += previous.parked.view(np.uint8)
        return self._progress_gain * (previous.distance - current.distance) + self._event_reward.take(events)

    def episode_end(
        self, m: Measurements, episode_steps: np.ndarray, max_steps: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, bool]:
        """``(terminated, truncated, ended)`` after a step that reached ``m``: ``(B,)`` bool each, and any of them.

        Terminated when every robot of the episode is parked, or (``collision="terminate"``)
        when any is in collision; truncated when ``episode_steps >= max_steps`` and not
        terminated. ``max_steps`` is a 0-d int array (a Python int is converted at every call).
        """
        # Counts (a fast path of numpy; an axis reduction costs more) settle the usual cases:
        # nobody or everybody parked, no collision, no truncation.
        parked, ended = m.parked, None
        count = np.count_nonzero(parked)
        if count == 0:
            terminated, ended = np.zeros(self._shape[0], dtype=bool), False
        elif count == parked.size:
            terminated, ended = np.ones(self._shape[0], dtype=bool), True
        else:
            terminated = parked.all(axis=-1)
        if self._terminate_on_collision and np.count_nonzero(m.collided):
            terminated |= m.collided.any(axis=-1)
            ended = True
        truncated = episode_steps >= max_steps
        if np.count_nonzero(truncated):
            truncated &= ~terminated
            ended = True
        elif ended is None:
            ended = bool(np.count_nonzero(terminated))
        return terminated, truncated, ended
