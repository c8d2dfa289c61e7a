"""Reference controllers for swarm_env: the seed's four switching MPCs, the baselines beyond it, the shield.

``from baselines import NominalMPC, RobustMPC, StochasticMPC, TubeMPC, CBFController, ...``;
each controller is built as ``Ctrl(scenario, **settings)`` and follows
:class:`swarm_env.evaluation.controller.Controller`; :class:`ShieldedController` wraps any of
them. The switching engine underneath is public: :class:`SwitchingProblem` (the program's
tables) and :func:`solve` (its exact joint optimum). Names load lazily, so importing the package
does not import cvxpy.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "CBFController": "baselines.cbf",
    "DistributedMPC": "baselines.distributed",
    "GeodesicGuide": "baselines.guide",
    "GreedyController": "baselines.greedy",
    "NominalMPC": "baselines.mpc",
    "RandomController": "baselines.random_policy",
    "RobustMPC": "baselines.mpc",
    "Shield": "baselines.shield",
    "ShieldedController": "baselines.shield",
    "StochasticMPC": "baselines.mpc",
    "Strategies": "baselines.strategies",
    "SwitchingMPC": "baselines.mpc",
    "SwitchingProblem": "baselines.problem",
    "TubeMPC": "baselines.tube",
    "reachable_set": "baselines.reachable",
    "solve": "baselines.search",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'baselines' has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)
