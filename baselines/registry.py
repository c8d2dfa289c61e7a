"""Controller names of ``swarm-eval`` and how to build each one.

Imports are lazy so that ``swarm-eval --controller greedy`` does not load cvxpy or torch.
"""

from __future__ import annotations

import importlib
import importlib.util
from pathlib import Path
from typing import Any

from baselines.base import Controller
from swarm_env.scenario import Scenario

#: name -> (module, class) of the reference controllers.
CONTROLLERS: dict[str, tuple[str, str]] = {
    "nominal": ("baselines.switching", "NominalMPC"),
    "robust": ("baselines.switching", "RobustMPC"),
    "stochastic": ("baselines.switching", "StochasticMPC"),
    "tube": ("baselines.tube", "TubeMPC"),
    "greedy": ("baselines.greedy", "GreedyController"),
}


def available_controllers() -> list[str]:
    """Names whose implementation is importable in this installation."""
    names = []
    for name, (module, _cls) in CONTROLLERS.items():
        if importlib.util.find_spec(module) is not None:
            names.append(name)
    return names


def controller_class(name: str) -> type[Controller]:
    """The class behind a controller name (``ppo:PATH`` excluded)."""
    if name not in CONTROLLERS:
        raise ValueError(
            f"controller: unknown controller {name!r}; expected one of {sorted(CONTROLLERS)}, 'ppo:PATH' or 'all'"
        )
    module, cls = CONTROLLERS[name]
    return getattr(importlib.import_module(module), cls)


def make_controller(name: str, scenario: Scenario | str | Path, **settings: Any) -> Controller:
    """Build controller ``name`` (or ``ppo:PATH`` for a trained policy) for ``scenario``.

    Raises:
        ValueError: an unknown name or an invalid setting.
    """
    if name.startswith("ppo:"):
        from train.policy import PPOController

        return PPOController(scenario, model=name.partition(":")[2], **settings)
    return controller_class(name)(scenario, **settings)
