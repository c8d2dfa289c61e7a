"""The seeded random layout generator, ``random:N=..,obstacles=..,seed=..`` (SPEC section 9).

Starts, goals and obstacles drawn uniformly in a square arena by rejection; the robot model
and the other settings come from a base scenario. Its output always validates.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_env.scenario.files import load_scenario
from swarm_env.scenario.model import Scenario, scenario_from_dict
from swarm_env.scenario.names import NameField, ScenarioGenerator
from swarm_env.validation import check_int, check_number, errors_from


def random_scenario(
    n_robots: int = 4,
    n_obstacles: int = 2,
    seed: int = 0,
    arena_size: float | None = None,
    min_spacing: float = 0.3,
    obstacle_radius: tuple[float, float] = (0.1, 0.25),
    base: str = "thesis",
) -> Scenario:
    """A seeded random parking task whose output always validates.

    Starts, goals and obstacles are drawn uniformly in the square ``[-a/2, a/2]^2`` by
    rejection: every start and goal keeps ``min_spacing`` (m) of free space from every other
    start (goal) and from every obstacle surface beyond the robot radius. Robot model,
    ``dt``, tolerance and disturbance come from the ``base`` scenario. The default arena
    (``arena_size=None``) is :func:`default_arena_size`: 4 m up to 8 robots, then growing
    with ``sqrt(N)``.

    Raises:
        ValueError: a bad argument, or no layout found (arena too small for the request).
    """
    with errors_from("random_scenario"):
        check_int("n_robots", n_robots, 1)
        check_int("n_obstacles", n_obstacles, 0)
        check_int("seed", seed, 0)
        if arena_size is None:
            arena_size = default_arena_size(n_robots)
        check_number("arena_size", arena_size, positive=True)
        check_number("min_spacing", min_spacing)
        lo_r, hi_r = (check_number(f"obstacle_radius[{i}]", r, positive=True) for i, r in enumerate(obstacle_radius))
        if lo_r > hi_r:
            raise ValueError(f"obstacle_radius: expected (low, high) with low <= high, got {obstacle_radius!r}")
    template = load_scenario(base).to_dict()
    rng = np.random.default_rng(seed)
    half = arena_size / 2.0
    r_rob = template["robot"]["radius"]
    _check_room(n_robots, n_obstacles, arena_size, r_rob, min_spacing, lo_r)
    for _attempt in range(200):
        layout = _draw_layout(rng, n_robots, n_obstacles, half, r_rob, min_spacing, (lo_r, hi_r))
        if layout is not None:
            break
    else:
        raise ValueError(
            f"random_scenario: could not place {n_robots} robots and {n_obstacles} obstacles in a "
            f"{arena_size} m arena with spacing {min_spacing} m; use a larger arena"
        )
    centers, radii, starts, goals = layout
    headings = rng.uniform(-np.pi, np.pi, n_robots)
    template.update(
        name=f"random:N={n_robots},obstacles={n_obstacles},seed={seed}",
        description=f"Random layout (seed {seed}) in a {arena_size:g} m square.",
        arena=[-half, half, -half, half],
        robots=[
            {"start": [float(s[0]), float(s[1]), float(h)], "goal": [float(g[0]), float(g[1])]}
            for s, g, h in zip(starts, goals, headings, strict=True)
        ],
        obstacles=[{"center": c.tolist(), "radius": float(r)} for c, r in zip(centers, radii, strict=True)],
        controllers={},
    )
    return scenario_from_dict(template, source=template["name"])


#: Positions one rejection-sampling attempt draws at most for the starts (and again for the goals).
MAX_DRAWS = 2000
#: Densest packing of equal discs in the plane, ``pi / (2 sqrt 3)``.
_PACKING = math.pi / (2 * math.sqrt(3))


def _check_room(n_robots: int, n_obstacles: int, arena: float, r_rob: float, spacing: float, r_low: float) -> None:
    """Refuse at once a request no attempt can meet, which rejection sampling would only give up on after minutes.

    Each bound is a necessary condition, so no layout that the sampler could find is refused:
    at most :data:`MAX_DRAWS` robots (one draw places one); starts ``2 r + s`` apart are discs
    of radius ``r + s/2`` that pack into the arena grown by that radius at most at the densest
    packing of discs (obstacles alike, in the inner 70 % of the arena, with their smallest
    radius); and an obstacle's clearance ``r_obs + r + s`` must fit inside the arena's diagonal.

    Raises:
        ValueError: the first bound the request breaks, with the numbers.
    """
    with errors_from("random_scenario"):
        if n_robots > MAX_DRAWS or n_obstacles > MAX_DRAWS:
            field, count = ("n_robots", n_robots) if n_robots > MAX_DRAWS else ("n_obstacles", n_obstacles)
            raise ValueError(f"{field}: at most {MAX_DRAWS} (the draws of one layout attempt), got {count}")
        for field, count, side, radius in (
            ("n_robots", n_robots, max(arena - 2 * r_rob, 0.0), r_rob + spacing / 2),
            ("n_obstacles", n_obstacles, 1.4 * arena / 2, r_low + r_rob + spacing / 2),
        ):
            grown = side / radius + 2  # the grown side in radii: no overflow, whatever the sizes
            room = _PACKING / math.pi * grown * grown
            if count > 1 and count > room:
                raise ValueError(
                    f"{field}: {count} do not fit a {arena:g} m arena with spacing {spacing:g} m "
                    f"(at most {math.floor(room)} by area); use a larger arena or a smaller spacing"
                )
        if n_obstacles and r_low + r_rob + spacing > math.sqrt(2) * arena:
            raise ValueError(
                f"min_spacing: {spacing:g} m from every obstacle cannot be kept anywhere in a {arena:g} m arena"
            )


def default_arena_size(n_robots: int) -> float:
    """Side of the default square arena of :func:`random_scenario` for ``n_robots`` (m).

    4 m up to 8 robots, so every name without ``arena=`` keeps the layout it always had;
    beyond, ``4 sqrt(N / 6)``, six robots per 16 square metres (the thesis-like density of the
    small teams): 8 m for 24 robots, 16 m for 96, where ``random:N=96,obstacles=8`` places.
    """
    if n_robots <= 8:
        return 4.0
    return 4.0 * math.sqrt(n_robots / 6.0)


def _draw_layout(
    rng: np.random.Generator,
    n_robots: int,
    n_obstacles: int,
    half: float,
    r_rob: float,
    min_spacing: float,
    obstacle_radius: tuple[float, float],
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray], list[np.ndarray]] | None:
    """One rejection-sampling attempt: obstacle centres and radii, starts, goals; ``None`` on failure."""
    radii = rng.uniform(obstacle_radius[0], obstacle_radius[1], n_obstacles)
    # Obstacles stay in the inner 70 % of the arena so that robots can pass around them.
    centers = rng.uniform(-half * 0.7, half * 0.7, (n_obstacles, 2))
    if n_obstacles > 1:
        gaps = np.linalg.norm(centers[:, None] - centers[None], axis=-1) - radii[:, None] - radii[None]
        np.fill_diagonal(gaps, np.inf)
        if gaps.min() < 2 * r_rob + min_spacing:
            return None
    points = [_draw_points(rng, n_robots, centers, radii, half, r_rob, min_spacing) for _label in ("start", "goal")]
    if any(len(p) < n_robots for p in points):
        return None
    return centers, radii, points[0], points[1]


def _draw_points(
    rng: np.random.Generator,
    count: int,
    centers: np.ndarray,
    radii: np.ndarray,
    half: float,
    r_rob: float,
    min_spacing: float,
) -> list[np.ndarray]:
    """Up to ``count`` positions (:data:`MAX_DRAWS` draws at most) clear of the obstacles and of each other."""
    chosen: list[np.ndarray] = []
    for _ in range(MAX_DRAWS):
        if len(chosen) == count:
            break
        p = rng.uniform(-half + r_rob, half - r_rob, 2)
        if len(radii) and np.any(np.linalg.norm(centers - p, axis=1) < radii + r_rob + min_spacing):
            continue
        if chosen and np.min(np.linalg.norm(np.array(chosen) - p, axis=1)) < 2 * r_rob + min_spacing:
            continue
        chosen.append(p)
    return chosen


#: The generator ``random``: the keys of its names and the keywords of :func:`random_scenario`.
RANDOM = ScenarioGenerator(
    random_scenario,
    {
        "N": NameField.integer("n_robots", 1),
        "obstacles": NameField.integer("n_obstacles", 0),
        "seed": NameField.integer("seed", 0),
        "arena": NameField.real("arena_size", positive=True),
        "spacing": NameField.real("min_spacing"),
    },
)
