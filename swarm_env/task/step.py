"""One step of the parking task over a batch: measurements, observation, global state, reward, episode end.

This module owns what a robot observes, what it is rewarded for and when an episode ends,
for a batch of ``B`` episodes of ``N`` robots (``B = 1`` for the PettingZoo env). The
simulator (:class:`swarm_env.batched.BatchedParking`) moves the robots and calls
:class:`Task` once per step. The layout of what it computes is that of the field tuples
(:mod:`swarm_env.task.fields`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from swarm_env.geometry import DiscClearances
from swarm_env.masks import ActionMasker
from swarm_env.scenario import Scenario
from swarm_env.swept import StepMotion
from swarm_env.task.collisions import SweptCollisions
from swarm_env.task.fields import BLOCKS, STATE_FIELDS
from swarm_env.task.settings import TaskSettings

#: Batch size from which the clearances are computed with the episode axis innermost.
EPISODES_INNER = 16
#: Up to this many clearances per step, collisions are found by a count (fast for tiny
#: arrays); beyond, by the column-wise minimum of :func:`_min_last`.
SMALL_BATCH = 256
#: Added to obstacle clearances (m) to sort them after the robots in one pass; clearances
#: closer than its spacing (1e-10 m) may come in either order, a tie for any purpose.
OBSTACLE_KEY = 1.0e6
_ZERO = np.array(0.0)


class Measurements(NamedTuple):
    """What the task needs to know about a batch of poses (computed once per step).

    Attributes:
        goal_rows: ``(2, B, N)`` goal minus position, world frame, x and y rows.
        distance: ``(B, N)`` distance to the goal.
        clearance: ``(B, N, N + K)`` robot-robot (``+inf`` on the diagonal), then
            robot-obstacle clearances.
        parked: ``(B, N)`` within the goal tolerance.
        collided: ``(B, N)`` in collision with a robot or an obstacle: clearance < 0 at the
            sampling instant or, when the step is known (:meth:`Task.measure`), anywhere along
            it for a pair that was clear at its start (:mod:`swarm_env.swept`).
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

    def __reduce__(self) -> tuple[type[Task], tuple[Scenario, TaskSettings, int]]:
        """A copy (copy.deepcopy, pickle) is a task built anew from the same arguments.

        Its buffers hold only intermediate values, and many are views of others (the
        clearances' operands, the gather and observation tables); copying them would give
        each view an array of its own, so that writing one no longer feeds the others.
        """
        return type(self), (self.scenario, self.settings, self._shape[0])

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
        self._swept = SweptCollisions(scenario, reach, margin[0, 0])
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
        # (B, N, 1 + seen) per name of BLOCKS, then a zero (padding) and a one (presence flags).
        block = num_envs * n * width
        self._table = np.zeros(len(BLOCKS) * block + 2, dtype=np.float32)
        self._table[-1] = 1.0
        zero, one = len(BLOCKS) * block, len(BLOCKS) * block + 1
        blocks = self._table[:zero].reshape(len(BLOCKS), num_envs, n, width)
        self._picked_block = blocks[:3]
        self._frame_x, self._frame_y = blocks[BLOCKS.index("frame_x")], blocks[BLOCKS.index("frame_y")]
        self._cos, self._sin = blocks[BLOCKS.index("cos")], blocks[BLOCKS.index("sin")]
        # The rotation multiplies (cos, sin) by (dx, dy), then by (dy, dx) (a reversed view):
        # two calls for the four products, each block a contiguous operand.
        self._trig = blocks[BLOCKS.index("cos") : BLOCKS.index("sin") + 1]
        self._offsets, self._swapped = blocks[:2], blocks[1::-1]
        self._products = np.empty_like(self._trig)
        self._cos_terms, self._sin_terms = self._products[0], self._products[1]
        where = np.arange(zero).reshape(len(BLOCKS), num_envs, n, width)  # table index of each block entry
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
                index[..., i] = one if field.source == "present" else where[BLOCKS.index(field.source), ..., column]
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
        # With a zero weight the shaping is not computed at all, so the default reward is the
        # same bits as the env's without the term (not even a -0.0 added).
        self._clearance_shaping = w.clearance_weight != 0.0
        self._clearance_weight, self._clearance_margin = np.array(w.clearance_weight), np.array(w.clearance_margin)

    def measure(self, poses: np.ndarray, step: StepMotion | None = None) -> Measurements:
        """Distances, clearances (SPEC section 3), parked and collided flags of ``poses`` ``(B, N, 3)``.

        Args:
            poses: ``(B, N, 3)`` the poses to measure.
            step: the step that led to them (``start`` ``(B, N, 3)``, ``v`` and ``omega``
                ``(B, N)``), or ``None`` (a reset). When given, a pair clear at the step's start
                and end also counts as collided where its clearance comes below zero between
                the two instants, along the exact arcs (:mod:`swarm_env.swept`); the clearances
                stay those of the sampling instant (they are what a robot observes).
        """
        positions = self._positions
        positions[...] = poses[..., :2].transpose(2, 0, 1)
        self._entity_robots[...] = positions
        to_goal = self._goals_t - positions  # (2, B, N): x and y rows
        distance = np.hypot(to_goal[0], to_goal[1])
        clearance = self._clearances()
        if step is not None and self._swept.far(poses, step, clearance):
            collided = np.zeros(self._shape, dtype=bool)
        else:
            if self._small:
                collided = _any_last(clearance < _ZERO)
            else:
                collided = _min_last(clearance) < _ZERO
            if step is not None:
                collided = self._swept(poses, step, clearance, collided)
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
        - time_penalty * (not parked) - collision_penalty * collided``, minus
        :meth:`clearance_cost` where ``clearance_weight`` is not zero. The first two terms are
        differences of a potential, so a robot gains nothing by going back and forth. The
        next three depend only on three flags and are looked up in a table of 8 values.
        """
        # Flags viewed as uint8 and added to themselves: additions of equal types and shapes
        # are numpy's fast path (no casts to int64, no scalar operands).
        collided, parked = current.collided.view(np.uint8), current.parked.view(np.uint8)
        events = collided + collided + parked
        events += events
        events += previous.parked.view(np.uint8)
        reward = self._progress_gain * (previous.distance - current.distance) + self._event_reward.take(events)
        if self._clearance_shaping:
            reward -= self.clearance_cost(current)
        return reward

    def clearance_cost(self, m: Measurements) -> np.ndarray:
        """Clearance shaping ``(B, N)``: ``clearance_weight * (1 - min(max(c, 0), margin) / margin)``.

        ``c`` is each robot's smallest clearance to another robot or an obstacle in ``m`` (the
        sampling instant; ``+inf`` for a robot alone), ``margin`` is ``clearance_margin``
        (:class:`~swarm_env.task.TaskSettings`). :meth:`reward` subtracts it.
        """
        nearest = np.clip(_min_last(m.clearance), 0.0, self._clearance_margin)
        return self._clearance_weight * (1.0 - nearest / self._clearance_margin)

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
