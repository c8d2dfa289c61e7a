"""The evaluation harness every policy goes through (SPEC section 6).

- :mod:`~swarm_env.evaluation.controller`: the controller interface (:class:`Controller`,
  :class:`Plan`), its statistics and the safe fallback.
- :mod:`~swarm_env.evaluation.registry`: controllers by name, from entry points of the group
  ``swarm_env.controllers``; it knows no controller itself.
  A scenario's ``[controllers.NAME]`` tables are checked there, where controllers are built.
- :mod:`~swarm_env.evaluation.runner`: the closed-loop runner and the per-episode metrics.
- :mod:`~swarm_env.evaluation.sweep`: the grid controllers x scenarios x seeds, serially, in a
  process pool or on Ray, one JSON line per episode (``--results``, ``--resume``).
- :mod:`~swarm_env.evaluation.report`: from episode lines to the swarm-eval/1 JSON and the tables.
- :mod:`~swarm_env.evaluation.stats`: Wilson intervals for rates, bootstrap intervals for medians.
- :mod:`~swarm_env.evaluation.plots`: figures and animations of episodes.
- :mod:`~swarm_env.evaluation.flags`: command-line flags from settings dataclasses.
- :mod:`~swarm_env.evaluation.cli`: the ``swarm-eval`` command.
"""

from swarm_env.evaluation.controller import Controller, ControllerStats, Plan
from swarm_env.evaluation.registry import controller_names, make_controller
from swarm_env.evaluation.runner import evaluate, run_episode

__all__ = ["Controller", "ControllerStats", "Plan", "controller_names", "evaluate", "make_controller", "run_episode"]
