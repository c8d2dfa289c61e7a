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

import math
from dataclasses import dataclass, fields
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces

from swarm_env.dynamics import disturbed_step, draw_noise, wrap_angle
from swarm_env.geometry import obstacle_clearances, robot_clearances
from swarm_env.scenario import Scenario, load_scenario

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
#: Added to obstacle clearances (m) to sort them after the robots in one pass; clearances
#: closer than its spacing (1e-10 m) may come in either order, a tie for any purpose.
OBSTACLE_KEY = 1.0e6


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
        if self.collision not in COLLISION_MODES:
            raise ValueError(f"collision: expected one of {COLLISION_MODES}, got {self.collision!r}")
        for name in ("n_neighbors", "n_obstacles_observed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise ValueError(f"{name}: expected an integer >= 0, got {value!r}")
        for name in ("progress_weight", "park_bonus", "time_penalty", "collision_penalty"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{name}: expected a finite number, got {value!r}")
            if value < 0:
                raise ValueError(f"{name}: must be >= 0, got {value!r}")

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
        to_goal: ``(B, N, 2)`` goal minus position, world frame.
        distance: ``(B, N)`` distance to the goal.
        robot_clearance: ``(B, N, N)`` pairwise clearances, ``+inf`` on the diagonal.
        obstacle_clearance: ``(B, N, K)`` robot-obstacle clearances.
        clearance: ``(B, N, N + K)`` both, robots first.
        parked: ``(B, N)`` within the goal tolerance.
        collided: ``(B, N)`` in collision with a robot or an obstacle (clearance < 0).
    """

    to_goal: np.ndarray
    distance: np.ndarray
    robot_clearance: np.ndarray
    obstacle_clearance: np.ndarray
    clearance: np.ndarray
    parked: np.ndarray
    collided: np.ndarray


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


class Task:
    """Measurement, observation and reward of the parking task for a fixed batch size.

    Built once per simulator: the index arrays that gather each robot's nearest robots and
    obstacles are precomputed, so a step costs a fixed, small number of array operations
    (the single-env step is dominated by numpy call overhead, not by arithmetic).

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
        self._episodes_inner = num_envs >= EPISODES_INNER
        self._radius = scenario.robot.radius
        self._tolerance = scenario.goal_tolerance
        self._goals = scenario.goals
        self._centers = scenario.obstacle_centers
        self._radii = scenario.obstacle_radii
        robot = scenario.robot
        self.neighbors = min(settings.n_neighbors, n - 1)
        self.obstacles = min(settings.n_obstacles_observed, k)
        self._seen = self.neighbors + self.obstacles
        # One argsort orders both groups: obstacles are keyed past every robot, so the sorted
        # entities are the N - 1 other robots, then the K obstacles (the robot itself, at +inf,
        # last); the slots take the first of each group.
        self._group_key = np.concatenate([np.zeros(n), np.full(k, OBSTACLE_KEY)])
        self._slot_order = np.concatenate([np.arange(self.neighbors), n - 1 + np.arange(self.obstacles)])
        self._slots_contiguous = self.neighbors == n - 1  # every other robot seen: a slice will do
        # Entity positions of each episode (x and y tables): robots, then obstacles, whose
        # entries never change. Robot (b, i) gathers the offsets and clearances of the entities
        # it sees from the flattened (B * N, N + K) tables, at row (b * N + i) * (N + K).
        self._entity_x = np.zeros((num_envs, n + k), dtype=np.float32)
        self._entity_y = np.zeros((num_envs, n + k), dtype=np.float32)
        self._entity_x[:, n:] = scenario.obstacle_centers[:, 0]
        self._entity_y[:, n:] = scenario.obstacle_centers[:, 1]
        self._rows = (np.arange(num_envs * n) * (n + k)).reshape(num_envs, n, 1)
        # Observation columns of the real (not padded) slots, in slot order; the presence
        # flags of those slots are constant, so every observation starts from a template.
        first_obstacle = OWN_FEATURES + SLOT_FEATURES * settings.n_neighbors
        slot_starts = np.concatenate(
            [
                OWN_FEATURES + SLOT_FEATURES * np.arange(self.neighbors),
                first_obstacle + SLOT_FEATURES * np.arange(self.obstacles),
            ]
        ).astype(np.int64)
        self._x_columns = slot_starts
        self._y_columns = slot_starts + 1
        self._clearance_columns = slot_starts + 2
        self._template = np.zeros((num_envs, n, settings.obs_dim), dtype=np.float32)
        self._template[..., slot_starts + 3] = 1.0
        # Event part of the reward, indexed by 4 collided + 2 parked + parked_before.
        w = settings
        self._progress_gain = w.progress_weight / (robot.max_speed * scenario.dt if robot.max_speed > 0 else 1.0)
        events = np.array([-w.time_penalty, -w.time_penalty - w.park_bonus, w.park_bonus, 0.0])
        self._event_reward = np.concatenate([events, events - w.collision_penalty])

    def measure(self, poses: np.ndarray) -> Measurements:
        """Distances, clearances (SPEC section 3), parked and collided flags of ``poses`` ``(B, N, 3)``."""
        positions = poses[..., :2]
        to_goal = self._goals - positions  # (B, N, 2)
        distance = np.hypot(to_goal[..., 0], to_goal[..., 1])
        if self._episodes_inner:
            # Pairwise broadcasting over (B, N, N, 2) runs fastest with the episode axis
            # innermost (long loops); same values, a different memory order.
            stored = np.empty((2, self._shape[1], self._shape[0]))
            np.copyto(stored, positions.transpose(2, 1, 0))
            positions = stored.transpose(2, 1, 0)
        robot_cl = robot_clearances(positions, self._radius)
        if len(self._radii):
            obstacle_cl = obstacle_clearances(positions, self._centers, self._radii, self._radius)
            clearance = np.concatenate([robot_cl, obstacle_cl], axis=-1)
        else:
            obstacle_cl = np.empty(self._shape + (0,))
            clearance = np.ascontiguousarray(robot_cl)
        collided = _min_last(clearance) < 0.0
        return Measurements(
            to_goal, distance, robot_cl, obstacle_cl, clearance, distance <= self._tolerance, collided
        )

    def observe(self, poses: np.ndarray, m: Measurements) -> np.ndarray:
        """Per-robot observation ``(B, N, obs_dim)`` float32 (layout in :class:`swarm_env.env.ParkingEnv`).

        Own heading ``(cos, sin)``, the goal in the robot frame and its distance, then the
        nearest robots and the nearest obstacles (by clearance), each as ``(x, y)`` in the
        robot frame, clearance and a presence flag, zero-padded to a fixed number of slots.
        """
        # The observation is float32, so it is computed in float32 throughout: several times
        # faster trigonometry and half the memory traffic at B = 1024.
        theta = poses[..., 2].astype(np.float32)
        cos, sin = np.cos(theta), np.sin(theta)
        to_goal = m.to_goal.astype(np.float32)
        gx, gy = to_goal[..., 0], to_goal[..., 1]
        out = self._template.copy()
        out[..., 0] = cos
        out[..., 1] = sin
        out[..., 2] = cos * gx + sin * gy  # goal in the robot frame
        out[..., 3] = cos * gy - sin * gx
        out[..., 4] = m.distance
        if not self._seen:
            return out
        n = self._shape[1]
        order = (m.clearance + self._group_key).argsort(axis=-1, kind="stable")
        seen = order[..., : self._seen] if self._slots_contiguous else order.take(self._slot_order, axis=-1)
        picked = self._rows + seen  # (B, N, seen)
        x, y = poses[..., 0].astype(np.float32), poses[..., 1].astype(np.float32)
        self._entity_x[:, :n] = x
        self._entity_y[:, :n] = y
        dx = self._entity_x[:, None, :] - x[..., None]  # (B, N, N + K), world frame
        dy = self._entity_y[:, None, :] - y[..., None]
        # ndarray.take gathers an order of magnitude faster than fancy indexing here.
        vx, vy = dx.reshape(-1).take(picked), dy.reshape(-1).take(picked)  # (B, N, seen)
        c, s = cos[..., None], sin[..., None]
        out[..., self._x_columns] = c * vx + s * vy  # robot frame
        out[..., self._y_columns] = c * vy - s * vx
        out[..., self._clearance_columns] = m.clearance.reshape(-1).take(picked)
        return out

    def reward(self, previous: Measurements, current: Measurements) -> np.ndarray:
        """Per-robot reward ``(B, N)`` of one step (documented in :class:`swarm_env.env.ParkingEnv`).

        ``progress_weight * (d_prev - d) / (a_1 T) + park_bonus * (parked - parked_prev)
        - time_penalty * (not parked) - collision_penalty * collided``. The first two terms are
        differences of a potential, so a robot gains nothing by going back and forth. The
        last three depend only on three flags and are looked up in a table of 8 values.
        """
        events = 4 * current.collided + 2 * current.parked + previous.parked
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
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
            raise ValueError(f"max_steps: expected an integer > 0, got {value!r}")
        self._max_steps = int(value)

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
            raise ValueError(
                f"actions[{b}, {i}] (robot_{i}): motion {array[b, i]!r} is not in [0, {self._n_motions})"
            )
        return array.astype(np.int64, copy=False)

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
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
            raise ValueError(
                f"episodes {np.flatnonzero(self._ended).tolist()} have ended; call reset() before step()"
            )
        return self.step_unchecked(actions)

    def step_unchecked(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """:meth:`step` for an int ``(B, N)`` array already validated, on running episodes."""
        noise = self._draw() if self._noisy else None
        moved = disturbed_step(
            self.poses, self._v.take(actions), self._omega.take(actions), self.scenario.dt, self._disturbance, noise
        )
        # Wrapped headings keep sin and cos on numpy's fast path (several times slower for
        # the hundreds of radians a spinning robot accumulates) and the state readable.
        moved[..., 2] = wrap_angle(moved[..., 2])
        np.copyto(self._stored, moved.transpose(2, 0, 1))
        self.episode_steps += 1
        previous, m = self._measured, self.task.measure(self.poses)
        self._measured = m
        rewards = self.task.reward(previous, m)
        terminated = m.parked.all(axis=-1)
        if self._terminate_on_collision:
            terminated |= m.collided.any(axis=-1)
        truncated = (self.episode_steps >= self._max_steps) & ~terminated
        obs = self.task.observe(self.poses, m)
        infos: dict[str, np.ndarray] = {
            "pose": moved, "distance": m.distance, "parked": m.parked, "collided": m.collided,
        }
        done = terminated | truncated
        if done.any():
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
