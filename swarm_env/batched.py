"""The parking task over a batch of episodes: settings, observation, reward and the simulator.

This module owns the task (what a robot observes, what it is rewarded for, when an episode
ends) and :class:`BatchedParking`, which steps ``B`` independent episodes of ``N`` robots as
one numpy computation with :func:`swarm_env.dynamics.disturbed_step` and the clearances of
:mod:`swarm_env.geometry`. The PettingZoo :class:`swarm_env.env.ParkingEnv` is the same
simulator with ``B = 1`` and no auto-reset, so both give bit-identical trajectories for the
same seeds.

Randomness: episode ``b`` owns ``np.random.default_rng(seed_b)`` and draws its unit noise in
blocks of :data:`NOISE_BLOCK` steps, ``draw_noise(rng, (NOISE_BLOCK, N), distribution)``,
refilled when used up and discarded at every reset (so an episode's noise does not depend on
where the previous one ended within a block). One generator call per episode every
``NOISE_BLOCK`` steps keeps the per-generator cost small at ``B = 1024``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces

from swarm_env.dynamics import disturbed_step, draw_noise, wrap_angle
from swarm_env.dynamics import step as nominal_step
from swarm_env.geometry import disc_clearances
from swarm_env.scenario import Scenario, load_scenario
from swarm_env.validation import check_choice, check_int, check_number

#: Steps of unit noise drawn per generator call; part of the random stream's definition.
NOISE_BLOCK = 64

#: Keyword overrides forwarded to :meth:`Scenario.with_overrides`.
SCENARIO_OVERRIDES = ("max_steps", "dt", "goal_tolerance", "disturbance", "distribution", "magnitude", "heading")
COLLISION_MODES = ("terminate", "continue")

#: Entries of the per-robot observation before the neighbour and obstacle slots.
OWN_FEATURES = 5
#: Entries of one neighbour or obstacle slot: x, y in the robot frame, clearance, presence.
SLOT_FEATURES = 4
#: Batch size from which the clearances are computed with the episode axis innermost.
EPISODES_INNER = 16
#: Up to this many clearances per step, collisions are found by a count (fast for tiny
#: arrays); beyond, by the column-wise minimum of :func:`_min_last`.
SMALL_BATCH = 256
#: Added to obstacle clearances (m) to sort them after the robots in one pass; clearances
#: closer than its spacing (1e-10 m) may come in either order, a tie for any purpose.
OBSTACLE_KEY = 1.0e6
_ZERO = np.array(0.0)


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
    """

    collision: str = "terminate"
    n_neighbors: int = 3
    n_obstacles_observed: int = 3
    progress_weight: float = 1.0
    park_bonus: float = 10.0
    time_penalty: float = 0.01
    collision_penalty: float = 20.0

    def __post_init__(self) -> None:
        check_choice("collision", self.collision, COLLISION_MODES)
        for name in ("n_neighbors", "n_obstacles_observed"):
            check_int(name, getattr(self, name), 0)
        for name in ("progress_weight", "park_bonus", "time_penalty", "collision_penalty"):
            check_number(name, getattr(self, name))

    @property
    def obs_dim(self) -> int:
        """Length of the per-robot observation vector."""
        return OWN_FEATURES + SLOT_FEATURES * (self.n_neighbors + self.n_obstacles_observed)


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


def _all_last(flags: np.ndarray) -> np.ndarray:
    """``flags.all(axis=-1)``; a count (a fast path of numpy) settles the usual all-or-none case."""
    count = np.count_nonzero(flags)
    if count == flags.size:
        return np.ones(flags.shape[:-1], dtype=bool)
    return np.zeros(flags.shape[:-1], dtype=bool) if count == 0 else flags.all(axis=-1)


def _any_last(flags: np.ndarray) -> np.ndarray:
    """``flags.any(axis=-1)``; a count settles the usual none case (an axis reduction costs more)."""
    return flags.any(axis=-1) if np.count_nonzero(flags) else np.zeros(flags.shape[:-1], dtype=bool)


