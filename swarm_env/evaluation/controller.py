"""The controller interface every reference policy follows (SPEC section 5).

``Ctrl(scenario, **settings)``; ``reset()``; ``act(poses) -> {agent: motion}``;
``plan(poses) -> Plan``; ``stats``. :meth:`Controller.act` wraps :meth:`Controller.plan`
with timing and the safe fallback: when the plan fails, is infeasible or raises, every robot
spins (motion 0, never displaced under multiplicative disturbances), the fallback is counted
and the episode goes on.

What a controller adds to the evaluation travels in :attr:`Plan.info` under two names the
runner reads: ``"metrics"`` (name -> :class:`Metric`, reduced over the episode into its JSON
record) and ``"overlays"`` (name -> value, keyword arguments of
:func:`swarm_env.render.draw_scene` that the episode figures draw at that step).
"""

from __future__ import annotations

import dataclasses
import time
from abc import ABC, abstractmethod
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from swarm_env.scenario import SAFE_MOTION, Scenario, load_scenario

#: Statuses for which the plan's first motions are applied.
APPLIED_STATUSES = ("optimal", "node_limit", "time_limit", "feasible")
#: How :class:`Metric` values of the steps become the episode's number.
REDUCTIONS = ("sum", "max", "min", "last", "rate")


@dataclass(frozen=True)
class Metric:
    """One step's value of a number a controller reports (``Plan.info["metrics"][name]``).

    The runner reduces the values of the steps that report the name into the episode record's
    field ``name``; an episode where no step reports it has no such field.

    Attributes:
        value: this step's value.
        reduce: ``"sum"``, ``"max"``, ``"min"``, ``"last"`` (the latest step's value) or
            ``"rate"`` (the sum over the episode's robot-steps, ``N`` times its steps: a share
            when the value counts robots).
        digits: decimals the record keeps; ``None``: the value as it is (a count).
    """

    value: float
    reduce: str = "last"
    digits: int | None = 4

    def __post_init__(self) -> None:
        if self.reduce not in REDUCTIONS:
            raise ValueError(f"reduce: expected one of {REDUCTIONS}, got {self.reduce!r}")
        if self.digits is not None and (not isinstance(self.digits, int) or self.digits < 0):
            raise ValueError(f"digits: expected a non-negative integer or None, got {self.digits!r}")


@dataclass
class Plan:
    """Result of one control step.

    Attributes:
        motions: ``(N, N_p)`` switching sequences, the motion index ``sigma_i(k)`` of each robot
            and step (``(N, 1)``: the first motions only, from a controller without a horizon).
            SPEC section 5 calls this ``modes``; :attr:`modes` reads the same array.
        cost: objective value of the plan (``nan`` when there is none).
        status: ``"optimal"``, ``"node_limit"`` (best found within the node budget), ``"time_limit"`` (best found
            before the wall-clock guard), ``"feasible"``,
            ``"infeasible"``, ``"error"`` or ``"fallback"``.
        predicted: ``(N, N_p + 1, 3)`` predicted poses of the plan, for plots (optional).
        info: controller-specific extras; the runner reads ``"metrics"`` (name ->
            :class:`Metric`) and ``"overlays"`` (name -> a keyword argument of
            :func:`swarm_env.render.draw_scene`), the rest is the controller's own.
    """

    motions: np.ndarray
    cost: float
    status: str
    predicted: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def modes(self) -> np.ndarray:
        """The switching sequences under SPEC section 5's name (same array as :attr:`motions`)."""
        return self.motions

    @classmethod
    def fallback(cls, n_robots: int, horizon: int = 1, status: str = "fallback", **info: Any) -> Plan:
        """The safe plan: every robot spins for the whole horizon."""
        return cls(np.full((n_robots, max(horizon, 1)), SAFE_MOTION, dtype=np.int64), float("nan"), status, info=info)


