"""Layouts of the seed's kind, ``thesis_like:seed=..``: its robots with obstacles drawn near their paths.

The seed does not publish its obstacles, so one hand-placed layout cannot stand for its
figures; this generator draws others of the same kind as ``thesis.toml`` (seeded).
"""

from __future__ import annotations

import numpy as np

from swarm_env.scenario.files import load_scenario
from swarm_env.scenario.model import Scenario, scenario_from_dict
from swarm_env.scenario.names import NameField, ScenarioGenerator
from swarm_env.validation import check_int, check_number, errors_from


def thesis_like_scenario(
    seed: int = 0,
    n_obstacles: int = 2,
    obstacle_radius: float = 0.15,
    max_offset: float = 0.2,
    min_spacing: float = 0.05,
) -> Scenario:
    """The seed's robots, starts and goals with obstacles drawn near their straight paths (seeded).

    The seed does not publish its obstacles, so one hand-placed layout cannot stand for its
    figures; this draws others of the same kind as ours (``thesis.toml``). Each obstacle centre
    is drawn on a robot's straight start-goal segment (the robot uniformly, the point uniformly
    on the middle 70 % of the segment) and moved sideways by up to ``max_offset`` (m), so it is
    within ``max_offset`` of that path and avoidance matters. Draws are rejected until every
    start and goal keeps ``min_spacing`` of free space from every obstacle surface beyond the
    robot radius, and two obstacles leave a gap a robot fits through (``2 (R_rob + min_spacing)``).
    Robot model, ``dt``, ``max_steps``, tolerance, disturbance and controller settings are those
    of ``thesis``.

    Raises:
        ValueError: a bad argument, or no layout found in 1000 draws per obstacle.
    """
    with errors_from("thesis_like_scenario"):
        check_int("seed", seed, 0)
        check_int("n_obstacles", n_obstacles, 0)
        check_number("obstacle_radius", obstacle_radius, positive=True)
        check_number("max_offset", max_offset)
        check_number("min_spacing", min_spacing)
    thesis = load_scenario("thesis")
    template = thesis.to_dict()
    starts = np.array([r["start"][:2] for r in template["robots"]])
    goals = np.array([r["goal"] for r in template["robots"]])
    r_rob = template["robot"]["radius"]
    rng = np.random.default_rng(seed)
    centers: list[np.ndarray] = []
    while len(centers) < n_obstacles:
        center = _draw_near_paths(rng, starts, goals, centers, obstacle_radius, max_offset, r_rob + min_spacing)
        if center is None:
            raise ValueError(
                f"thesis_like_scenario: could not place obstacle {len(centers)} of {n_obstacles} (radius "
                f"{obstacle_radius} m) within {max_offset} m of a path and clear of starts and goals; use fewer"
            )
        centers.append(center)
    template.update(
        name=f"thesis_like:seed={seed}"
        + ("" if n_obstacles == 2 else f",obstacles={n_obstacles}")
        + ("" if obstacle_radius == 0.15 else f",radius={obstacle_radius:g}")
        + ("" if max_offset == 0.2 else f",offset={max_offset:g}"),
        description=f"The thesis robots with {n_obstacles} obstacles drawn near their paths (seed {seed}).",
        arena=list(thesis.arena),  # one frame for every layout, so the figures compare
        obstacles=[{"center": c.tolist(), "radius": float(obstacle_radius)} for c in centers],
    )
    return scenario_from_dict(template, source=template["name"])


def _draw_near_paths(
    rng: np.random.Generator,
    starts: np.ndarray,
    goals: np.ndarray,
    placed: list[np.ndarray],
    radius: float,
    max_offset: float,
    clearance: float,
) -> np.ndarray | None:
    """One obstacle centre within ``max_offset`` of a start-goal segment, clear of the others (1000 draws)."""
    points = np.concatenate([starts, goals])  # (2N, 2)
    for _ in range(1000):
        i = rng.integers(len(starts))
        along = goals[i] - starts[i]
        normal = np.array([-along[1], along[0]]) / np.linalg.norm(along)
        center = starts[i] + rng.uniform(0.15, 0.85) * along + rng.uniform(-max_offset, max_offset) * normal
        if np.any(np.linalg.norm(points - center, axis=1) < radius + clearance):
            continue
        # a robot-wide gap between two obstacles: the layout has no wall the seed's would not have
        if placed and np.any(np.linalg.norm(np.array(placed) - center, axis=1) < 2 * radius + 2 * clearance):
            continue
        return center
    return None


#: The generator ``thesis_like``: the keys of its names and the keywords of :func:`thesis_like_scenario`.
THESIS_LIKE = ScenarioGenerator(
    thesis_like_scenario,
    {
        "seed": NameField.integer("seed", 0),
        "obstacles": NameField.integer("n_obstacles", 0),
        "radius": NameField.real("obstacle_radius", positive=True),
        "offset": NameField.real("max_offset"),
    },
)
