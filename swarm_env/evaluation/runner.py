"""The closed-loop runner and the metrics of SPEC section 6.

One runner for every policy: a controller (any :class:`swarm_env.evaluation.controller.Controller`, the trained
PPO policy included) is stepped against the PettingZoo env, which owns the dynamics, the
disturbances and the collision check. The runner only measures: clearances with
:mod:`swarm_env.geometry`, solve times and fallbacks from the controller's stats, and the
metrics a controller reports by name in its plans (:class:`~swarm_env.evaluation.controller.Metric`).

A step where the controller fails, by raising or by returning motions the env cannot apply (not
an ``(N, N_p)`` integer array, a motion out of ``[0, M)``, NaN), is a failed step: every robot
spins for it, the fallback is counted, and the record's ``"failures"`` says at which steps and
why (:func:`run_episode`). The episode and the sweep go on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from swarm_env.evaluation.controller import APPLIED_STATUSES, Controller, Metric, Plan
from swarm_env.evaluation.report import build_result, round_or_none
from swarm_env.geometry import face_normals, polytope_margin
from swarm_env.parking_v0 import parallel_env
from swarm_env.scenario import SAFE_MOTION, Scenario
from swarm_env.swept import StepMotion, swept_min_clearances
from swarm_env.validation import check_int


@dataclass
class Episode:
    """One closed-loop run: the JSON record plus what the figures need.

    Attributes:
        record: the episode's JSON record (SPEC section 6), the controller's metrics included.
        trajectory: ``(T + 1, N, 3)`` poses.
        overlays: per step, what the controller's plan asked the figures to draw
            (``Plan.info["overlays"]``: keyword arguments of :func:`swarm_env.render.draw_scene`).
        last_plan: the controller's plan of the last step.
    """

    record: dict[str, Any]
    trajectory: np.ndarray
    overlays: list[dict[str, Any]] = field(default_factory=list)
    last_plan: Plan | None = None


def constraint_violations(positions: np.ndarray, scenario: Scenario, faces: int) -> np.ndarray:
    """Per robot: does its true position violate a polytope constraint of eq. (10)?

    Obstacles use ``rho = R_obs + R_rob``, robot pairs ``rho = 2 R_rob`` around the other
    robot (both orders). This is the event whose probability the chance constraint (17)
    bounds by ``epsilon``.

    Args:
        positions: ``(N, 2)`` robot positions.
        scenario: the scenario (radii, obstacles).
        faces: number of polytope faces.

    Returns:
        ``(N,)`` booleans.
    """
    normals = face_normals(faces)
    r_rob = scenario.robot.radius
    violated = np.zeros(len(positions), dtype=bool)
    if scenario.n_obstacles:
        margins = polytope_margin(
            positions[:, None, :], scenario.obstacle_centers[None], scenario.obstacle_radii[None] + r_rob, normals
        )
        violated |= (margins < 0).any(axis=1)
    if len(positions) > 1:
        pair = polytope_margin(positions[:, None, :], positions[None, :, :], 2 * r_rob, normals)
        np.fill_diagonal(pair, np.inf)
        violated |= (pair < 0).any(axis=1)
    return violated


#: Failed steps an episode record lists in ``failures["steps"]`` (``failures["count"]`` counts them all).
FAILURES_LISTED = 10
#: Characters of a failure's reason kept in the record (an exception's message may hold whole arrays).
REASON_LENGTH = 200


def plan_problem(plan: Plan, n_robots: int, n_motions: int) -> str | None:
    """Why the env cannot apply a plan's first motions, or ``None`` when it can.

    A plan whose status says its motions are applied (``APPLIED_STATUSES``) must hold an
    ``(N, N_p)`` integer array whose first column lies in ``[0, n_motions)``: NaN and fractional
    motions are not motions. A plan of another status is never applied (every robot spins).

    Args:
        plan: a controller's plan of one step.
        n_robots: ``N``.
        n_motions: ``M``.
    """
    if plan.status not in APPLIED_STATUSES:
        return None
    motions = np.asarray(plan.motions)
    if motions.dtype.kind not in "iu":
        flat = motions.ravel()
        if motions.dtype.kind in "fc" and flat.size:  # a NaN first: the value that names the fault
            nan = np.flatnonzero(np.isnan(flat))
            example = f", such as {flat[nan[0] if nan.size else 0].item()!r}"
        else:
            example = ""
        return f"motions: expected integer motion indices, got dtype {motions.dtype}{example}"
    if motions.ndim != 2 or motions.shape[0] != n_robots or motions.shape[1] < 1:
        return f"motions: expected shape ({n_robots}, N_p), got {motions.shape}"
    outside = np.flatnonzero((motions[:, 0] < 0) | (motions[:, 0] >= n_motions))
    if outside.size:
        i = int(outside[0])
        return f"motions: robot {i}: motion {int(motions[i, 0])} is not in [0, {n_motions})"
    return None


def actions_problem(actions: Any, agents: list[str], n_motions: int) -> str | None:
    """Why ``actions`` (from :meth:`Controller.act`) is not ``{agent: motion}`` over ``agents``; ``None``: it is."""
    if not isinstance(actions, dict) or set(actions) != set(agents):
        return f"actions: expected {{agent: motion}} over {agents[0]} .. {agents[-1]}, got {_clip(repr(actions))}"
    for agent, value in actions.items():
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value < n_motions:
            return f"actions[{agent!r}]: motion {value!r} is not an integer in [0, {n_motions})"
    return None


def _clip(text: str) -> str:
    """``text`` on one line, at most :data:`REASON_LENGTH` characters."""
    text = " ".join(text.split())
    return text if len(text) <= REASON_LENGTH else text[: REASON_LENGTH - 3] + "..."


def _step_actions(controller: Controller, poses: np.ndarray) -> tuple[dict[str, int], Plan | None, str | None]:
    """The controller's motions for one step, its plan, and why the step failed (``None``: it did not).

    A failed step spins every robot. A plan that raised inside :meth:`Controller.act` is
    already counted there (status ``"error"``, a fallback); a motion the env cannot apply is
    counted here the same way, so ``statuses`` and ``fallbacks`` say what was applied.
    """
    stats, before = controller.stats, controller.last_plan
    errors = len(stats.errors)
    try:
        actions: Any = controller.act(poses)
        raised = None
    except Exception as err:  # noqa: BLE001 - a failed step must not end the episode or the sweep
        actions, raised = None, f"{type(err).__name__}: {err}"
    plan = controller.last_plan if controller.last_plan is not before else None
    n_motions = controller.scenario.robot.n_motions
    problem = None if plan is None else plan_problem(plan, len(controller.agents), n_motions)
    problem = problem or actions_problem(actions, controller.agents, n_motions)
    if problem is None and raised is None:
        reason = stats.errors[-1] if len(stats.errors) > errors else None  # the plan raised; act spun
        return actions, controller.last_plan, None if reason is None else _clip(reason)
    reason = _clip(problem or raised or "")
    stats.errors.append(reason)
    if plan is not None and stats.statuses[plan.status] > 0:  # act counted it as applied
        stats.statuses[plan.status] -= 1
        if not stats.statuses[plan.status]:
            del stats.statuses[plan.status]
    stats.statuses["error"] += 1
    stats.fallbacks += 1
    spin = Plan.fallback(len(controller.agents), status="error")
    return {agent: SAFE_MOTION for agent in controller.agents}, spin, reason


class _Meter:
    """Accumulates an episode's measurements step by step: clearances, collisions, the controller's metrics."""

    def __init__(self, scenario: Scenario, faces: int) -> None:
        self.scenario = scenario
        self.faces = faces
        self.min_robot = self.min_obstacle = np.inf
        self.collisions = self.violations = self.robot_steps = 0
        self.metrics: dict[str, tuple[Metric, float]] = {}  # name -> (its latest step's metric, reduced value)
        self.overlays: list[dict[str, Any]] = []

    def plan(self, plan: Plan | None) -> None:
        """What the step's plan hands the evaluation in its ``info``: metrics and overlays."""
        info = {} if plan is None else plan.info
        for name, metric in info.get("metrics", {}).items():
            if not isinstance(metric, Metric):
                raise ValueError(f"metrics: {name!r}: expected a Metric, got {type(metric).__name__}")
            seen = self.metrics.get(name)
            self.metrics[name] = (metric, metric.value if seen is None else _reduce(metric, seen[1]))
        overlays = info.get("overlays", {})
        self.overlays.append({k: np.array(v) if isinstance(v, np.ndarray) else v for k, v in overlays.items()})

    def step(self, before: np.ndarray, poses: np.ndarray, motions: np.ndarray, collided: bool) -> None:
        """One step from ``before`` to ``poses`` ``(N, 3)`` under ``motions`` ``(N,)``; ``collided``: the env's flag."""
        sc = self.scenario
        robot_clear, obstacle_clear = swept_min_clearances(
            StepMotion(before, sc.robot.v[motions], sc.robot.omega[motions]),
            poses[:, :2],
            sc.dt,
            sc.obstacle_centers,
            sc.obstacle_radii,
            sc.robot.radius,
        )
        self.min_robot = min(self.min_robot, float(robot_clear.min()))
        self.min_obstacle = min(self.min_obstacle, float(obstacle_clear.min()))
        self.collisions += collided
        self.violations += int(constraint_violations(poses[:, :2], sc, self.faces).sum())
        self.robot_steps += sc.n_robots

    def metric_fields(self) -> dict[str, Any]:
        """The controller's metrics as record fields, in the order they were first reported."""
        fields: dict[str, Any] = {}
        for name, (metric, value) in self.metrics.items():
            if metric.reduce == "rate":
                value = value / max(self.robot_steps, 1)
            fields[name] = value if metric.digits is None else round_or_none(value, metric.digits)
        return fields


