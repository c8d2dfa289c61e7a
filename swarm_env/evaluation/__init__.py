"""The evaluation harness every policy goes through (SPEC section 6).

- :mod:`~swarm_env.evaluation.controller`: the controller interface (:class:`Controller`,
  :class:`Plan`), its statistics and the safe fallback.
- :mod:`~swarm_env.evaluation.registry`: controllers by name, from entry points of the group
  ``swarm_env.controllers``; it knows no controller itself.
- :mod:`~swarm_env.evaluation.runner`: the closed-loop runner, metrics and the swarm-eval/1 JSON.
- :mod:`~swarm_env.evaluation.plots`: figures and animations of episodes.
- :mod:`~swarm_env.evaluation.flags`: command-line flags from settings dataclasses.
- :mod:`~swarm_env.evaluation.cli`: the ``swarm-eval`` command.
"""

from swarm_env.evaluation.controller import Controller, ControllerStats, Plan
from swarm_env.evaluation.registry import controller_names, make_controller
from swarm_env.evaluation.runner import evaluate, run_episode

__all__ = ["Controller", "ControllerStats", "Plan", "controller_names", "evaluate", "make_controller", "run_episode"]
