"""Reference controllers for swarm_env: the seed's four switching MPCs, the greedy law, the evaluator.

``from baselines import NominalMPC, RobustMPC, StochasticMPC, TubeMPC, GreedyController``;
each is built as ``Ctrl(scenario, **settings)`` and follows :class:`swarm_env.evaluation.controller.Controller`.
Names load lazily, so importing the package does not import cvxpy.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "GreedyController": "baselines.greedy",
    "NominalMPC": "baselines.switching",
    "RobustMPC": "baselines.switching",
    "StochasticMPC": "baselines.switching",
    "TubeMPC": "baselines.tube",
    "reachable_set": "baselines.reachable",
    "GeodesicGuide": "baselines.guide",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'baselines' has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)