def _reduce(metric: Metric, so_far: float) -> float:
    """``so_far`` (the steps before) combined with this step's ``metric``."""
    if metric.reduce in ("sum", "rate"):
        return so_far + metric.value
    if metric.reduce == "max":
        return max(so_far, metric.value)
    if metric.reduce == "min":
        return min(so_far, metric.value)
    return metric.value


def run_episode(
    controller: Controller,
    scenario: Scenario,
    seed: int,
    max_steps: int | None = None,
) -> Episode:
    """Run ``controller`` in closed loop on ``scenario`` until all robots park or time runs out.

    Collisions do not end the episode (``collision="continue"``): they are counted, so that a
    controller's clearances and parking can be reported over the whole run. What a controller
    adds comes through its :class:`Plan`'s ``info``: ``"metrics"`` (reduced into the record by
    name, after the common fields) and ``"overlays"`` (kept per step for the figures).
    Constraint violations are counted against the controller's :attr:`Controller.faces`.

    A failed step (the controller raised, or returned motions the env cannot apply:
    :func:`plan_problem`, :func:`actions_problem`) spins every robot and the episode goes on; the record then holds
    ``"failures": {"count": n, "steps": [{"step": k, "reason": "..."}, ...]}`` (``k`` counts
    the steps before it; the first :data:`FAILURES_LISTED` listed). A record without failures
    has no such field, so the lines of episodes that never failed read as they always did.

    Args:
        controller: the policy; it is reset first.
        scenario: the task, with the disturbance to simulate.
        seed: seeds the env's disturbance generator.
        max_steps: overrides ``scenario.max_steps`` when given.
    """
    env = parallel_env(scenario, collision="continue", max_steps=scenario.max_steps if max_steps is None else max_steps)
    env.reset(seed=seed)
    controller.reset()
    controller.seed(seed)
    meter = _Meter(scenario, controller.faces)
    poses = env.poses
    trajectory = [poses]
    parked = np.zeros(scenario.n_robots, dtype=bool)
    failures: list[dict[str, Any]] = []
    while env.agents:
        actions, plan, reason = _step_actions(controller, poses)
        if reason is not None:
            failures.append({"step": len(trajectory) - 1, "reason": reason})
        meter.plan(plan)
        _, _, _, _, infos = env.step(actions)
        before, poses = poses, env.poses
        trajectory.append(poses)
        motions = np.array([actions[a] for a in controller.agents])
        meter.step(before, poses, motions, any(infos[a]["collided"] for a in controller.agents))
        parked = np.array([infos[a]["parked"] for a in controller.agents])
    record = _record(controller, seed, meter, poses, len(trajectory) - 1, bool(parked.all()))
    if failures:
        record = _with_failures(record, failures)
    return Episode(
        record=record,
        trajectory=np.stack(trajectory),
        overlays=meter.overlays,
        last_plan=controller.last_plan,
    )


