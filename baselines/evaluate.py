"""The closed-loop runner and the metrics of SPEC section 6.

One runner for every policy: a controller (any :class:`baselines.base.Controller`, the trained
PPO policy included) is stepped against the PettingZoo env, which owns the dynamics, the
disturbances and the collision check. The runner only measures: clearances with
:mod:`swarm_env.geometry`, solve times and fallbacks from the controller's stats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from baselines.base import Controller, Plan
from swarm_env.geometry import face_normals, min_clearances, polytope_margin
from swarm_env.parking_v0 import parallel_env
from swarm_env.scenario import Scenario

SCHEMA = "swarm-eval/1"


@dataclass
class Episode:
    """One closed-loop run: the JSON record plus what the figures need."""

    record: dict[str, Any]
    trajectory: np.ndarray  # (T + 1, N, 3) poses
    references: np.ndarray | None = None  # (T, N, 2) tube references, when the controller has them
    last_plan: Plan | None = None
    extras: dict[str, Any] = field(default_factory=dict)


def _round(x: float | None, digits: int = 4) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return round(float(x), digits)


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


def run_episode(
    controller: Controller,
    scenario: Scenario,
    seed: int,
    max_steps: int | None = None,
    progress: tqdm | None = None,
) -> Episode:
    """Run ``controller`` in closed loop on ``scenario`` until all robots park or time runs out.

    Collisions do not end the episode (``collision="continue"``): they are counted, so that a
    controller's clearances and parking can be reported over the whole run.

    Args:
        controller: the policy; it is reset first.
        scenario: the task, with the disturbance to simulate.
        seed: seeds the env's disturbance generator.
        max_steps: overrides ``scenario.max_steps`` when given.
        progress: an optional bar advanced once per step.
    """
    env = parallel_env(scenario, collision="continue", max_steps=max_steps or scenario.max_steps)
    env.reset(seed=seed)
    controller.reset()
    faces = getattr(getattr(controller, "settings", None), "faces", 8)
    r_rob = scenario.robot.radius
    poses = env.state()
    trajectory = [poses]
    references = []
    min_robot = min_obstacle = np.inf
    collisions = violations = robot_steps = 0
    max_reference_error = 0.0
    parked = np.zeros(scenario.n_robots, dtype=bool)
    while env.agents:
        actions = controller.act(poses)
        reference = getattr(controller, "references", None)
        if reference is not None:
            reference = np.array(reference, dtype=np.float64)
            references.append(reference)
            max_reference_error = max(
                max_reference_error, float(np.max(np.linalg.norm(poses[:, :2] - reference, axis=1)))
            )
        _, _, _, _, infos = env.step(actions)
        poses = env.state()
        trajectory.append(poses)
        robot_clear, obstacle_clear = min_clearances(
            poses[:, :2], scenario.obstacle_centers, scenario.obstacle_radii, r_rob
        )
        min_robot = min(min_robot, float(robot_clear.min()))
        min_obstacle = min(min_obstacle, float(obstacle_clear.min()))
        collisions += bool((robot_clear < 0).any() or (obstacle_clear < 0).any())
        violations += int(constraint_violations(poses[:, :2], scenario, faces).sum())
        robot_steps += scenario.n_robots
        parked = np.array([infos[a]["parked"] for a in controller.agents])
        if progress is not None:
            progress.update(1)
    steps = len(trajectory) - 1
    final_distance = np.linalg.norm(poses[:, :2] - scenario.goals, axis=1)
    all_parked = bool(parked.all())
    stats = controller.stats
    record: dict[str, Any] = {
        "seed": seed,
        "success": all_parked and collisions == 0,
        "steps": steps,
        "parked_step": steps if all_parked else None,
        "final_distance": [round(float(d), 4) for d in final_distance],
        "collisions": collisions,
        "min_robot_clearance": _round(min_robot),
        "min_obstacle_clearance": _round(min_obstacle),
        "fallbacks": stats.fallbacks,
        "solve_time_ms": {k: _round(v, 3) for k, v in stats.solve_time_summary().items()},
        "statuses": dict(stats.statuses),
        "constraint_violation_rate": _round(violations / max(robot_steps, 1), 5),
    }
    if stats.errors:
        record["errors"] = sorted(set(stats.errors))[:5]
    tube_radius = getattr(controller, "tube_radius", None)
    if tube_radius is not None:
        record["tube_radius"] = _round(tube_radius)
        record["max_reference_error"] = _round(max_reference_error)
    return Episode(
        record=record,
        trajectory=np.stack(trajectory),
        references=np.stack(references) if references else None,
        last_plan=controller.last_plan,
    )


def summarize(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The ``summary`` block of the JSON: rates over episodes and pooled solve times."""
    parked_steps = [r["parked_step"] for r in records if r["parked_step"] is not None]
    medians = [r["solve_time_ms"]["median"] for r in records if r["solve_time_ms"]["median"] is not None]
    p95s = [r["solve_time_ms"]["p95"] for r in records if r["solve_time_ms"]["p95"] is not None]
    n = len(records)
    return {
        "episodes": n,
        "success_rate": sum(r["success"] for r in records) / n,
        "collision_rate": sum(r["collisions"] > 0 for r in records) / n,
        "median_parked_step": float(np.median(parked_steps)) if parked_steps else None,
        "solve_time_ms_median": _round(float(np.median(medians)), 3) if medians else None,
        "solve_time_ms_p95": _round(float(np.max(p95s)), 3) if p95s else None,
        "fallbacks": sum(r["fallbacks"] for r in records),
        "min_robot_clearance": _min_or_none(r["min_robot_clearance"] for r in records),
        "min_obstacle_clearance": _min_or_none(r["min_obstacle_clearance"] for r in records),
        "constraint_violation_rate": _round(float(np.mean([r["constraint_violation_rate"] for r in records])), 5),
    }


def _min_or_none(values: Any) -> float | None:
    present = [v for v in values if v is not None]
    return min(present) if present else None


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
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes: must be an integer >= 1, got {episodes!r}")
    steps = max_steps or scenario.max_steps
    bar = tqdm(
        total=episodes * steps,
        desc=label or f"{controller.name} on {scenario.name}",
        unit="step",
        disable=False if show_progress else None if show_progress is None else True,
        leave=False,
    )
    runs = []
    with bar:
        for e in range(episodes):
            done_before = bar.n
            runs.append(run_episode(controller, scenario, seed + e, max_steps=steps, progress=bar))
            bar.update(done_before + steps - bar.n)  # an episode that parks early fills its share
    records = [r.record for r in runs]
    d = scenario.disturbance
    result = {
        "schema": SCHEMA,
        "controller": controller.name,
        "scenario": scenario.name,
        "disturbance": {"kind": d.kind, "distribution": d.distribution, "magnitude": d.magnitude, "heading": d.heading},
        "settings": controller.settings_dict,
        "episodes": records,
        "summary": summarize(records),
    }
    return result, runs
