"""The continuous-control reference: navground's commands applied as they are (SPEC section 15).

The same behaviours as the snapped controllers (:class:`baselines.peers.NavgroundTeam`, same
settings, same view of the robot), but each command ``(v, omega)``, within the wheel-speed
limits ``|v_l|, |v_r| <= v_max``, is applied for one step through the exact unicycle, eq. (8),
instead of the nearest motion. Everything else is the evaluator's: the scenario's radii, ``T``,
goal tolerance and ``max_steps``; the disturbance step of SPEC section 2
(:func:`swarm_env.dynamics.disturbed_step`, with ``Delta`` the command's displacement) fed by the
env's random stream (``default_rng(seed)``, unit noise in blocks of
:data:`swarm_env.batched.NOISE_BLOCK` steps), so a disturbed episode sees the draws the env
would give it; the episode ends when every robot is parked at the same step or at
``max_steps``, collisions counted and not ending it (the runner's ``collision="continue"``).

:func:`run_continuous_task` returns a ``swarm-eval-episode/1`` line with the fields of the
evaluator's records, ``"actuation": "continuous"`` added; its ``key``
(:func:`swarm_env.evaluation.actuation.continuous_key`) differs from the snapped controller's on
the same task, so both live in one results file. The peer controllers name this module as their
``continuous_reference``, so ``swarm-eval --actuation continuous`` and ``swarm-peers`` run these
functions through the same sweep and write the same lines.
"""

from __future__ import annotations

import time
from dataclasses import asdict
from typing import Any

import numpy as np

from baselines.peers import BEHAVIOURS, NavgroundTeam, PeerSettings
from swarm_env.batched import NOISE_BLOCK
from swarm_env.dynamics import disturbed_step, draw_noise, wrap_angle
from swarm_env.evaluation.actuation import CONTINUOUS, continuous_key
from swarm_env.evaluation.controller import ControllerStats, build_settings
from swarm_env.evaluation.report import round_or_none
from swarm_env.evaluation.runner import constraint_violations
from swarm_env.evaluation.sweep import LINE_SCHEMA, EpisodeTask
from swarm_env.geometry import min_clearances
from swarm_env.scenario import Scenario

#: Polytope faces of the constraint-violation count, as the evaluator's default controller.
FACES = 8


def run_continuous_episode(
    behaviour: str, scenario: Scenario, settings: PeerSettings, seed: int, max_steps: int | None = None
) -> tuple[dict[str, Any], np.ndarray]:
    """One episode of navground's commands through the exact unicycle.

    Args:
        behaviour: navground's behaviour type (``"ORCA"``, ...).
        scenario: the task, with its disturbance.
        settings: the behaviours' settings.
        seed: seeds the disturbance stream, as the env's ``reset(seed=...)``.
        max_steps: overrides ``scenario.max_steps`` when given.

    Returns:
        ``(record, trajectory)``: the evaluator's record fields and the ``(T + 1, N, 3)`` poses.
    """
    team = NavgroundTeam(behaviour, scenario, settings)
    steps_cap = scenario.max_steps if max_steps is None else max_steps
    disturbance = scenario.disturbance
    rng, block, used = np.random.default_rng(seed), None, NOISE_BLOCK
    poses = np.array(scenario.starts, dtype=np.float64)
    trajectory = [poses]
    stats = ControllerStats()
    min_robot = min_obstacle = np.inf
    collisions = violations = 0
    parked = np.zeros(scenario.n_robots, dtype=bool)
    steps = 0
    while steps < steps_cap:
        start = time.perf_counter()
        commands = team.commands(poses)
        stats.solve_times_ms.append((time.perf_counter() - start) * 1e3)
        if used >= NOISE_BLOCK:
            block, used = draw_noise(rng, (NOISE_BLOCK, scenario.n_robots), disturbance.distribution), 0
        noise, used = block[used], used + 1
        poses = disturbed_step(poses, commands[:, 0], commands[:, 1], scenario.dt, disturbance, noise)
        poses[:, 2] = wrap_angle(poses[:, 2])
        trajectory.append(poses)
        steps += 1
        robot_clear, obstacle_clear = min_clearances(
            poses[:, :2], scenario.obstacle_centers, scenario.obstacle_radii, scenario.robot.radius
        )
        min_robot = min(min_robot, float(robot_clear.min()))
        min_obstacle = min(min_obstacle, float(obstacle_clear.min()))
        collisions += bool((robot_clear < 0).any() or (obstacle_clear < 0).any())
        violations += int(constraint_violations(poses[:, :2], scenario, FACES).sum())
        parked = np.linalg.norm(poses[:, :2] - scenario.goals, axis=1) <= scenario.goal_tolerance
        if parked.all():
            break
    all_parked = bool(parked.all())
    final_distance = np.linalg.norm(poses[:, :2] - scenario.goals, axis=1)
    record = {
        "seed": seed,
        "success": all_parked and collisions == 0,
        "steps": steps,
        "parked_step": steps if all_parked else None,
        "final_distance": [round(float(d), 4) for d in final_distance],
        "collisions": collisions,
        "min_robot_clearance": round_or_none(min_robot),
        "min_obstacle_clearance": round_or_none(min_obstacle),
        "fallbacks": 0,
        "solve_time_ms": {k: round_or_none(v, 3) for k, v in stats.solve_time_summary().items()},
        "statuses": {"optimal": steps},
        "constraint_violation_rate": round_or_none(violations / max(steps * scenario.n_robots, 1), 5),
        "step_solve_ms": [round(t, 4) for t in stats.solve_times_ms],
    }
    return record, np.stack(trajectory)


def continuous_episode(task: EpisodeTask) -> tuple[dict[str, Any], np.ndarray]:
    """The continuous reference on ``task`` (``task.controller`` a peer name, no wrapper): record and trajectory.

    Raises:
        ValueError: a controller that is not a navground peer, a wrapper, or an invalid setting.
    """
    if task.controller not in BEHAVIOURS:
        raise ValueError(f"controller: the continuous reference runs {sorted(BEHAVIOURS)}, got {task.controller!r}")
    if task.wrapper is not None:
        raise ValueError(f"wrapper: the continuous reference has no motions to shield, got {task.wrapper!r}")
    scenario = task.load_scenario()
    settings = build_settings(PeerSettings, task.controller, scenario, dict(task.settings))
    return run_continuous_episode(BEHAVIOURS[task.controller], scenario, settings, task.seed, task.max_steps)


def run_continuous_task(task: EpisodeTask) -> dict[str, Any]:
    """The results line of the continuous reference on ``task`` (``swarm-eval --actuation continuous``).

    Raises:
        ValueError: a controller that is not a navground peer, a wrapper, or an invalid setting.
    """
    record, _ = continuous_episode(task)
    return {"schema": LINE_SCHEMA, "key": continuous_key(task), **asdict(task), "actuation": CONTINUOUS, **record}