@dataclass
class ControllerStats:
    """What a controller did over an episode: solve times (ms), statuses and fallbacks."""

    solve_times_ms: list[float] = field(default_factory=list)
    statuses: Counter = field(default_factory=Counter)
    fallbacks: int = 0
    errors: list[str] = field(default_factory=list)

    def record(self, plan: Plan, elapsed_ms: float) -> None:
        self.solve_times_ms.append(elapsed_ms)
        self.statuses[plan.status] += 1
        if plan.status not in APPLIED_STATUSES:
            self.fallbacks += 1

    def solve_time_summary(self) -> dict[str, float | None]:
        """Median, 95th percentile and maximum solve time per control step (ms)."""
        if not self.solve_times_ms:
            return {"median": None, "p95": None, "max": None}
        t = np.asarray(self.solve_times_ms)
        return {
            "median": float(np.median(t)),
            "p95": float(np.percentile(t, 95)),
            "max": float(t.max()),
        }


def build_settings(cls: type, controller: str, scenario: Scenario, overrides: dict[str, Any]) -> Any:
    """Settings dataclass ``cls`` from ``[controllers.<controller>]`` updated by ``overrides``.

    ``None`` values in ``overrides`` mean "not given" (CLI flags left unset).

    Raises:
        ValueError: an unknown setting (naming it, the controller and the valid names) or a
            value the dataclass rejects.
    """
    names = {f.name for f in dataclasses.fields(cls)}
    merged = scenario.controller_settings(controller)
    merged.update({k: v for k, v in overrides.items() if v is not None})
    for key in merged:
        if key not in names:
            expected = f"expected one of {sorted(names)}" if names else f"{controller} has no settings"
            raise ValueError(f"{controller}: unknown setting {key!r}; {expected}")
    return cls(**merged)


class Controller(ABC):
    """Base class of the reference policies: scenario, agents, stats and the safe fallback."""

    #: Name used by ``swarm-eval --controller`` and in the JSON.
    name: str = "controller"
    #: The frozen settings dataclass of the controller (what ``swarm-eval`` flags may set).
    settings_class: ClassVar[type]
    #: Keyword that receives the text after ``NAME:`` in ``--controller NAME:VALUE`` (``None``:
    #: the controller takes no argument). ``ppo`` sets ``"model"``: ``ppo:PATH``.
    argument: ClassVar[str | None] = None
    #: Faces ``n`` of the polytopes (10) whose violations the evaluator counts
    #: (``constraint_violation_rate``); a controller with polytopes of its own sets its ``n``.
    faces: int = 8

    def __init__(self, scenario: Scenario | str | Path) -> None:
        self.scenario = load_scenario(scenario)
        self.agents = [f"robot_{i}" for i in range(self.scenario.n_robots)]
        self.stats = ControllerStats()
        self.last_plan: Plan | None = None

    @property
    def settings_dict(self) -> dict[str, Any]:
        """The controller's settings as plain data, for the evaluator's JSON."""
        settings = getattr(self, "settings", None)
        return dataclasses.asdict(settings) if dataclasses.is_dataclass(settings) else {}

    def reset(self) -> None:
        """Forget the episode: statistics and any warm start."""
        self.stats = ControllerStats()
        self.last_plan = None

    def seed(self, seed: int) -> None:  # noqa: B027 - an optional hook, a no-op unless overridden
        """Seed the controller's own randomness for an episode (the runner passes the episode's seed).

        Called after :meth:`reset`. Deterministic controllers ignore it; a stochastic policy
        draws from a generator seeded here, so an episode is reproducible in any worker.
        """

    @abstractmethod
    def plan(self, poses: np.ndarray) -> Plan:
        """Solve the control problem at ``poses`` (``(N, 3)`` ``(x, y, theta)``, as ``env.poses``)."""

    def act(self, poses: np.ndarray) -> dict[str, int]:
        """Motion of each robot for this step, never raising: failures spin and are counted."""
        poses = np.asarray(poses, dtype=np.float64)
        start = time.perf_counter()
        try:
            plan = self.plan(poses)
        except Exception as err:  # noqa: BLE001 - a failed solve must not end the episode
            self.stats.errors.append(f"{type(err).__name__}: {err}")
            plan = Plan.fallback(len(poses), status="error")
        elapsed_ms = (time.perf_counter() - start) * 1e3
        self.stats.record(plan, elapsed_ms)
        if plan.status not in APPLIED_STATUSES:
            plan = dataclasses.replace(plan, motions=np.full_like(plan.motions, SAFE_MOTION))
        self.last_plan = plan
        return {agent: int(plan.motions[i, 0]) for i, agent in enumerate(self.agents)}