class Task:
    """Measurement, observation and reward of the parking task for a fixed batch size.

    Built once per simulator: the tables that turn one step into a fixed, small number of
    array operations are precomputed here (the single-env step is dominated by numpy's
    per-call overhead, about half a microsecond, not by arithmetic; so fewer, larger calls):

    - robots and obstacles form one entity table, so both kinds of clearance come from one
      :func:`~swarm_env.geometry.disc_clearances` call;
    - the goal joins the entities as column 0 of the gather table, so the goal and the
      observed entities are rotated into the robot frame by the same six operations;
    - the observation is assembled by one ``take`` from a flat float32 table, whose padding
      (a zero) and presence flags (a one) are constant entries;
    - operands are precomputed at their full shape or as 0-d arrays, and views of the
      buffers are made once, so that each call takes numpy's fast path.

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
        self._goals = scenario.goals
        robot = scenario.robot
        self.neighbors = min(settings.n_neighbors, n - 1)
        self.obstacles = min(settings.n_obstacles_observed, k)
        self._seen = self.neighbors + self.obstacles
        entities = n + k
        # Entity centres (x and y rows): robots (rewritten at every call), then obstacles.
        # From EPISODES_INNER episodes on, the episode axis is innermost in memory: the
        # pairwise broadcasting over (B, N, N + K) then runs long loops (same values).
        if num_envs >= EPISODES_INNER:
            self._entities = np.empty((2, entities, num_envs)).transpose(0, 2, 1)
        else:
            self._entities = np.empty((2, num_envs, entities))
        self._entities[:, :, n:] = scenario.obstacle_centers.T[:, None, :]
        self._robots = self._entities[:, :, :n]  # views of persistent buffers, made once
        # Clearance = centre distance - reach - margin: 2 R_rob - 0 between robots (-inf on
        # the diagonal gives +inf for a robot and itself), R_obs - R_rob to an obstacle; the
        # same two subtractions, in the same order, as robot_ and obstacle_clearances.
        # Constants are stored at the full (B, N, N + K) shape: equal shapes take numpy's fast
        # path, where broadcasting a tiny array costs about a microsecond more per call.
        reach = np.concatenate([np.full((n, n), 2.0 * robot.radius), np.tile(scenario.obstacle_radii, (n, 1))], 1)
        np.fill_diagonal(reach, -np.inf)
        full = (num_envs, n, entities)
        self._reach = np.broadcast_to(reach, full).copy()
        self._margin = np.broadcast_to(np.concatenate([np.zeros(n), np.full(k, robot.radius)]), full).copy()
        self._goals_t = np.broadcast_to(scenario.goals.T[:, None, :], (2, num_envs, n)).copy()
        # Gather table, per robot: column 0 the goal, columns 1.. the entities; rows x and y
        # (world-frame offsets, float32) and the value (distance to the goal, clearances).
        # Entities are ordered by a stable argsort of their clearance, the obstacles keyed
        # past every robot and the goal (-inf) before everything: the first columns of the
        # order are the goal, the other robots, then the obstacles (the robot itself, +inf, last).
        self._gather = np.zeros((3, num_envs, n, 1 + entities), dtype=np.float32)
        self._gather_flat = self._gather.reshape(3, -1)
        self._goal_offsets, self._goal_value = self._gather[:2, :, :, 0], self._gather[2, :, :, 0]
        self._entity_offsets, self._entity_values = self._gather[:2, :, :, 1:], self._gather[2, :, :, 1:]
        entities32 = np.empty((2, num_envs, entities), dtype=np.float32)
        entities32[:, :, n:] = scenario.obstacle_centers.T[:, None, :]
        self._robots32 = entities32[:, :, :n]
        self._entity_columns32, self._robot_rows32 = entities32[:, :, None, :], entities32[:, :, :n, None]
        key = np.empty((num_envs, n, 1 + entities))
        key[..., 0] = -np.inf
        self._key, self._entity_key = key, key[..., 1:]
        self._group_key = np.broadcast_to(np.concatenate([np.zeros(n), np.full(k, OBSTACLE_KEY)]), full).copy()
        picked = np.concatenate([[0], 1 + np.arange(self.neighbors), n + np.arange(self.obstacles)])
        self._picked = picked
        self._picked_prefix = len(picked) if np.array_equal(picked, np.arange(len(picked))) else 0
        self._rows = (np.arange(num_envs * n) * (1 + entities)).reshape(num_envs, n, 1)
        # The heading of robot (b, i), repeated for each of its picked columns: the rotation
        # then multiplies arrays of equal shapes (cos and sin of the copies are the same values).
        width = len(picked)
        self._heading_index = np.repeat(np.arange(num_envs * n), width).reshape(num_envs, n, width)
        # One flat float32 table that the observation is taken from in one call: blocks of
        # (B, N, 1 + seen) for the picked x, y and value, the x and y in the robot frame, cos
        # and sin, then a zero (padding) and a one (presence flags).
        block = num_envs * n * width
        self._table = np.zeros(7 * block + 2, dtype=np.float32)
        self._table[-1] = 1.0
        blocks = self._table[: 7 * block].reshape(7, num_envs, n, width)
        self._picked_block, self._picked_x, self._picked_y = blocks[:3], blocks[0], blocks[1]
        self._frame_x, self._frame_y, self._cos, self._sin = blocks[3], blocks[4], blocks[5], blocks[6]
        where = np.arange(7 * block).reshape(7, num_envs, n, width)  # table index of each block entry
        index = np.full((num_envs, n, settings.obs_dim), 7 * block, dtype=np.int64)  # the zero
        index[..., 0], index[..., 1] = where[5, ..., 0], where[6, ..., 0]  # cos, sin
        index[..., 2], index[..., 3], index[..., 4] = where[3, ..., 0], where[4, ..., 0], where[2, ..., 0]
        slots = np.concatenate([np.arange(self.neighbors), settings.n_neighbors + np.arange(self.obstacles)])
        for j, slot in enumerate(slots, start=1):
            first = OWN_FEATURES + SLOT_FEATURES * slot
            index[..., first], index[..., first + 1] = where[3, ..., j], where[4, ..., j]
            index[..., first + 2], index[..., first + 3] = where[2, ..., j], 7 * block + 1
        self._observation_index = index
        # Event part of the reward, indexed by 4 collided + 2 parked + parked_before.
        w = settings
        self._progress_gain = np.array(
            w.progress_weight / (robot.max_speed * scenario.dt if robot.max_speed > 0 else 1.0)
        )
        events = np.array([-w.time_penalty, -w.time_penalty - w.park_bonus, w.park_bonus, 0.0])
        self._event_reward = np.concatenate([events, events - w.collision_penalty])

    def measure(self, poses: np.ndarray) -> Measurements:
        """Distances, clearances (SPEC section 3), parked and collided flags of ``poses`` ``(B, N, 3)``."""
        robots = self._robots
        robots[...] = poses[..., :2].transpose(2, 0, 1)
        to_goal = self._goals_t - robots  # (2, B, N): x and y rows
        distance = np.hypot(to_goal[0], to_goal[1])
        clearance = disc_clearances(robots, self._entities, self._reach, self._margin)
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
        np.cos(theta, out=cos)
        np.sin(theta, out=sin)
        self._goal_offsets[...] = m.goal_rows
        self._goal_value[...] = m.distance
        picked = self._picked_block
        if self._seen:
            self._robots32[...] = poses[..., :2].transpose(2, 0, 1)
            np.subtract(self._entity_columns32, self._robot_rows32, out=self._entity_offsets)
            self._entity_values[...] = m.clearance
            np.add(m.clearance, self._group_key, out=self._entity_key)
            order = self._key.argsort(axis=-1, kind="stable")
            order = order[..., : self._picked_prefix] if self._picked_prefix else order.take(self._picked, axis=-1)
            # ndarray.take gathers an order of magnitude faster than fancy indexing here;
            # "clip" (the indices are valid) writes straight into the table, unbuffered.
            self._gather_flat.take(self._rows + order, axis=1, out=picked, mode="clip")
        else:
            picked[...] = self._gather[..., :1]
        dx, dy = self._picked_x, self._picked_y
        np.add(cos * dx, sin * dy, out=self._frame_x)
        np.subtract(cos * dy, sin * dx, out=self._frame_y)
        return self._table.take(self._observation_index)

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


def _seed_list(seed: int | list[int] | tuple[int, ...] | np.ndarray | None, n_envs: int) -> list[int | None]:
    """Per-episode seeds: ``s`` -> ``s, s + 1, ...``; a sequence as given; ``None`` -> fresh entropy."""
    if seed is None:
        return [None] * n_envs
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        if seed < 0:
            raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
        return [int(seed) + b for b in range(n_envs)]
    seeds = list(seed)
    if len(seeds) != n_envs or not all(
        isinstance(s, (int, np.integer)) and not isinstance(s, bool) and s >= 0 for s in seeds
    ):
        raise ValueError(f"seed: expected None, an integer or {n_envs} non-negative integers, got {seed!r}")
    return [int(s) for s in seeds]


class BatchedParking:
    """``B`` independent parking episodes stepped as one numpy computation.

    A Gymnasium-style vector interface: ``reset(seed=...) -> (obs, infos)`` and
    ``step(actions) -> (obs, rewards, terminated, truncated, infos)`` with ``actions`` an
    integer array ``(B, N)`` of motion indices, ``obs`` ``(B, N, obs_dim)`` float32,
    ``rewards`` ``(B, N)`` float64, ``terminated`` and ``truncated`` ``(B,)`` bool. The task
    (observation, reward, episode end) is that of :class:`swarm_env.env.ParkingEnv`.

    Auto-reset (``autoreset=True``, Gymnasium's same-step mode): an episode that ends is reset
    within the same call; ``obs`` then holds the first observation of the new episode, while
    ``infos["final_obs"]`` (masked by ``infos["_final_obs"]``) holds the last one of the
    ended episode. The other entries of ``infos`` (``pose``, ``distance``, ``parked``,
    ``collided``) describe the step just taken, before any reset, like the rewards.
    A new episode continues its episode generator (no reseeding), as
    ``ParallelEnv.reset()`` without a seed does.

    Attributes:
        scenario: the task after overrides.
        settings: observation, reward and episode-end settings.
        num_envs: ``B``.
        n_robots: ``N``.
        poses: ``(B, N, 3)`` current poses, headings wrapped to ``[-pi, pi)``.
        episode_steps: ``(B,)`` steps taken in the current episode of each slot.
        generators: one ``np.random.Generator`` per episode slot.
    """

    metadata: dict[str, Any] = {"autoreset_mode": "same-step"}

    def __init__(
        self, scenario: str | Scenario = "thesis", num_envs: int = 1, *, autoreset: bool = True, **overrides: Any
    ) -> None:
        """Build the simulator.

        Args:
            scenario: a built-in name, a path, a ``random:...`` name or a :class:`Scenario`.
            num_envs: number of episodes ``B`` stepped together.
            autoreset: reset ended episodes within :meth:`step` (``False``: they stay ended
                until :meth:`reset`, and stepping one raises).
            **overrides: as for :func:`swarm_env.parking_v0.parallel_env` (``max_steps`` or
                ``max_cycles``, disturbance fields, ``dt``, ``goal_tolerance``, the fields of
                :class:`TaskSettings`).

        Raises:
            ValueError: a bad ``num_envs`` or argument, naming it.
        """
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs: expected an integer >= 1, got {num_envs!r}")
        self.scenario, self.settings = resolve(scenario, "BatchedParking", overrides)
        self.num_envs = int(num_envs)
        self.n_robots = self.scenario.n_robots
        self.autoreset = bool(autoreset)
        robot = self.scenario.robot
        self._v, self._omega = robot.v, robot.omega
        self._n_motions = robot.n_motions
        self._max_steps = self.scenario.max_steps
        self._disturbance = self.scenario.disturbance
        self._noisy = self._disturbance.active
        self.task = Task(self.scenario, self.settings, self.num_envs)
        self._terminate_on_collision = self.settings.collision == "terminate"

        dim = self.settings.obs_dim
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (self.n_robots, dim), np.float32)
        self.single_action_space = spaces.MultiDiscrete(np.full(self.n_robots, self._n_motions))
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.num_envs, self.n_robots, dim), np.float32)
        self.action_space = spaces.MultiDiscrete(np.full((self.num_envs, self.n_robots), self._n_motions))

        # Poses stored as (3, B, N), indexed (B, N, 3): with x, y and theta each contiguous,
        # numpy's loops run over the robots instead of over a last axis of 2 or 3, which makes
        # the clearances of swarm_env.geometry and the observation several times faster at
        # B = 1024 (same values).
        self._stored = np.empty((3, self.num_envs, self.n_robots))
        self.poses = self._stored.transpose(1, 2, 0)
        self.poses[...] = self.scenario.starts
        self.episode_steps = np.zeros(self.num_envs, dtype=np.int64)
        self._one_step = np.ones(self.num_envs, dtype=np.int64)
        self.generators = [np.random.default_rng() for _ in range(self.num_envs)]
        self._noise = np.zeros((self.num_envs, NOISE_BLOCK, self.n_robots, 3)) if self._noisy else None
        self._noise_next = np.full(self.num_envs, NOISE_BLOCK, dtype=np.int64)
        self._ended = np.ones(self.num_envs, dtype=bool)
        self._measured = self.task.measure(self.poses)

    @property
    def max_steps(self) -> int:
        """Truncation horizon (steps); PettingZoo's ``max_cycles``."""
        return self._max_steps

    @max_steps.setter
    def max_steps(self, value: int) -> None:
        self._max_steps = check_int("max_steps", value, 1)

    @property
    def measurements(self) -> Measurements:
        """Distances, clearances and flags of the current :attr:`poses`."""
        return self._measured

    def reset(self, seed: int | list[int] | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Start every episode at the scenario's starts.

        Args:
            seed: ``None`` continues each episode's generator (fresh entropy on the first
                call); an integer ``s`` seeds episode ``b`` with ``s + b``; a sequence gives
                one seed per episode.

        Returns:
            ``(obs, infos)``, ``obs`` ``(B, N, obs_dim)`` float32.
        """
        for b, s in enumerate(_seed_list(seed, self.num_envs)):
            if s is not None:
                self.generators[b] = np.random.default_rng(s)
        self._restart(np.ones(self.num_envs, dtype=bool))
        m = self._measured
        infos = {"pose": self.poses.copy(), "distance": m.distance, "parked": m.parked, "collided": m.collided}
        return self.task.observe(self.poses, m), infos

    def _restart(self, mask: np.ndarray) -> None:
        """Put the episodes in ``mask`` back at the starts, with an empty noise block."""
        self.poses[mask] = self.scenario.starts
        self.episode_steps[mask] = 0
        self._noise_next[mask] = NOISE_BLOCK
        self._ended[mask] = False
        self._measured = self.task.measure(self.poses)

    def _draw(self) -> np.ndarray:
        """Unit noise ``(B, N, 3)`` for this step, refilling used-up blocks per episode."""
        for b in np.flatnonzero(self._noise_next >= NOISE_BLOCK):
            distribution = self._disturbance.distribution
            self._noise[b] = draw_noise(self.generators[b], (NOISE_BLOCK, self.n_robots), distribution)
            self._noise_next[b] = 0
        if self.num_envs == 1:
            noise = self._noise[0, self._noise_next[0]][None]
        else:
            noise = self._noise[np.arange(self.num_envs), self._noise_next]
        self._noise_next += 1
        return noise

    def check_actions(self, actions: Any) -> np.ndarray:
        """``actions`` as an int64 ``(B, N)`` array of valid motion indices.

        Raises:
            ValueError: wrong shape or type, or an index outside ``[0, n_motions)``, naming
                the episode, the robot and the value.
        """
        array = np.asarray(actions)
        if array.shape != (self.num_envs, self.n_robots):
            raise ValueError(f"actions: expected shape {(self.num_envs, self.n_robots)}, got {array.shape}")
        if array.dtype.kind not in "iu":
            raise ValueError(f"actions: expected integer motion indices, got dtype {array.dtype}")
        bad = (array < 0) | (array >= self._n_motions)
        if bad.any():
            b, i = np.argwhere(bad)[0]
            raise ValueError(f"actions[{b}, {i}] (robot_{i}): motion {array[b, i]!r} is not in [0, {self._n_motions})")
        return array.astype(np.int64, copy=False)

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Apply one motion per robot in every episode.

        Args:
            actions: ``(B, N)`` integer motion indices.

        Returns:
            ``(obs, rewards, terminated, truncated, infos)``; see the class docstring.

        Raises:
            ValueError: invalid actions, or (without auto-reset) stepping an ended episode.
        """
        actions = self.check_actions(actions)
        if self._ended.any():
            raise ValueError(f"episodes {np.flatnonzero(self._ended).tolist()} have ended; call reset() before step()")
        return self.step_unchecked(actions)

    def step_unchecked(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """:meth:`step` for an int ``(B, N)`` array already validated, on running episodes."""
        v, omega = self._v.take(actions), self._omega.take(actions)
        if self._noisy:
            moved = disturbed_step(self.poses, v, omega, self.scenario.dt, self._disturbance, self._draw())
        else:  # what disturbed_step does without a disturbance, minus a call and a check
            moved = nominal_step(self.poses, v, omega, self.scenario.dt)
        # Wrapped headings keep sin and cos on numpy's fast path (several times slower for
        # the hundreds of radians a spinning robot accumulates) and the state readable.
        moved[..., 2] = wrap_angle(moved[..., 2])
        np.copyto(self._stored, moved.transpose(2, 0, 1))
        self.episode_steps += self._one_step  # an array of ones: no scalar conversion
        previous, m = self._measured, self.task.measure(self.poses)
        self._measured = m
        rewards = self.task.reward(previous, m)
        terminated = _all_last(m.parked)
        if self._terminate_on_collision:
            terminated |= _any_last(m.collided)
        truncated = self.episode_steps >= self._max_steps
        if np.count_nonzero(truncated):  # else all False already
            truncated &= ~terminated
        obs = self.task.observe(self.poses, m)
        infos: dict[str, np.ndarray] = {
            "pose": moved,
            "distance": m.distance,
            "parked": m.parked,
            "collided": m.collided,
        }
        done = terminated | truncated
        if np.count_nonzero(done):  # a fast path of numpy, unlike any()
            if self.autoreset:
                infos["final_obs"] = np.where(done[:, None, None], obs, np.float32(0.0))
                infos["_final_obs"] = done
                self._restart(done)
                first = self.task.observe(self.poses, self._measured)
                obs = np.where(done[:, None, None], first, obs)
            else:
                self._ended |= done
        return obs, rewards, terminated, truncated, infos

    def memory_bytes(self) -> int:
        """Bytes held by the per-episode state arrays (poses, noise blocks, counters, measurements)."""
        arrays = [self.poses, self.episode_steps, self._noise_next, self._ended]
        if self._noise is not None:
            arrays.append(self._noise)
        m = self._measured
        arrays += [m.to_goal, m.distance, m.robot_clearance, m.obstacle_clearance, m.parked, m.collided]
        return int(sum(a.nbytes for a in arrays))