def _record(
    controller: Controller, seed: int, meter: _Meter, poses: np.ndarray, steps: int, all_parked: bool
) -> dict[str, Any]:
    """The JSON record of one episode (SPEC section 6)."""
    final_distance = np.linalg.norm(poses[:, :2] - meter.scenario.goals, axis=1)
    stats = controller.stats
    record: dict[str, Any] = {
        "seed": seed,
        "success": all_parked and meter.collisions == 0,
        "steps": steps,
        "parked_step": steps if all_parked else None,
        "final_distance": [round(float(d), 4) for d in final_distance],
        "collisions": meter.collisions,
        "min_robot_clearance": round_or_none(meter.min_robot),
        "min_obstacle_clearance": round_or_none(meter.min_obstacle),
        "fallbacks": stats.fallbacks,
        "solve_time_ms": {k: round_or_none(v, 3) for k, v in stats.solve_time_summary().items()},
        "statuses": dict(stats.statuses),
        "constraint_violation_rate": round_or_none(meter.violations / max(meter.robot_steps, 1), 5),
    }
    if stats.errors:
        record["errors"] = sorted({_clip(error) for error in stats.errors})[:5]
    record["step_solve_ms"] = [round(t, 4) for t in stats.solve_times_ms]
    for name, value in meter.metric_fields().items():
        if name in record:
            raise ValueError(f"metrics: {name!r} is a field of every record; a controller's metric needs its own name")
        record[name] = value
    return record


