"""The batched simulator: ``B`` independent parking episodes stepped as one numpy computation.

:class:`BatchedParking` moves the robots with :func:`swarm_env.dynamics.disturbed_step`, draws
the noise, counts steps and resets episodes; what a robot observes, its reward and when an
episode ends belong to the task (:class:`swarm_env.task.Task`). The PettingZoo
:class:`swarm_env.env.ParkingEnv` is the same simulator with ``B = 1`` and no auto-reset, so
both give bit-identical trajectories for the same seeds.

Randomness: episode ``b`` owns ``np.random.default_rng(seed_b)`` and draws its unit noise in
blocks of :data:`NOISE_BLOCK` steps, ``draw_noise(rng, (NOISE_BLOCK, N), distribution)``,
refilled when used up and discarded at every reset (so an episode's noise does not depend on
where the previous one ended within a block). One generator call per episode every
``NOISE_BLOCK`` steps keeps the per-generator cost small at ``B = 1024``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces

from swarm_env.dynamics import (
    Stepper,
    disturb,
    draw_noise,
    motion_increments,
    rotation_factors,
    wrap_angle,
)
from swarm_env.scenario import Scenario
from swarm_env.swept import StepMotion
from swarm_env.task import Measurements, Task, observation_space, resolve
from swarm_env.validation import check_int

#: Steps of unit noise drawn per generator call; part of the random stream's definition.
NOISE_BLOCK = 64
#: Attributes of :class:`BatchedParking` that view its pose buffer (rebuilt in a copy, not copied).
_POSE_VIEWS = ("poses", "_headings", "_stepper")


class Motions(NamedTuple):
    """The applied motions of one step, ``(B, N)``, in the two forms the step of eq. (8) uses.

    Attributes:
        factors: ``(2, 2, B, N)`` their :func:`swarm_env.dynamics.rotation_factors`.
        turn: ``(B, N)`` their heading change ``T omega``.
        speeds: ``(2, B, N)`` their ``v`` and ``omega`` (the arcs the collision test follows).
    """

    factors: np.ndarray
    turn: np.ndarray
    speeds: np.ndarray


def _seed_list(
    seed: int | list[int | None] | tuple[int | None, ...] | np.ndarray | None, n_envs: int
) -> list[int | None]:
    """Per-episode seeds: ``s`` -> ``s, s + 1, ...``; a sequence as given; ``None`` continues a generator."""
    if seed is None:
        return [None] * n_envs
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        if seed < 0:
            raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
        return [int(seed) + b for b in range(n_envs)]
    seeds = list(seed)
    if len(seeds) != n_envs or not all(
        s is None or (isinstance(s, (int, np.integer)) and not isinstance(s, bool) and s >= 0) for s in seeds
    ):
        raise ValueError(f"seed: expected None, an integer or {n_envs} non-negative integers or None, got {seed!r}")
    return [None if s is None else int(s) for s in seeds]


class BatchedParking:
    """``B`` independent parking episodes stepped as one numpy computation.

    A Gymnasium-style vector interface: ``reset(seed=...) -> (obs, infos)`` and
    ``step(actions) -> (obs, rewards, terminated, truncated, infos)`` with ``actions`` an
    integer array ``(B, N)`` of motion indices, ``obs`` ``(B, N, obs_dim)`` float32,
    ``rewards`` ``(B, N)`` float64, ``terminated`` and ``truncated`` ``(B,)`` bool. The task
    (observation, reward, episode end) is that of :class:`swarm_env.env.ParkingEnv` (:mod:`swarm_env.task`).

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
                :class:`swarm_env.task.TaskSettings`).

        Raises:
            ValueError: a bad ``num_envs`` or argument, naming it.
        """
        check_int("num_envs", num_envs, 1)
        self.scenario, self.settings = resolve(scenario, "BatchedParking", overrides)
        self.num_envs = int(num_envs)
        self.n_robots = self.scenario.n_robots
        self.autoreset = bool(autoreset)
        robot = self.scenario.robot
        increments = motion_increments(robot.v, robot.omega, self.scenario.dt)  # (M,) each
        self._factors, self._turns = rotation_factors(increments), increments.turn  # (2, 2, M), (M,)
        self._speeds = np.stack([robot.v, robot.omega])  # (2, M)
        self._dt = np.array(self.scenario.dt)  # 0-d: a Python float is converted at every call
        self._n_motions = robot.n_motions
        self._max_steps = np.array(self.scenario.max_steps)  # 0-d: compared at every step
        self._disturbance = self.scenario.disturbance
        self._noisy = self._disturbance.active
        self.task = Task(self.scenario, self.settings, self.num_envs)
        self.single_action_space = spaces.MultiDiscrete(np.full(self.n_robots, self._n_motions))
        self.action_space = spaces.MultiDiscrete(np.full((self.num_envs, self.n_robots), self._n_motions))
        self._build_observation_spaces()

        # Poses stored as (3, B, N), indexed (B, N, 3): with x, y and theta each contiguous,
        # numpy's loops run over the robots instead of over a last axis of 2 or 3, which makes
        # the clearances of swarm_env.geometry and the observation several times faster at
        # B = 1024 (same values).
        self._stored = np.empty((3, self.num_envs, self.n_robots))
        self._bind_poses()
        self.poses[...] = self.scenario.starts
        self.episode_steps = np.zeros(self.num_envs, dtype=np.int64)
        self._one_step = np.ones(self.num_envs, dtype=np.int64)
        self.generators = [np.random.default_rng() for _ in range(self.num_envs)]
        self._noise = np.zeros((self.num_envs, NOISE_BLOCK, self.n_robots, 3)) if self._noisy else None
        self._noise_next = np.full(self.num_envs, NOISE_BLOCK, dtype=np.int64)
        self._ended = np.ones(self.num_envs, dtype=bool)
        self._measured = self.task.measure(self.poses)

    def _bind_poses(self) -> None:
        """The views of the pose buffer ``_stored`` and the stepper that moves the poses in place."""
        self.poses = self._stored.transpose(1, 2, 0)
        self._headings = self._stored[2]
        self._stepper = Stepper(self._stored)

    # A copy (copy.deepcopy, pickle) turns every view into an array of its own: the stepper
    # would move one copy of the poses while the task measured another. The copy takes the
    # state the next steps depend on (pose buffer, counters, generators, noise blocks) and
    # rebuilds the views over its own buffer; the task rebuilds its scratch (Task.__reduce__).
    def __getstate__(self) -> dict[str, Any]:
        """The simulator's state without the views of the pose buffer (rebuilt by :meth:`__setstate__`)."""
        state = self.__dict__.copy()
        for view in _POSE_VIEWS:
            del state[view]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Restore ``state`` and rebind the pose views to its buffer."""
        self.__dict__.update(state)
        self._bind_poses()

    def _build_observation_spaces(self) -> None:
        """Observation spaces, bounds from :func:`swarm_env.task.observation_space` (they depend on max_steps)."""
        self.single_observation_space = observation_space(self.scenario, self.settings, (self.n_robots,))
        self.observation_space = observation_space(self.scenario, self.settings, (self.num_envs, self.n_robots))

    @property
    def max_steps(self) -> int:
        """Truncation horizon (steps); PettingZoo's ``max_cycles``. Setting it rebuilds the observation spaces."""
        return int(self._max_steps)

    @max_steps.setter
    def max_steps(self, value: int) -> None:
        self._max_steps = np.array(check_int("max_steps", value, 1))
        self.scenario = self.scenario.with_overrides(max_steps=int(value))
        self._build_observation_spaces()

    @property
    def measurements(self) -> Measurements:
        """Distances, clearances and flags of the current :attr:`poses`."""
        return self._measured

    def reset(
        self, seed: int | list[int | None] | None = None, mask: np.ndarray | None = None
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Start every episode (or those in ``mask``) at the scenario's starts.

        Args:
            seed: ``None`` continues each episode's generator (fresh entropy on the first
                call); an integer ``s`` seeds episode ``b`` with ``s + b``; a sequence gives
                one seed per episode, ``None`` entries continuing theirs.
            mask: ``(B,)`` bool, the episodes to restart (default all); the others keep their
                state and generator, whatever their seed.

        Returns:
            ``(obs, infos)`` of all ``B`` episodes, ``obs`` ``(B, N, obs_dim)`` float32.

        Raises:
            ValueError: a bad seed, or a mask that is not ``B`` booleans, naming it.
        """
        if mask is None:
            mask = np.ones(self.num_envs, dtype=bool)
        else:
            mask = self._episode_mask("mask", mask)
        for b, s in enumerate(_seed_list(seed, self.num_envs)):
            if s is not None and mask[b]:
                self.generators[b] = np.random.default_rng(s)
        self._restart(mask)
        m = self._measured
        infos = {"pose": self.poses.copy(), "distance": m.distance, "parked": m.parked, "collided": m.collided}
        if self.task.masker is not None:
            infos["action_mask"] = self.task.masker(self.poses)
        return self.task.observe(self.poses, m), infos

    def _episode_mask(self, name: str, mask: Any) -> np.ndarray:
        """``mask`` as a ``(B,)`` bool array; raises ``ValueError`` naming ``name`` otherwise."""
        array = np.asarray(mask)
        if array.shape != (self.num_envs,) or array.dtype != np.bool_:
            raise ValueError(f"{name}: expected {self.num_envs} booleans, got {mask!r}")
        return array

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

    def restart_and_step(
        self, actions: Any, restart: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Restart the episodes in ``restart`` and step the others: Gymnasium's next-step auto-reset.

        A restarted episode continues its generator, as :meth:`reset` without a seed, and its
        entries describe the restart (first observation, zero reward, not ended); the others
        are those of :meth:`step`, bit for bit. The restarted episodes are stepped with the
        rest and put back (cheaper than stepping a sub-batch), their noise block marked full
        so that the thrown-away step draws nothing from their generators.

        Args:
            actions: ``(B, N)`` integer motion indices (those of restarted episodes unused).
            restart: ``(B,)`` bool.

        Raises:
            ValueError: invalid actions or mask, or (without auto-reset) an ended episode
                outside ``restart``.
        """
        actions = self.check_actions(actions)
        restart = self._episode_mask("restart", restart)
        if (self._ended & ~restart).any():
            raise ValueError(f"episodes {np.flatnonzero(self._ended & ~restart).tolist()} have ended; call reset()")
        self._noise_next[restart] = 0
        obs, rewards, terminated, truncated, infos = self.step_unchecked(actions)
        self._restart(restart)
        m = self._measured
        first = self.task.observe(self.poses, m)
        obs = np.where(restart[:, None, None], first, obs)
        rewards[restart] = 0.0
        terminated[restart] = truncated[restart] = False
        infos["pose"][restart] = self.poses[restart]
        for key in ("distance", "parked", "collided"):
            infos[key] = np.where(restart[:, None], getattr(m, key), infos[key])
        if "final_obs" in infos:
            infos["final_obs"][restart] = 0.0
            infos["_final_obs"] = infos["_final_obs"] & ~restart
        if self.task.masker is not None:
            infos["action_mask"] = self.task.masker(self.poses)
        return obs, rewards, terminated, truncated, infos

    def step_unchecked(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """:meth:`step` for an int ``(B, N)`` array already validated, on running episodes."""
        return self.step_motions(self.motions(actions))

    def motions(self, actions: np.ndarray) -> Motions:
        """The applied motions ``actions`` (valid indices, ``(B, N)``) in the forms :meth:`step_motions` takes."""
        return Motions(
            self._factors.take(actions, axis=-1), self._turns.take(actions), self._speeds.take(actions, axis=-1)
        )

    def step_motions(
        self, motions: Motions
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """:meth:`step_unchecked` given the applied motions in their prepared forms (:meth:`motions`).

        The single-episode env prepares each joint motion once and steps through here.
        """
        task, poses = self.task, self.poses
        turn = motions.turn
        # The step's start, for the collision test along the arcs; in the buffer's layout, so that
        # its coordinates are contiguous like those of the poses.
        before = self._stored.copy().transpose(1, 2, 0)
        if self._noisy:
            self._stepper.advance(motions.factors, turn)  # the nominal step, in place
            moved = disturb(before, poses, turn, self._dt, self._disturbance, self._draw())
            np.copyto(self._stored, moved.transpose(2, 0, 1))
        else:
            self._stepper.advance(motions.factors, turn)
        # Wrapped headings keep sin and cos on numpy's fast path (several times slower for
        # the hundreds of radians a spinning robot accumulates) and the state readable.
        wrap_angle(self._headings, self._headings)
        self.episode_steps += self._one_step  # an array of ones: no scalar conversion
        previous, m = self._measured, task.measure(poses, StepMotion(before, motions.speeds[0], motions.speeds[1]))
        self._measured = m
        rewards = task.reward(previous, m)
        terminated, truncated, ended = task.episode_end(m, self.episode_steps, self._max_steps)
        obs = task.observe(poses, m)
        infos: dict[str, np.ndarray] = {
            "pose": poses.copy(),
            "distance": m.distance,
            "parked": m.parked,
            "collided": m.collided,
        }
        if ended:
            done = terminated | truncated
            if self.autoreset:
                infos["final_obs"] = np.where(done[:, None, None], obs, np.float32(0.0))
                infos["_final_obs"] = done
                self._restart(done)
                first = task.observe(poses, self._measured)
                obs = np.where(done[:, None, None], first, obs)
            else:
                self._ended |= done
        if task.masker is not None:  # of the poses the next actions start from (after any restart)
            infos["action_mask"] = task.masker(poses)
        return obs, rewards, terminated, truncated, infos

    def action_masks(self) -> np.ndarray:
        """``(B, N, M)`` int8: the motions allowed at the current poses (:mod:`swarm_env.masks`).

        Raises:
            ValueError: the simulator was built without ``action_mask=True``.
        """
        if self.task.masker is None:
            raise ValueError("action_masks: build the simulator with action_mask=True")
        return self.task.masker(self.poses)

    def memory_bytes(self) -> int:
        """Bytes held by the per-episode state arrays (poses, noise blocks, counters, measurements)."""
        arrays = [self.poses, self.episode_steps, self._noise_next, self._ended]
        if self._noise is not None:
            arrays.append(self._noise)
        m = self._measured
        arrays += [m.to_goal, m.distance, m.robot_clearance, m.obstacle_clearance, m.parked, m.collided]
        return int(sum(a.nbytes for a in arrays))
