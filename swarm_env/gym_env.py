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

    def _build_observation_space(self) -> None:
        single = self.parallel.observation_space(self.agents[0])
        self.observation_space = spaces.Box(
            np.tile(single.low, len(self.agents)), np.tile(single.high, len(self.agents)), dtype=np.float32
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
        return self._flat(obs), self._stack(infos)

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
        robot_rewards = np.array([rewards[a] for a in self.agents])
        info["rewards"] = robot_rewards
        first = self.agents[0]
        return self._flat(obs), float(robot_rewards.sum()), terminations[first], truncations[first], info

    def _flat(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return np.concatenate([obs[a] for a in self.agents])

    def _stack(self, infos: dict[str, dict[str, Any]]) -> dict[str, Any]:
        return {key: np.array([infos[a][key] for a in self.agents]) for key in infos[self.agents[0]]}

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


def register() -> None:
    """Register :data:`ENV_ID` with Gymnasium (once: a second call does nothing)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="swarm_env.gym_env:ParkingGymEnv")
