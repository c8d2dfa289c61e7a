"""The parking task as a single-agent Gymnasium env: the whole team is one centralised agent.

:class:`ParkingGymEnv` adapts :class:`swarm_env.env.ParkingEnv` (the PettingZoo ParallelEnv)
and steps it, so both give the same bits for the same seeds and joint actions. ``import
swarm_env`` registers it as :data:`ENV_ID`; ``gymnasium.make("swarm_env:swarm_env/Parking-v0")``
imports the package itself first.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from swarm_env.env import RENDER_MODES, ParkingEnv
from swarm_env.scenario import Scenario

#: Gymnasium id of :class:`ParkingGymEnv`.
ENV_ID = "swarm_env/Parking-v0"


class ParkingGymEnv(gymnasium.Env):
    """Collision-free parking of ``N`` switched robots, the team as one centralised agent.

    The task, its scenario and every argument are those of :class:`swarm_env.env.ParkingEnv`
    (its docstring is the documentation page); this class only changes the interface.

    ## Action space

    ``MultiDiscrete([M] * N)``: entry ``i`` is the motion index of ``robot_i`` for one step.

    ## Observation space

    ``Box(low, high, (N * obs_dim,), float32)``: the robots' observations side by side, robot
    ``i`` in entries ``i * obs_dim .. (i + 1) * obs_dim - 1``, with the ParallelEnv's finite
    per-robot bounds.

    ## Rewards

    The team reward: the sum over robots of the ParallelEnv's per-robot rewards
    (``info["rewards"].sum()``; each robot's own is in ``info["rewards"]``).

    ## Episode end

    As in the ParallelEnv, for the whole team: terminated when every robot is parked or (by
    default) at the first collision, truncated after ``max_steps`` steps. No
    ``TimeLimit`` is added by the registration: the env truncates itself.

    ## Info

    ``{"pose": (N, 3), "goal": (N, 2), "distance": (N,), "parked": (N,), "collided": (N,)}``
    (the per-robot infos of the ParallelEnv stacked; ``"action_mask": (N, M)`` too with
    ``action_mask=True``), plus ``"rewards": (N,)`` after a step.

    ## Action masks

    With ``action_mask=True``, :meth:`action_masks` returns the masks of the current poses as
    ``(N * M,)`` bool, robot by robot: what sb3-contrib's MaskablePPO asks the env for, so it
    trains on ``gymnasium.make(ENV_ID, action_mask=True)`` with no wrapper.

    ## Vector env

    ``gymnasium.make_vec(ENV_ID, num_envs=B)`` (or ``vectorization_mode="vector_entry_point"``)
    builds :class:`swarm_env.gym_vector.ParkingVectorEnv`: the batched simulator, bit for bit
    ``B`` of these envs in a ``SyncVectorEnv`` with the same seeds.

    ## Seeding

    ``reset(seed=s)`` seeds the ParallelEnv's disturbance generator, which is also
    ``self.np_random``; ``reset()`` continues it.

    ## Arguments

    ``gymnasium.make("swarm_env/Parking-v0", scenario="thesis", render_mode=None, **overrides)``,
    the arguments of :func:`swarm_env.parking_v0.parallel_env`.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": ParkingEnv.metadata["render_fps"]}

    def __init__(self, scenario: str | Scenario = "thesis", render_mode: str | None = None, **overrides: Any) -> None:
        """Build the env; see the class docstring for the arguments.

        Raises:
            ValueError: an unknown argument, a bad value or render mode, naming it.
        """
        self.parallel = ParkingEnv(scenario, render_mode=render_mode, **overrides)
        self.render_mode = render_mode
        self.scenario = self.parallel.scenario
        self.agents = tuple(self.parallel.possible_agents)
        n, m = len(self.agents), self.scenario.robot.n_motions
        self.action_space = spaces.MultiDiscrete(np.full(n, m))
        self._build_observation_space()
        # The generator is the ParallelEnv's: the one every disturbance draw comes from.
        self._np_random = self.parallel.np_random
        self._np_random_seed = -1  # Gymnasium's value for "not set through a seed"
        self._masks: np.ndarray | None = None  # (N, M) int8 of the last reset or step

    def _build_observation_space(self) -> None:
        self.observation_space = team_observation_space(
            self.parallel.observation_space(self.agents[0]), len(self.agents)
        )

    @property
    def max_steps(self) -> int:
        """Truncation horizon in steps (setting it rebuilds the observation bounds)."""
        return self.parallel.max_steps

    @max_steps.setter
    def max_steps(self, value: int) -> None:
        self.parallel.max_steps = value
        self.scenario = self.parallel.scenario
        self._build_observation_space()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Put every robot at its start; ``seed`` seeds :attr:`np_random` (``None`` continues it).

        ``options`` is accepted for API compatibility and not used.
        """
        obs, infos = self.parallel.reset(seed=seed, options=options)
        self._np_random = self.parallel.np_random
        if seed is not None:
            self._np_random_seed = seed
        info = self._stack(infos)
        self._masks = info.get("action_mask")
        return self._flat(obs), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply ``action[i]`` to ``robot_i``.

        Args:
            action: ``N`` motion indices (an array or a sequence).

        Returns:
            ``(observation, team reward, terminated, truncated, info)``.

        Raises:
            ValueError: an action of the wrong shape, type or range (naming the robot), or a
                step after the episode ended.
        """
        array = np.asarray(action)
        if array.shape != self.action_space.shape:
            raise ValueError(f"action: expected shape {self.action_space.shape}, got {array.shape}")
        if array.dtype.kind not in "iu":
            raise ValueError(f"action: expected integer motion indices, got dtype {array.dtype}")
        obs, rewards, terminations, truncations, infos = self.parallel.step(
            dict(zip(self.agents, array.tolist(), strict=True))
        )
        info = self._stack(infos)
        self._masks = info.get("action_mask")
        robot_rewards = np.array([rewards[a] for a in self.agents])
        info["rewards"] = robot_rewards
        first = self.agents[0]
        return self._flat(obs), float(robot_rewards.sum()), terminations[first], truncations[first], info

    def _flat(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return np.concatenate([obs[a] for a in self.agents])

    def _stack(self, infos: dict[str, dict[str, Any]]) -> dict[str, Any]:
        return {key: np.array([infos[a][key] for a in self.agents]) for key in infos[self.agents[0]]}

    def action_masks(self) -> np.ndarray:
        """``(N * M,)`` bool: the motions each robot may take from the current poses (:mod:`swarm_env.masks`).

        Robot ``i``'s ``M`` entries come at ``i * M``, the layout sb3-contrib's MaskablePPO
        expects for a ``MultiDiscrete`` action space (it calls this method before every step).

        Raises:
            ValueError: the env was built without ``action_mask=True``, or not reset yet.
        """
        if not self.parallel.settings.action_mask:
            raise ValueError("action_masks: build the env with action_mask=True")
        if self._masks is None:
            raise ValueError("action_masks: call reset() first")
        return self._masks.reshape(-1).astype(bool)

    def state(self) -> np.ndarray:
        """The ParallelEnv's global state (flat float32, ``parallel.state_space``)."""
        return self.parallel.state()

    @property
    def poses(self) -> np.ndarray:
        """``(N, 3)`` float64 copy of the poses ``(x, y, theta)``."""
        return self.parallel.poses

    def render(self) -> np.ndarray | None:
        """The ParallelEnv's drawing: an ``(H, W, 3)`` uint8 frame (``rgb_array``), a window or nothing."""
        return self.parallel.render()

    def close(self) -> None:
        """Close the render window."""
        self.parallel.close()


def team_observation_space(robot_space: spaces.Box, n_robots: int) -> spaces.Box:
    """The team's flat observation space: ``n_robots`` copies of ``robot_space`` side by side."""
    return spaces.Box(np.tile(robot_space.low, n_robots), np.tile(robot_space.high, n_robots), dtype=np.float32)


def register() -> None:
    """Register :data:`ENV_ID`, its single and its vector entry point, with Gymnasium (a second call does nothing)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID,
            entry_point="swarm_env.gym_env:ParkingGymEnv",
            vector_entry_point="swarm_env.gym_vector:ParkingVectorEnv",
        )
