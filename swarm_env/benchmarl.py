"""The parking task for BenchMARL (extra ``benchmarl``), on the native TorchRL env.

:class:`ParkingTask` has one member per built-in scenario (entry-point group
``swarm_env.scenarios``, so an installed package's scenarios are members too), named by the
scenario in capitals; ``ParkingTask.THESIS.get_task()``
builds a :class:`ParkingTaskClass` from defaults held here (BenchMARL would otherwise look
for a YAML file in its own tree). Its environments are
:class:`swarm_env.torchrl.BatchedParkingEnv`, batched natively (BenchMARL's ``n_envs_per_worker``
is the batch size), with the flat float32 global state for centralised critics (MAPPO)::

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models import MlpConfig
    from swarm_env.benchmarl import ParkingTask

    Experiment(
        task=ParkingTask.THESIS.get_task(),  # or get_task({"scenario": "thesis", "max_steps": 500})
        algorithm_config=MappoConfig.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=0,
        config=ExperimentConfig.get_from_yaml(),
    ).run()

The config is ``{"scenario": NAME_OR_PATH}`` plus any keyword argument of
:func:`swarm_env.parking_v0.parallel_env` (``max_steps``, disturbance fields, task settings;
``action_mask=True`` hands each robot's allowed motions to BenchMARL's policies).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

from benchmarl.environments.common import Task, TaskClass
from torchrl.data import Composite
from torchrl.envs import EnvBase

from swarm_env.scenario import builtin_scenarios
from swarm_env.torchrl import GROUP, BatchedParkingEnv


class ParkingTaskClass(TaskClass):
    """A BenchMARL task over :class:`~swarm_env.torchrl.BatchedParkingEnv` (discrete motions only).

    Args:
        name: the :class:`ParkingTask` member's name.
        config: ``{"scenario": ...}`` and keyword overrides of the env.

    Raises:
        ValueError: a config without ``"scenario"``.
    """

    def __init__(self, name: str, config: dict[str, Any] | None) -> None:
        super().__init__(name, config)
        if "scenario" not in self.config:
            raise ValueError(f"config: missing 'scenario' (a built-in name or a path), got {self.config!r}")

    def get_env_fun(
        self, num_envs: int, continuous_actions: bool, seed: int | None, device: Any
    ) -> Callable[[], EnvBase]:
        """A constructor of the env with ``num_envs`` episodes in its batch.

        Raises:
            ValueError: ``continuous_actions`` is true (the motions are a finite set).
        """
        if continuous_actions:
            raise ValueError("continuous_actions: the parking task has discrete motions only, got True")
        config = copy.deepcopy(self.config)
        scenario = config.pop("scenario")
        return lambda: BatchedParkingEnv(scenario, num_envs=num_envs, seed=seed, device=device, **config)

    def supports_continuous_actions(self) -> bool:
        """Never: a robot applies one of a finite set of motions."""
        return False

    def supports_discrete_actions(self) -> bool:
        """Always."""
        return True

    def max_steps(self, env: EnvBase) -> int:
        """The episode length of the scenario (after overrides), used for evaluation rollouts."""
        return env.sim.max_steps

    def has_render(self, env: EnvBase) -> bool:
        """No: the batched env does not draw (the ParallelEnv does)."""
        return False

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        """One group of all robots, named as in the ParallelEnv."""
        return {GROUP: [f"robot_{i}" for i in range(env.n_robots)]}

    def observation_spec(self, env: EnvBase) -> Composite:
        """The per-robot observation, unbatched."""
        spec = env.full_observation_spec_unbatched.clone()
        del spec["state"]
        if "action_mask" in spec[GROUP].keys():
            del spec[GROUP, "action_mask"]
        return spec

    def info_spec(self, env: EnvBase) -> Composite | None:
        """None: the env puts no per-robot infos in its tensordicts."""
        return None

    def state_spec(self, env: EnvBase) -> Composite | None:
        """The flat float32 global state, unbatched, for centralised critics."""
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        """The motion index of each robot, unbatched."""
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        """The per-robot action mask, unbatched, when the config asks for ``action_mask=True``; else None."""
        spec = env.full_observation_spec_unbatched
        if "action_mask" not in spec[GROUP].keys():
            return None
        return Composite({GROUP: Composite(action_mask=spec[GROUP, "action_mask"].clone(), shape=spec[GROUP].shape)})

    @staticmethod
    def env_name() -> str:
        """The environment's name for BenchMARL."""
        return "swarm_env"


class _ParkingTasks(Task):
    """The behaviour of the members of :class:`ParkingTask` (an enum without members, to derive from)."""

    @staticmethod
    def associated_class() -> type[ParkingTaskClass]:
        """The task class of every member."""
        return ParkingTaskClass

    def default_config(self) -> dict[str, Any]:
        """The member's built-in scenario, with its own settings."""
        return {"scenario": _SCENARIOS[self.name]}

    def get_task(self, config: dict[str, Any] | None = None) -> ParkingTaskClass:
        """The task; ``config`` defaults to :meth:`default_config` (no YAML file involved)."""
        return self.associated_class()(name=self.name, config=self.default_config() if config is None else config)

    def get_from_yaml(self, path: str | None = None) -> ParkingTaskClass:
        """The task from a YAML file at ``path``; without one, from :meth:`default_config`."""
        if path is None:
            return self.get_task()
        return super().get_from_yaml(path)


#: Member name -> built-in scenario name.
_SCENARIOS = {name.upper(): name for name in builtin_scenarios()}

ParkingTask = _ParkingTasks("ParkingTask", [(member, ()) for member in _SCENARIOS], module=__name__)
ParkingTask.__doc__ = """The built-in scenarios of :mod:`swarm_env` as BenchMARL tasks: ``ParkingTask.THESIS``, ..."""
