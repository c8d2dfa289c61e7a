"""Parking of switched differential wheeled robots, version 0 (PettingZoo entry module).

``parallel_env`` is the :class:`~swarm_env.env.ParkingEnv` ParallelEnv; ``raw_env`` and
``env`` are its AEC versions (``env`` with PettingZoo's usual wrappers). The documentation
page is the docstring of :class:`swarm_env.env.ParkingEnv`.
"""

from swarm_env.env import ParkingEnv, env, parallel_env, raw_env

__all__ = ["ParkingEnv", "env", "parallel_env", "raw_env"]
