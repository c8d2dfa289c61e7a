"""How a controller's commands reach the robots in ``swarm-eval``: the motion set, or a continuous reference.

- ``motions`` (the default): the controller picks one of the robot's finite motions per step and
  the evaluator steps the env with it (:func:`swarm_env.evaluation.sweep.run_task`).
- ``continuous``: a controller that computes continuous commands ``(v, omega)`` before choosing a
  motion (the navground peers, :mod:`baselines.peers`) has them applied as they are, through the
  exact unicycle, in a loop of its own that keeps the evaluator's radii, ``T``, goal tolerance,
  episode cap and disturbance draws: the reference of what the finite motion set costs.

A controller class offers the continuous reference by naming, in its class attribute
``continuous_reference``, a module with two module-level functions of an
:class:`~swarm_env.evaluation.sweep.EpisodeTask`: ``run_continuous_task(task)``, the task's
``swarm-eval-episode/1`` line (with ``"actuation": "continuous"`` and the key
:func:`continuous_key`), and ``continuous_episode(task)``, its ``(record, trajectory)`` for the
figures. So ``swarm-eval --actuation continuous`` writes its lines through the same sweep as any
other run (``--workers``, ``--ray``, ``--results``, ``--resume``), and the lines are those that
``swarm-peers`` records for the same episodes.
"""

from __future__ import annotations

import argparse
import importlib
import json
from pathlib import Path
from typing import Any

from swarm_env.evaluation.registry import controller_class, split_name
from swarm_env.evaluation.sweep import EpisodeTask
from swarm_env.scenario import Scenario

#: The values of ``--actuation``, the default first.
ACTUATIONS = ("motions", "continuous")
#: The ``actuation`` field of a continuous line and the last item of its key.
CONTINUOUS = "continuous"


def add_flag(parser: argparse.ArgumentParser) -> None:
    """``--actuation {motions,continuous}`` on ``parser``."""
    parser.add_argument(
        "--actuation",
        choices=ACTUATIONS,
        default=ACTUATIONS[0],
        help="motions: the controller's finite motions through the env; continuous: the commands of a navground "
        "peer (hl, hrvo, orca, social-force) applied as they are through the exact unicycle, the reference of what "
        "the motion set costs (default: %(default)s)",
    )


def continuous_key(task: EpisodeTask) -> str:
    """The identity of the continuous run of ``task`` in a results file (never a snapped line's)."""
    return json.dumps([*json.loads(task.key), CONTINUOUS], sort_keys=True)


def reference_module(name: str) -> Any:
    """The module of controller ``name``'s continuous reference.

    Raises:
        ValueError: a controller whose class names none (naming the controller and those that have one).
    """
    base, _ = split_name(name)
    module = getattr(controller_class(base), "continuous_reference", None)
    if module is None:
        raise ValueError(
            f"actuation: 'continuous' needs a controller that computes continuous commands "
            f"(the navground peers hl, hrvo, orca, social-force); {base!r} has none"
        )
    return importlib.import_module(module)


def check(actuation: str, names: list[str], wrapper: str | None) -> None:
    """The actuation can run every controller of ``names`` (behind ``wrapper``).

    Raises:
        ValueError: an unknown actuation, ``continuous`` with a wrapper (there are no motions to
            shield), or ``continuous`` for a controller without a continuous reference.
    """
    if actuation not in ACTUATIONS:
        raise ValueError(f"actuation: expected one of {list(ACTUATIONS)}, got {actuation!r}")
    if actuation != CONTINUOUS:
        return
    if wrapper is not None:
        raise ValueError(
            f"actuation: 'continuous' applies the commands as they are, with no motion for --{wrapper} to check; "
            f"leave out --{wrapper} or use --actuation motions"
        )
    for name in names:
        reference_module(name)


def run_continuous(task: EpisodeTask) -> dict[str, Any]:
    """The continuous reference's line of ``task`` (a module-level function: workers and Ray run it)."""
    return reference_module(task.controller).run_continuous_task(task)


def runner_and_key(actuation: str) -> dict[str, Any]:
    """The ``runner`` and ``key`` keywords of :func:`~swarm_env.evaluation.sweep.run_sweep` for ``actuation``."""
    return {"runner": run_continuous, "key": continuous_key} if actuation == CONTINUOUS else {}


def label(name: str, actuation: str) -> str:
    """A controller's name in the summary table: ``orca (continuous)`` for the reference."""
    return f"{name} ({CONTINUOUS})" if actuation == CONTINUOUS else name


def plot_continuous(task: EpisodeTask, scenario: Scenario, path: Path, title: str) -> None:
    """Rerun the continuous episode of ``task`` on its ``scenario`` (same seed, same bits) and draw it at ``path``."""
    from swarm_env.evaluation.plots import plot_episode
    from swarm_env.evaluation.runner import Episode

    record, trajectory = reference_module(task.controller).continuous_episode(task)
    plot_episode(Episode(record, trajectory), scenario, path, title=title)
