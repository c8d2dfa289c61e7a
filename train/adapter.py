"""The parking task as a stable-baselines3 ``VecEnv`` with one sub-environment per robot.

Parameter sharing (SPEC section 7): every robot of every episode copy is one SB3
sub-environment, so one policy acts for all robots and ``num_envs = copies * N``. Sub-environment
``c * N + i`` is robot ``i`` of copy ``c``; its observation is row ``i`` of the per-robot
observation of :meth:`swarm_env.batched.Task.observe` (the env's own code), its reward the robot's
reward of :meth:`swarm_env.batched.Task.reward`.

The copies are stepped by :class:`swarm_env.batched.BatchedParking`, many robots per numpy call.
An episode ends for all robots of a copy at once (the team parks, collides or runs out of
time); the copy is reset in the same call (SB3's auto-reset), each of its robots gets
``infos[k]["terminal_observation"]`` (its last observation of the ended episode) and
``infos[k]["TimeLimit.truncated"]`` (``True`` only when the episode hit ``max_steps`` without
terminating, so that PPO bootstraps the value there and only there).

Curriculum: with a :class:`RandomScenarios` source, each copy has its own simulator whose
scenario is drawn from :func:`swarm_env.scenario.random_scenario` with the adapter's seeded
generator, and redrawn every time that copy's episode ends. The number of robots ``N`` is fixed
per adapter (``num_envs`` must not change under SB3); the number of obstacles varies, which the
observation absorbs through its zero-padded, presence-flagged slots.

Seeding: :meth:`ParkingVecEnv.seed` (called by ``PPO(seed=...)``) stores one seed per
sub-environment as SB3 does (``s + k``); the next :meth:`reset` seeds copy ``c`` with the seed
of its robot 0, ``s + c * N``, and the curriculum generator with ``s``. Same seed, same
observations; without a seed, fresh entropy.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from swarm_env.batched import BatchedParking
from swarm_env.scenario import Scenario, load_scenario, random_scenario
from swarm_env.validation import check_int

#: Random-scenario seeds at or above this value are never drawn in training: held-out tests use them.
HELD_OUT_SEED_BASE = 1_000_000_000


@dataclass(frozen=True)
class RandomScenarios:
    """A seeded source of random parking tasks for the training curriculum.

    Attributes:
        n_robots: robots per scenario ``N`` (fixed: SB3's ``num_envs`` is ``copies * N``).
        min_obstacles: fewest obstacles of a drawn scenario.
        max_obstacles: most obstacles of a drawn scenario (drawn uniformly in between).
        arena_size: side of the square arena (m).
        min_spacing: free space kept around starts, goals and obstacles (m).
        mix_in: a fixed scenario (e.g. the thesis one) drawn instead of a random one with
            probability ``mix_in_probability``; it must have ``n_robots`` robots.
        mix_in_probability: probability of drawing ``mix_in``.
    """

    n_robots: int = 3
    min_obstacles: int = 0
    max_obstacles: int = 3
    arena_size: float = 4.0
    min_spacing: float = 0.3
    mix_in: Scenario | None = None
    mix_in_probability: float = 0.0

    def __post_init__(self) -> None:
        for name in ("n_robots", "min_obstacles", "max_obstacles"):
            check_int(name, getattr(self, name), int(name == "n_robots"))
        if self.max_obstacles < self.min_obstacles:
            raise ValueError(
                f"max_obstacles: must be >= min_obstacles ({self.min_obstacles}), got {self.max_obstacles}"
            )

        if not 0.0 <= self.mix_in_probability <= 1.0:
            raise ValueError(f"mix_in_probability: expected a number in [0, 1], got {self.mix_in_probability!r}")
        if self.mix_in_probability > 0 and (self.mix_in is None or self.mix_in.n_robots != self.n_robots):
            raise ValueError(
                f"mix_in: a scenario with n_robots = {self.n_robots} robots is needed when mix_in_probability > 0, "
                f"got {None if self.mix_in is None else self.mix_in.n_robots}"
            )

    def draw(self, rng: np.random.Generator) -> Scenario:
        """One scenario; a random one's generator seed is below :data:`HELD_OUT_SEED_BASE`."""
        # mix_in is set whenever mix_in_probability > 0 (__post_init__), so the random number is
        # drawn exactly when the probability is positive.
        if self.mix_in is not None and self.mix_in_probability > 0 and rng.random() < self.mix_in_probability:
            return self.mix_in
        n_obstacles = int(rng.integers(self.min_obstacles, self.max_obstacles + 1))
        return random_scenario(
            n_robots=self.n_robots,
            n_obstacles=n_obstacles,
            seed=int(rng.integers(HELD_OUT_SEED_BASE)),
            arena_size=self.arena_size,
            min_spacing=self.min_spacing,
        )


def held_out_scenarios(count: int, n_robots: int = 3, n_obstacles: int = 2, arena_size: float = 4.0) -> list[Scenario]:
    """``count`` random scenarios with generator seeds no curriculum ever draws."""
    return [
        random_scenario(n_robots=n_robots, n_obstacles=n_obstacles, seed=HELD_OUT_SEED_BASE + k, arena_size=arena_size)
        for k in range(count)
    ]


def _entropy() -> int:
    return int(np.random.SeedSequence().generate_state(1)[0])


class ParkingVecEnv(VecEnv):
    """``copies`` parking episodes of ``N`` robots as ``copies * N`` SB3 sub-environments.

    Observation space (per sub-environment): ``Box(-inf, inf, (obs_dim,), float32)``, one robot's
    observation (layout in :class:`swarm_env.env.ParkingEnv`). Action space: ``Discrete(M)``,
    the motion index ``sigma``.

    ``get_attr``/``set_attr``/``env_method`` reach the simulator of each index's copy (the
    robots of a copy share it): ``get_attr("scenario")`` gives each robot's scenario,
    ``set_attr("max_steps", 500)`` changes the horizon (under the curriculum it is set again on
    every simulator that later replaces that copy), and ``env_method`` calls a simulator
    method once per distinct simulator, returning its result for every index. No gymnasium
    wrappers are involved, so ``env_is_wrapped`` is ``False`` everywhere.

    Attributes:
        copies: number of episode copies ``B``.
        n_robots: robots per copy ``N``.
        sims: the simulators; one with ``B`` copies, or (curriculum) one per copy.
        scenarios: the scenario of each copy.
    """

    render_mode = None

    def __init__(
        self,
        scenario: str | Path | Scenario | RandomScenarios = "thesis",
        copies: int = 8,
        **overrides: Any,
    ) -> None:
        """Build the adapter.

        Args:
            scenario: a fixed task (anything :func:`load_scenario` accepts) or a
                :class:`RandomScenarios` curriculum.
            copies: episode copies ``B`` stepped together.
            **overrides: forwarded to every :class:`BatchedParking` (``max_steps``, the
                disturbance fields, the :class:`swarm_env.batched.TaskSettings` fields).

        Raises:
            ValueError: a bad ``copies`` or override, naming it.
        """
        if isinstance(copies, bool) or not isinstance(copies, (int, np.integer)) or copies < 1:
            raise ValueError(f"copies: expected an integer >= 1, got {copies!r}")
        self.copies = int(copies)
        self.overrides = dict(overrides)
        self.curriculum = scenario if isinstance(scenario, RandomScenarios) else None
        # Attributes given to set_attr, per copy: a copy's next simulator (curriculum) gets them too.
        self._attributes: list[dict[str, Any]] = [{} for _ in range(self.copies)]
        self._rng = np.random.default_rng(_entropy())
        if isinstance(scenario, RandomScenarios):
            self.sims = [self._random_sim(scenario, c, None)[0] for c in range(self.copies)]
        else:
            self.sims = [BatchedParking(load_scenario(scenario), self.copies, **self.overrides)]
        first = self.sims[0]
        self.n_robots = first.n_robots
        self.scenarios = [s.scenario for s in self.sims for _ in range(s.num_envs)]
        observation_space = spaces.Box(-np.inf, np.inf, (first.settings.obs_dim,), np.float32)
        action_space = spaces.Discrete(first.scenario.robot.n_motions)
        self._actions: np.ndarray | None = None
        super().__init__(self.copies * self.n_robots, observation_space, action_space)

    def _random_sim(self, source: RandomScenarios, copy: int, seed: int | None) -> tuple[BatchedParking, np.ndarray]:
        """Copy ``copy``'s one-copy simulator on a freshly drawn scenario, reset; and its first observation.

        Without auto-reset: the copy is replaced (new scenario) when its episode ends, so the
        observation returned at the end is the terminal one. The attributes set on the copy
        through :meth:`set_attr` are set on the new simulator before its reset.
        """
        sim = BatchedParking(source.draw(self._rng), 1, autoreset=False, **self.overrides)
        for name, value in self._attributes[copy].items():
            setattr(sim, name, value)
        obs, _ = sim.reset(seed=int(self._rng.integers(2**63)) if seed is None else seed)
        return sim, obs[0]

    # ---------------------------------------------------------------- stepping

    def reset(self) -> np.ndarray:
        """Restart every copy (seeded by the last :meth:`seed` call, if any); ``(num_envs, obs_dim)``."""
        seeds = self._seeds[:: self.n_robots]
        seeded = seeds[0] is not None
        if self.curriculum is not None:
            if seeded:
                self._rng = np.random.default_rng(seeds[0])
            drawn = [self._random_sim(self.curriculum, c, s) for c, s in enumerate(seeds)]
            self.sims = [sim for sim, _ in drawn]
            self.scenarios = [sim.scenario for sim in self.sims]
            obs = np.stack([first for _, first in drawn])
        else:
            obs, _ = self.sims[0].reset(seed=list(seeds) if seeded else None)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs.reshape(self.num_envs, -1)

    def step_async(self, actions: np.ndarray) -> None:
        """Store the motions ``(num_envs,)`` for :meth:`step_wait`.

        Raises:
            ValueError: wrong length, non-integer or out-of-range motions (naming the index).
        """
        self._actions = self.check_actions(actions)

    def check_actions(self, actions: np.ndarray) -> np.ndarray:
        """The motions ``(num_envs,)`` as ``(copies, N)`` int64, checked.

        Raises:
            ValueError: wrong length, non-integer or out-of-range motions (naming the index).
        """
        array = np.asarray(actions)
        if array.shape not in ((self.num_envs,), (self.num_envs, 1)) or array.dtype.kind not in "iu":
            raise ValueError(f"actions: expected {self.num_envs} integer motions, got {array.dtype} {array.shape}")
        array = array.reshape(self.copies, self.n_robots).astype(np.int64, copy=False)
        bad = np.flatnonzero((array < 0) | (array >= self.action_space.n))
        if len(bad):
            raise ValueError(f"actions[{bad[0]}]: motion {array.flat[bad[0]]} is not in [0, {self.action_space.n})")
        return array

    def step_wait(self) -> VecEnvStepReturn:
        """Step every copy once: ``(obs, rewards, dones, infos)``, all of length ``num_envs``."""
        if self._actions is None:
            raise ValueError("step_wait: no actions; call step_async(actions) first")
        actions, self._actions = self._actions, None
        if self.curriculum is None:
            obs, rewards, terminated, truncated, sim_infos = self.sims[0].step_unchecked(actions)
            infos = self._infos(sim_infos)
            if (terminated | truncated).any():
                self._mark_ends(infos, terminated, truncated, sim_infos["final_obs"])
        else:
            obs, rewards, terminated, truncated, infos = self._step_curriculum(self.curriculum, actions)
        dones = np.repeat(terminated | truncated, self.n_robots)
        return obs.reshape(self.num_envs, -1), rewards.reshape(-1).astype(np.float32), dones, infos

    def _step_curriculum(self, source: RandomScenarios, actions: np.ndarray) -> tuple[Any, ...]:
        """Step each copy's own simulator; a copy whose episode ends gets a new random scenario."""
        parts = [sim.step_unchecked(actions[c : c + 1]) for c, sim in enumerate(self.sims)]
        obs = np.concatenate([p[0] for p in parts])
        rewards = np.concatenate([p[1] for p in parts])
        terminated = np.concatenate([p[2] for p in parts])
        truncated = np.concatenate([p[3] for p in parts])
        keys = ("pose", "distance", "parked", "collided")
        merged = {k: np.concatenate([p[4][k] for p in parts]) for k in keys}
        ended = np.flatnonzero(terminated | truncated)
        infos = self._infos(merged)
        if len(ended):
            self._mark_ends(infos, terminated, truncated, obs.copy())
        for c in ended:
            self.sims[c], obs[c] = self._random_sim(source, int(c), None)
            self.scenarios[c] = self.sims[c].scenario
        return obs, rewards, terminated, truncated, infos

    def _infos(self, sim_infos: dict[str, np.ndarray]) -> list[dict[str, Any]]:
        """Per-robot info dicts of the step (pose, goal, distance, parked, collided)."""
        n = self.n_robots
        pose, distance = sim_infos["pose"], sim_infos["distance"]
        parked, collided = sim_infos["parked"], sim_infos["collided"]
        infos = []
        for c in range(self.copies):
            goals = self.scenarios[c].goals
            for i in range(n):
                infos.append(
                    {
                        "pose": pose[c, i],
                        "goal": goals[i],
                        "distance": float(distance[c, i]),
                        "parked": bool(parked[c, i]),
                        "collided": bool(collided[c, i]),
                    }
                )
        return infos

    def _mark_ends(
        self, infos: list[dict[str, Any]], terminated: np.ndarray, truncated: np.ndarray, final: np.ndarray
    ) -> None:
        """Episode-end keys on the robots of the copies that ended; ``final`` is ``(B, N, obs_dim)``."""
        n = self.n_robots
        for c in np.flatnonzero(terminated | truncated):
            for i in range(n):
                info = infos[c * n + i]
                info["terminal_observation"] = final[c, i]
                info["TimeLimit.truncated"] = bool(truncated[c] and not terminated[c])

    def copy_states(self) -> list[tuple[Scenario, np.ndarray]]:
        """Each copy's scenario (after overrides) and current poses ``(N, 3)`` (views, not copies)."""
        if self.curriculum is None:
            sim = self.sims[0]
            return [(sim.scenario, sim.poses[c]) for c in range(self.copies)]
        return [(sim.scenario, sim.poses[0]) for sim in self.sims]

    @property
    def has_masks(self) -> bool:
        """Whether the simulators compute action masks (built with ``action_mask=True``)."""
        return bool(self.overrides.get("action_mask", False))

    def task_settings_dict(self) -> dict[str, Any]:
        """The :class:`swarm_env.batched.TaskSettings` of the copies as plain data (saved with a model)."""
        return dataclasses.asdict(self.sims[0].settings)

    def close(self) -> None:
        """Nothing to release: the simulators are plain numpy state."""

    # ---------------------------------------------------------------- attributes

    def _sim_of(self, index: int) -> tuple[int, BatchedParking]:
        if not 0 <= index < self.num_envs:
            raise ValueError(f"indices: sub-environment {index} is not in [0, {self.num_envs})")
        copy = index // self.n_robots
        return copy, self.sims[0] if self.curriculum is None else self.sims[copy]

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        return [int(i) for i in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Attribute ``attr_name`` of the simulator of each index (``render_mode`` is ``None``)."""
        if attr_name == "render_mode":
            return [None for _ in self._indices(indices)]
        return [getattr(self._sim_of(i)[1], attr_name) for i in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set ``attr_name`` on the simulator of each index (shared by the robots of a copy).

        The value stays with the copies of those indices: under the curriculum, the simulator
        that replaces a copy at its episode end gets it too.
        """
        for sim in self._distinct(indices):
            setattr(sim, attr_name, value)
        for i in self._indices(indices):
            self._attributes[i // self.n_robots][attr_name] = value

    def action_masks(self) -> np.ndarray:
        """``(num_envs, M)`` bool: each robot's allowed motions (sb3-contrib's MaskablePPO reads them).

        Needs the adapter built with ``action_mask=True`` (SPEC section 10, :mod:`swarm_env.masks`).
        """
        return np.concatenate([sim.action_masks() for sim in self.sims]).reshape(self.num_envs, -1).astype(bool)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any):
        """Call ``method_name`` once per distinct simulator; its result is repeated for each index.

        ``action_masks`` (what MaskablePPO asks every sub-environment for) answers each robot
        with its own mask instead.
        """
        if method_name == "action_masks":
            masks = self.action_masks()
            return [masks[i] for i in self._indices(indices)]
        results = {id(sim): getattr(sim, method_name)(*method_args, **method_kwargs) for sim in self._distinct(indices)}
        return [results[id(self._sim_of(i)[1])] for i in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """No sub-environment is a gymnasium env, so none is wrapped."""
        return [False for _ in self._indices(indices)]

    def _distinct(self, indices: VecEnvIndices) -> Iterable[BatchedParking]:
        seen: dict[int, BatchedParking] = {}
        for i in self._indices(indices):
            sim = self._sim_of(i)[1]
            seen.setdefault(id(sim), sim)
        return seen.values()
