"""swarm_env: collision-free parking of switched differential wheeled robots.

A PettingZoo ParallelEnv (:func:`parallel_env`) over the seed's switched robot model, the
scenario format and its validator (:func:`load_scenario`), and the pure vectorised model
functions the controllers share (:mod:`swarm_env.dynamics`, :mod:`swarm_env.geometry`).

The AEC env is ``swarm_env.parking_v0.env`` (PettingZoo's entry-module style); it is not
re-exported here, where the name ``env`` would hide the module :mod:`swarm_env.env` (the
documentation page: ``help(swarm_env.env.ParkingEnv)``).
"""

from swarm_env.dynamics import Disturbance
from swarm_env.parking_v0 import parallel_env, raw_env
from swarm_env.scenario import RobotModel, Scenario, builtin_scenarios, load_scenario, random_scenario

__all__ = [
    "parallel_env",
    "raw_env",
    "Disturbance",
    "RobotModel",
    "Scenario",
    "builtin_scenarios",
    "load_scenario",
    "random_scenario",
]

# Gymnasium's way: importing the package registers its env id (gymnasium.make("swarm_env/Parking-v0")).
__import__("swarm_env.gym_env").gym_env.register()
