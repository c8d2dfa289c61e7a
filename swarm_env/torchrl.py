"""A native TorchRL env over the batched simulator (extra ``torchrl``).

:class:`BatchedParkingEnv` is a TorchRL ``EnvBase`` of batch size ``[B]`` whose ``_step`` is
one call of :meth:`swarm_env.batched.BatchedParking.step` on all ``B`` episodes, with the
arrays handed to torch without copies; it sidesteps the per-episode dicts of the PettingZoo
path (``PettingZooWrapper`` over :class:`swarm_env.env.ParkingEnv`), which steps one episode
at a time. Trajectories are the numpy simulator's bits for the same seeds.

Keys (one agent group, ``"robot"``, TorchRL's multi-agent convention):

| key | shape | dtype | meaning |
|---|---|---|---|
| ``("robot", "observation")`` | ``(B, N, obs_dim)`` | float32 | per-robot observation (``ParkingEnv``) |
| ``("robot", "action")`` | ``(B, N)`` | int64 | motion index, ``Categorical(M)`` |
| ``("robot", "reward")`` | ``(B, N, 1)`` | float32 | each robot's reward |
| ``"state"`` | ``(B, 6 N)`` | float32 | the global state of :meth:`swarm_env.env.ParkingEnv.state` |
| ``"done"``, ``"terminated"``, ``"truncated"`` | ``(B, 1)`` | bool | the team's episode end |

With ``action_mask=True`` (the env argument of SPEC section 10) the observation also holds
``("robot", "action_mask")``, ``(B, N, M)`` bool: the motions allowed at the observed poses
(:mod:`swarm_env.masks`). The masks are advisory, as in the ParallelEnv: the simulator steps
any motion, and the action spec's own random sampling ignores them.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from swarm_env.batched import BatchedParking
from swarm_env.scenario import Scenario
from swarm_env.task import state_space

#: The agent group of every per-robot key.
GROUP = "robot"


class BatchedParkingEnv(EnvBase):
    """``B`` parking episodes as one TorchRL env of batch size ``[B]``.

    Auto-reset: the simulator restarts an episode within the step that ends it (its
    same-step mode); this env returns the ended episode's last observation and state under
    ``"next"``, as TorchRL expects, and hands out the new episode's first ones at the
    ``reset`` that TorchRL's ``step_and_maybe_reset`` (collectors, ``rollout(...,
    break_when_any_done=False)``) then asks for, without touching the simulator again. A new
    episode continues its episode generator, as in :class:`~swarm_env.batched.BatchedParking`.

    Seeding: ``seed=s`` (or ``set_seed(s)``) seeds episode ``b`` with ``s + b`` at the next
    full reset; without a seed each episode draws fresh entropy.

    Args:
        scenario: a built-in name, a path, a ``random:...`` name or a :class:`Scenario`.
        num_envs: ``B``.
        seed: first episode seed, or ``None``.
        device: where the tensors live; the simulation itself runs in numpy on the CPU.
        **overrides: the keyword arguments of :func:`swarm_env.parking_v0.parallel_env`
            (``max_steps``, disturbance fields, task settings).

    Raises:
        ValueError: a bad ``num_envs``, ``seed`` or override, naming it.
    """

    batch_locked = True

    def __init__(
        self,
        scenario: str | Scenario = "thesis",
        num_envs: int = 1,
        seed: int | None = None,
        device: str | torch.device = "cpu",
        **overrides: Any,
    ) -> None:
        sim = BatchedParking(scenario, num_envs, autoreset=True, **overrides)
        super().__init__(device=device, batch_size=torch.Size([sim.num_envs]))
        self.sim = sim
        self.scenario = sim.scenario
        self.n_robots = sim.n_robots
        self._on_cpu = self.device.type == "cpu"
        self._robot_shape = torch.Size([sim.num_envs, sim.n_robots])
        self._seed: int | None = None
        # Slots that ended at the last step: the simulator has already restarted them.
        self._restarted = np.zeros(sim.num_envs, dtype=bool)
        self._current_obs: np.ndarray | None = None
        self._current_mask: np.ndarray | None = None
        self._masked = sim.task.masker is not None
        self._build_specs()
        if seed is not None:
            self.set_seed(seed)

    def _build_specs(self) -> None:
        """Specs from the simulator's finite observation and state bounds."""
        sim, batch, robots = self.sim, self.batch_size, self._robot_shape
        obs_space = sim.observation_space
        state = state_space(self.scenario)
        state_shape = batch + state.shape
        n_motions = self.scenario.robot.n_motions
        group = {
            "observation": Bounded(
                low=torch.from_numpy(obs_space.low.copy()),
                high=torch.from_numpy(obs_space.high.copy()),
                shape=obs_space.shape,
                dtype=torch.float32,
                device=self.device,
            )
        }
        if self._masked:
            group["action_mask"] = Categorical(2, shape=robots + (n_motions,), dtype=torch.bool, device=self.device)
        self.full_observation_spec = Composite(
            {
                GROUP: Composite(group, shape=robots),
                "state": Bounded(
                    low=torch.from_numpy(np.broadcast_to(state.low, state_shape).copy()),
                    high=torch.from_numpy(np.broadcast_to(state.high, state_shape).copy()),
                    shape=state_shape,
                    dtype=torch.float32,
                    device=self.device,
                ),
            },
            shape=batch,
        )
        self.full_action_spec = Composite(
            {GROUP: Composite(action=Categorical(n_motions, shape=robots, dtype=torch.int64), shape=robots)},
            shape=batch,
        )
        self.full_reward_spec = Composite(
            {GROUP: Composite(reward=Unbounded(shape=robots + (1,), dtype=torch.float32), shape=robots)},
            shape=batch,
        )
        flag = Categorical(2, shape=batch + (1,), dtype=torch.bool)
        self.full_done_spec = Composite(done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(), shape=batch)

    def _tensor(self, array: np.ndarray) -> torch.Tensor:
        """``array`` as a tensor on the env's device (no copy on the CPU)."""
        tensor = torch.from_numpy(array)
        return tensor if self._on_cpu else tensor.to(self.device)

    def _output(
        self, obs: np.ndarray, mask: np.ndarray | None, state: np.ndarray, flags: tuple[np.ndarray, ...], rewards: Any
    ) -> TensorDict:
        """The tensordict of one step or reset; ``flags`` = (done, terminated, truncated), ``(B,)`` each."""
        robot = {"observation": self._tensor(obs)}
        if mask is not None:
            robot["action_mask"] = self._tensor(mask.view(np.bool_))  # int8 0 / 1: the same bytes
        if rewards is not None:
            robot["reward"] = self._tensor(rewards.astype(np.float32)[..., None])
        done, terminated, truncated = (self._tensor(f[:, None]) for f in flags)
        return TensorDict(
            {
                GROUP: TensorDict(robot, batch_size=self._robot_shape, device=self.device),
                "state": self._tensor(state),
                "done": done,
                "terminated": terminated,
                "truncated": truncated,
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        """Start episodes: all of them, or hand out those the simulator restarted at their end.

        Raises:
            ValueError: a partial ``"_reset"`` asking for running (not ended) episodes; the
                simulator restarts only all episodes or those that end.
        """
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is not None:
            asked = mask.reshape(-1).cpu().numpy()
            running = asked & ~self._restarted
            if not running.any() and self._current_obs is not None:
                self._restarted = self._restarted & ~asked  # not in place: step tensors view `done`
                state = self.sim.task.state(self.sim.poses)
                return self._output(self._current_obs, self._current_mask, state, self._no_end(), None)
            if not asked.all():
                raise ValueError(
                    f"_reset: episodes {np.flatnonzero(running).tolist()} are running; a partial reset can only "
                    "restart episodes that ended (reset all of them instead)"
                )
        obs, info = self.sim.reset(seed=self._seed)
        self._seed = None
        self._restarted[:] = False
        self._current_obs, self._current_mask = obs, info.get("action_mask")
        return self._output(obs, self._current_mask, self.sim.task.state(self.sim.poses), self._no_end(), None)

    def _no_end(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        flag = np.zeros(self.sim.num_envs, dtype=bool)
        return flag, flag, flag

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        """One step of every episode; ended ones are restarted by the simulator (see the class docstring)."""
        action = tensordict.get((GROUP, "action"))
        actions = action.numpy() if self._on_cpu else action.cpu().numpy()
        obs, rewards, terminated, truncated, info = self.sim.step(actions)
        mask = self._current_mask = info.get("action_mask")
        self._current_obs = obs
        done = terminated | truncated
        # The state (and masks) of the poses the step reached, before any restart (info["pose"]).
        state = self.sim.task.state(info["pose"])
        self._restarted = done.copy()  # the step's done tensor views `done`
        if np.count_nonzero(done):
            obs = np.where(done[:, None, None], info["final_obs"], obs)
            if mask is not None:
                mask = np.where(done[:, None, None], self.sim.task.masker(info["pose"]), mask)
        return self._output(obs, mask, state, (done, terminated, truncated), rewards)

    def _set_seed(self, seed: int | None) -> None:
        """Seed episode ``b`` with ``seed + b`` at the next full reset.

        Raises:
            ValueError: ``seed`` not ``None`` nor a non-negative integer.
        """
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"seed: expected None or a non-negative integer, got {seed!r}")
        self._seed = None if seed is None else int(seed)