def _with_failures(record: dict[str, Any], failures: list[dict[str, Any]]) -> dict[str, Any]:
    """``record`` with its ``"failures"`` after ``"errors"`` (the distinct reasons), before the per-step fields."""
    entry = {"count": len(failures), "steps": failures[:FAILURES_LISTED]}
    out: dict[str, Any] = {}
    for key, value in record.items():
        if key == "step_solve_ms":
            out["failures"] = entry
        out[key] = value
    return out


def evaluate(
    controller: Controller,
    scenario: Scenario,
    episodes: int = 1,
    seed: int = 0,
    max_steps: int | None = None,
    show_progress: bool | None = None,
    label: str | None = None,
) -> tuple[dict[str, Any], list[Episode]]:
    """Run ``episodes`` seeded episodes (seeds ``seed, seed + 1, ...``) and build the JSON.

    Args:
        controller: any controller of the common interface.
        scenario: the task (with its disturbance).
        episodes: number of episodes.
        seed: first seed.
        max_steps: optional cap on the episode length.
        show_progress: ``None`` shows a bar on a terminal only.
        label: text in front of the progress bar.

    Returns:
        ``(result, episodes)``: the SPEC section 6 JSON as a dict and the full episodes.
    """
    check_int("episodes", episodes, 1)
    steps = scenario.max_steps if max_steps is None else check_int("max_steps", max_steps, 1)
    bar = tqdm(
        total=episodes,
        desc=label or f"{controller.name} on {scenario.name}",
        unit="episode",
        disable=False if show_progress else None if show_progress is None else True,
        leave=False,
    )
    runs = []
    with bar:
        for e in range(episodes):
            runs.append(run_episode(controller, scenario, seed + e, max_steps=steps))
            bar.update(1)
    result = build_result(
        controller.name,
        scenario.name,
        describe_disturbance(scenario),
        controller.settings_dict,
        [r.record for r in runs],
    )
    return result, runs


def describe_disturbance(scenario: Scenario) -> dict[str, Any]:
    """The ``disturbance`` block of the JSON."""
    d = scenario.disturbance
    return {"kind": d.kind, "distribution": d.distribution, "magnitude": d.magnitude, "heading": d.heading}
