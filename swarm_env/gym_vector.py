"""The Gymnasium vector env over the batched simulator: ``gymnasium.make_vec`` of the parking task.

:class:`ParkingVectorEnv` is the ``vector_entry_point`` of :data:`swarm_env.gym_env.ENV_ID`:
``gymnasium.make_vec("swarm_env/Parking-v0", num_envs=B)`` (Gymnasium picks the vector entry
point when one is registered; ``vectorization_mode="vector_entry_point"`` asks for it) steps
the ``B`` episodes as one :class:`~swarm_env.batched.BatchedParking` computation. Its outputs
are those of ``B`` :class:`~swarm_env.gym_env.ParkingGymEnv` in a ``SyncVectorEnv`` with the
same seeds and auto-reset mode, bit for bit: observations, rewards, terminations,
truncations and every info entry with its ``_key`` mask.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from swarm_env.batched import BatchedParking
from swarm_env.gym_env import team_observation_space
from swarm_env.scenario import Scenario
from swarm_env.task import observation_space


def _autoreset_mode(value: Any) -> AutoresetMode:
    """``value`` as an :class:`AutoresetMode` (the enum or its value); raises ``ValueError`` naming it."""
    if isinstance(value, AutoresetMode):
        return value
    try:
        return AutoresetMode(value)
    except ValueError:
        choices = ", ".join(repr(m.value) for m in AutoresetMode)
        raise ValueError(f"autoreset_mode: expected an AutoresetMode or one of {choices}, got {value!r}") from None


class ParkingVectorEnv(VectorEnv):
    """``B`` parking episodes as one Gymnasium vector env, each a :class:`~swarm_env.gym_env.ParkingGymEnv`.

    Spaces: ``single_action_space`` and ``single_observation_space`` are those of the single
    env (``MultiDiscrete([M] * N)``, the robots' observations side by side); the batched ones
    add a leading axis of ``B``. ``step(actions)`` takes ``(B, N)`` motion indices and returns
    observations ``(B, N * obs_dim)`` float32, team rewards ``(B,)`` float64 (the sum over
    robots), terminations and truncations ``(B,)`` bool, and infos holding what each single
    env's info holds, stacked, each key with its ``_key`` mask (Gymnasium's vector infos).

    Auto-reset (``autoreset_mode``, in ``metadata``; Gymnasium's modes):

    - ``NEXT_STEP`` (default, as ``SyncVectorEnv``): the step after an episode ends restarts
      it and returns its first observation, reward 0, not ended, and the reset's info (no
      ``"rewards"``); that step's action for the episode is ignored.
    - ``SAME_STEP``: the step that ends an episode restarts it; ``obs`` and the top-level
      infos describe the new episode, ``infos["final_obs"]`` (an object array, ``None`` for
      the others) and ``infos["final_info"]`` the step that ended it.
    - ``DISABLED``: an ended episode stays ended until ``reset(options={"reset_mask": mask})``;
      stepping it raises ``ValueError``.

    A restarted episode continues its generator, as ``reset()`` without a seed does.

    Seeding: ``reset(seed=s)`` seeds episode ``b`` with ``s + b``; a list gives one seed per
    episode (``None`` continues that episode's generator); ``reset()`` continues them all.
    ``options={"reset_mask": mask}`` restarts only the episodes in ``mask`` (``(B,)`` bool),
    their infos alone being set.

    Args:
        num_envs: ``B``.
        scenario: a built-in name, a path, a ``random:...`` name or a :class:`Scenario`.
        render_mode: ``None`` only (frames come from the single env: ``vectorization_mode="sync"``).
        autoreset_mode: an :class:`~gymnasium.vector.AutoresetMode` or its value (``"NextStep"``,
            ``"SameStep"``, ``"Disabled"``).
        **overrides: the keyword arguments of :func:`swarm_env.parking_v0.parallel_env`.

    Raises:
        ValueError: a bad ``num_envs``, render mode, auto-reset mode or override, naming it.
    """

    metadata: dict[str, Any] = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str | Scenario = "thesis",
        render_mode: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        **overrides: Any,
    ) -> None:
        if render_mode is not None:
            raise ValueError(
                f"render_mode: the vector entry point does not render, got {render_mode!r}; "
                "make_vec(..., vectorization_mode='sync', render_mode=...) renders each env"
            )
        mode = _autoreset_mode(autoreset_mode)
        self.sim = BatchedParking(scenario, num_envs, autoreset=mode is AutoresetMode.SAME_STEP, **overrides)
        self.autoreset_mode = mode
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.render_mode = None
        self.num_envs = self.sim.num_envs
        self.scenario = self.sim.scenario
        n, m = self.sim.n_robots, self.scenario.robot.n_motions
        self.single_action_space = spaces.MultiDiscrete(np.full(n, m))
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        robot_space = observation_space(self.scenario, self.sim.settings)
        self.single_observation_space = team_observation_space(robot_space, n)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._masked = self.sim.task.masker is not None
        self._goals = np.broadcast_to(self.scenario.goals, (self.num_envs, n, 2))
        # Episodes that ended at the last step: NEXT_STEP restarts them at the next one.
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._seeds = [-1] * self.num_envs
        self._masks: np.ndarray | None = None

    @property
    def np_random(self) -> tuple[np.random.Generator, ...]:
        """The episodes' disturbance generators (``SyncVectorEnv`` gives its envs' ``np_random``)."""
        return tuple(self.sim.generators)

    @property
    def np_random_seed(self) -> tuple[int, ...]:
        """The seed each episode's generator was last given by :meth:`reset` (``-1`` if none)."""
        return tuple(self._seeds)

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start every episode, or those of ``options["reset_mask"]``; see the class docstring for ``seed``.

        Raises:
            ValueError: a bad seed or reset mask, naming it.
        """
        mask = None if options is None else options.get("reset_mask")
        if mask is not None and (
            not isinstance(mask, np.ndarray)
            or mask.shape != (self.num_envs,)
            or mask.dtype != np.bool_
            or not mask.any()
        ):
            raise ValueError(f"options['reset_mask']: expected {self.num_envs} booleans, some True, got {mask!r}")
        obs, info = self.sim.reset(seed=seed, mask=mask)
        reset = np.ones(self.num_envs, dtype=bool) if mask is None else mask.copy()
        self._autoreset &= ~reset
        if seed is not None:
            seeds = [seed + b for b in range(self.num_envs)] if isinstance(seed, (int, np.integer)) else list(seed)
            self._seeds = [
                int(s) if s is not None and r else old for s, r, old in zip(seeds, reset, self._seeds, strict=True)
            ]
        self._masks = info.get("action_mask")
        return self._flat(obs), self._infos(info, reset, None)

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One step of every episode: ``actions`` ``(B, N)`` motion indices; see the class docstring.

        Raises:
            ValueError: invalid actions (naming the episode and the robot), or a step of an
                ended episode with ``autoreset_mode=DISABLED``.
        """
        sim, every = self.sim, np.ones(self.num_envs, dtype=bool)
        restart = self._autoreset if self.autoreset_mode is AutoresetMode.NEXT_STEP else None
        if restart is not None and restart.any():
            obs, rewards, terminated, truncated, info = sim.restart_and_step(actions, restart)
            stepped = ~restart
        else:
            obs, rewards, terminated, truncated, info = sim.step(actions)
            stepped = every
        self._masks = info.get("action_mask")
        done = terminated | truncated
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            self._autoreset = done
        if self.autoreset_mode is AutoresetMode.SAME_STEP and done.any():
            infos = self._same_step_infos(info, rewards, done)
        else:
            infos = self._infos(info, every, rewards, stepped)
        return self._flat(obs), rewards.sum(axis=1), terminated, truncated, infos

    def action_masks(self) -> np.ndarray:
        """``(B, N * M)`` bool: each episode's :meth:`~swarm_env.gym_env.ParkingGymEnv.action_masks`.

        Raises:
            ValueError: the env was built without ``action_mask=True``, or not reset yet.
        """
        if not self._masked:
            raise ValueError("action_masks: build the env with action_mask=True")
        if self._masks is None:
            raise ValueError("action_masks: call reset() first")
        return self._masks.reshape(self.num_envs, -1).astype(bool)

    def _flat(self, obs: np.ndarray) -> np.ndarray:
        return obs.reshape(self.num_envs, -1)

    def _infos(
        self,
        info: dict[str, np.ndarray],
        rows: np.ndarray,
        rewards: np.ndarray | None,
        stepped: np.ndarray | None = None,
    ) -> dict[str, Any]:
        """The vector infos of the episodes in ``rows``: each single env's info, the others zero and unmasked.

        ``rewards`` (after a step) is set for the episodes in ``stepped``: those restarted by
        the step (NEXT_STEP) have the reset's info, which holds no rewards.
        """
        values = {
            "pose": info["pose"],
            "goal": self._goals,
            "distance": info["distance"],
            "parked": info["parked"],
            "collided": info["collided"],
        }
        if self._masked:
            values["action_mask"] = info["action_mask"]
        if rewards is not None and stepped.any():
            values["rewards"] = rewards
        infos: dict[str, Any] = {}
        for key, value in values.items():
            mask = stepped if key == "rewards" else rows
            infos[key] = _masked_rows(value, mask)
            infos[f"_{key}"] = mask.copy()
        return infos

    def _same_step_infos(self, info: dict[str, np.ndarray], rewards: np.ndarray, done: np.ndarray) -> dict[str, Any]:
        """SAME_STEP's infos after a step in which the episodes ``done`` ended (and were restarted).

        The top level describes each episode as it is now (an ended one: its reset), the
        ended ones' step goes to ``final_obs`` and ``final_info``.
        """
        sim, every = self.sim, np.ones(self.num_envs, dtype=bool)
        m = sim.measurements  # of the poses now: the new episodes' starts for the ended ones
        now = {"pose": sim.poses.copy(), "distance": m.distance, "parked": m.parked, "collided": m.collided}
        if self._masked:
            now["action_mask"] = info["action_mask"]  # already of the poses the next step starts from
        infos = self._infos(now, every, rewards, ~done)
        step = dict(info)
        if self._masked:
            step["action_mask"] = sim.task.masker(info["pose"])
        final_obs = np.full(self.num_envs, None, dtype=object)
        for b in np.flatnonzero(done):
            final_obs[b] = info["final_obs"][b].reshape(-1)
        infos["final_obs"], infos["_final_obs"] = final_obs, done.copy()
        infos["final_info"], infos["_final_info"] = self._infos(step, done, rewards, done), done.copy()
        return infos


def _masked_rows(value: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """A fresh copy of ``value`` (leading axis ``B``) with the rows outside ``rows`` zero, as Gymnasium leaves them."""
    if rows.all():
        return np.array(value)
    return np.where(rows.reshape((-1,) + (1,) * (value.ndim - 1)), value, np.zeros((), dtype=value.dtype))
