"""Scenarios as validated data: the TOML format of SPEC section 4 and a seeded generator.

A scenario fixes the robot model (shared by all robots), the starts and goals, the circular
obstacles, the disturbance and optional per-controller settings. Files are parsed with
``tomllib`` and every field is checked; a bad file raises ``ValueError`` naming the file, the
field and the problem. Overrides (env keyword arguments) go through the same validator.
"""

from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.dynamics import Disturbance, motion_table

_TOP_KEYS = {
    "name",
    "description",
    "dt",
    "max_steps",
    "goal_tolerance",
    "arena",
    "robot",
    "robots",
    "obstacles",
    "disturbance",
    "controllers",
}
_REQUIRED_TOP = ("name", "dt", "max_steps", "goal_tolerance", "robot", "robots")
_ROBOT_KEYS = ("radius", "wheel_base", "wheel_radius", "v_max", "motions")
_DISTURBANCE_KEYS = ("kind", "distribution", "magnitude", "heading")


@dataclass(frozen=True)
class RobotModel:
    """The differential wheeled robot shared by every robot of a scenario (SPEC section 1).

    Attributes:
        radius: robot radius ``R_rob`` (m).
        wheel_base: inter-wheel distance ``d_iw`` (m).
        wheel_radius: wheel radius (m); kinematics do not use it, it is kept for the record.
        v_max: maximum wheel linear speed (m/s).
        motions: wheel speeds ``[left, right]`` as fractions of ``v_max``; the index is the
            switching signal ``sigma``. Motion 0 spins on the spot: it is the safe fallback.
    """

    radius: float
    wheel_base: float
    wheel_radius: float
    v_max: float
    motions: tuple[tuple[float, float], ...]

    @cached_property
    def speeds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(v, omega)`` of every motion, eq. (1), two read-only ``(M,)`` arrays."""
        v, omega = motion_table(np.array(self.motions), self.v_max, self.wheel_base)
        v.setflags(write=False)
        omega.setflags(write=False)
        return v, omega

    @property
    def v(self) -> np.ndarray:
        """Linear speed of each motion (m/s), ``(M,)``."""
        return self.speeds[0]

    @property
    def omega(self) -> np.ndarray:
        """Angular speed of each motion (rad/s), ``(M,)``."""
        return self.speeds[1]

    @property
    def n_motions(self) -> int:
        """Number of motions ``M`` (size of the action space)."""
        return len(self.motions)

    @property
    def max_speed(self) -> float:
        """``a_1``: the largest linear speed of a motion (the seed's ``|v_1|``)."""
        return float(np.max(np.abs(self.v)))


@dataclass(frozen=True, eq=False)
class Scenario:
    """A parking task: robots, goals, obstacles, disturbance and controller settings.

    Build one with :func:`load_scenario`, :func:`random_scenario` or
    :meth:`with_overrides`; all three validate.
    """

    name: str
    dt: float
    max_steps: int
    goal_tolerance: float
    robot: RobotModel
    starts: np.ndarray  # (N, 3)
    goals: np.ndarray  # (N, 2)
    obstacle_centers: np.ndarray  # (K, 2)
    obstacle_radii: np.ndarray  # (K,)
    disturbance: Disturbance
    arena: tuple[float, float, float, float]  # xmin, xmax, ymin, ymax (m)
    controllers: dict[str, dict[str, Any]] = field(default_factory=dict)
    description: str = ""
    source: str = "<memory>"

    @property
    def n_robots(self) -> int:
        """Number of robots ``N``."""
        return len(self.starts)

    @property
    def n_obstacles(self) -> int:
        """Number of obstacles ``K``."""
        return len(self.obstacle_radii)

    def controller_settings(self, controller: str) -> dict[str, Any]:
        """Settings of ``[controllers.<controller>]`` (a copy; empty when absent)."""
        return dict(self.controllers.get(controller, {}))

    def to_dict(self) -> dict[str, Any]:
        """The scenario as the TOML table it would be read from."""
        raw: dict[str, Any] = {
            "name": self.name,
            "description": self.description,
            "dt": self.dt,
            "max_steps": self.max_steps,
            "goal_tolerance": self.goal_tolerance,
            "arena": list(self.arena),
            "robot": {
                "radius": self.robot.radius,
                "wheel_base": self.robot.wheel_base,
                "wheel_radius": self.robot.wheel_radius,
                "v_max": self.robot.v_max,
                "motions": [list(m) for m in self.robot.motions],
            },
            "robots": [{"start": s.tolist(), "goal": g.tolist()} for s, g in zip(self.starts, self.goals, strict=True)],
            "obstacles": [
                {"center": c.tolist(), "radius": float(r)}
                for c, r in zip(self.obstacle_centers, self.obstacle_radii, strict=True)
            ],
            "disturbance": {
                "kind": self.disturbance.kind,
                "distribution": self.disturbance.distribution,
                "magnitude": self.disturbance.magnitude,
                "heading": self.disturbance.heading,
            },
            "controllers": copy.deepcopy(self.controllers),
        }
        return raw

    def with_overrides(self, **overrides: Any) -> Scenario:
        """A copy with top-level or disturbance fields replaced, validated like a file.

        Accepted keys: ``dt``, ``max_steps``, ``goal_tolerance``, ``name``, ``disturbance``
        (a kind string, a mapping or a :class:`Disturbance`), ``distribution``,
        ``magnitude``, ``heading``.

        Raises:
            ValueError: an unknown key or an invalid value, naming the field.
        """
        raw = self.to_dict()
        for key, value in overrides.items():
            if key in ("dt", "max_steps", "goal_tolerance", "name"):
                raw[key] = value
            elif key == "disturbance":
                if isinstance(value, Disturbance):
                    raw["disturbance"] = {k: getattr(value, k) for k in _DISTURBANCE_KEYS}
                elif isinstance(value, dict):
                    raw["disturbance"].update(value)
                else:
                    raw["disturbance"]["kind"] = value
            elif key in ("distribution", "magnitude", "heading"):
                raw["disturbance"][key] = value
            else:
                raise ValueError(
                    f"{self.name} (overrides): {key}: unknown setting; expected one of dt, max_steps, "
                    "goal_tolerance, name, disturbance, distribution, magnitude, heading"
                )
        return scenario_from_dict(raw, source=f"{self.source} (overrides)")


class _Checker:
    """Reads typed fields out of a raw table, raising ``ValueError`` with file and field."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, problem: str) -> None:
        raise ValueError(f"{self.source}: {path}: {problem}")

    def table(self, raw: Any, path: str, allowed: set[str] | tuple[str, ...], required: tuple[str, ...]) -> dict:
        if not isinstance(raw, dict):
            self.fail(path, f"expected a table, got {type(raw).__name__} {raw!r}")
        for key in raw:
            if key not in allowed:
                self.fail(f"{path}.{key}" if path else key, f"unknown key; allowed keys are {sorted(allowed)}")
        for key in required:
            if key not in raw:
                self.fail(f"{path}.{key}" if path else key, "missing field")
        return raw

    def number(self, value: Any, path: str, *, positive: bool = False, nonnegative: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(path, f"expected a number, got {type(value).__name__} {value!r}")
        if not math.isfinite(value):
            self.fail(path, f"expected a finite number, got {value!r}")
        if positive and value <= 0:
            self.fail(path, f"must be > 0, got {value!r}")
        if nonnegative and value < 0:
            self.fail(path, f"must be >= 0, got {value!r}")
        return float(value)

    def integer(self, value: Any, path: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(path, f"expected an integer, got {type(value).__name__} {value!r}")
        if value <= 0:
            self.fail(path, f"must be > 0, got {value!r}")
        return int(value)

    def string(self, value: Any, path: str) -> str:
        if not isinstance(value, str):
            self.fail(path, f"expected a string, got {type(value).__name__} {value!r}")
        return value

    def vector(self, value: Any, path: str, length: int) -> list[float]:
        if not isinstance(value, (list, tuple)) or len(value) != length:
            self.fail(path, f"expected a list of {length} numbers, got {value!r}")
        return [self.number(v, f"{path}[{i}]") for i, v in enumerate(value)]

    def array_of_tables(self, value: Any, path: str) -> list:
        if not isinstance(value, list):
            self.fail(path, f"expected an array of tables ([[{path}]]), got {type(value).__name__} {value!r}")
        return value


def scenario_from_dict(raw: dict[str, Any], source: str = "<dict>") -> Scenario:
    """Validate a raw TOML-like table and build the :class:`Scenario`.

    Raises:
        ValueError: ``"<source>: <field>: <problem>"`` for the first problem found.
    """
    check = _Checker(source)
    check.table(raw, "", _TOP_KEYS, _REQUIRED_TOP)
    name = check.string(raw["name"], "name")
    description = check.string(raw.get("description", ""), "description")
    dt = check.number(raw["dt"], "dt", positive=True)
    max_steps = check.integer(raw["max_steps"], "max_steps")
    goal_tolerance = check.number(raw["goal_tolerance"], "goal_tolerance", positive=True)

    robot_raw = check.table(raw["robot"], "robot", _ROBOT_KEYS, _ROBOT_KEYS)
    radius = check.number(robot_raw["radius"], "robot.radius", positive=True)
    wheel_base = check.number(robot_raw["wheel_base"], "robot.wheel_base", positive=True)
    wheel_radius = check.number(robot_raw["wheel_radius"], "robot.wheel_radius", positive=True)
    v_max = check.number(robot_raw["v_max"], "robot.v_max", positive=True)
    motions_raw = robot_raw["motions"]
    if not isinstance(motions_raw, list) or len(motions_raw) < 1:
        check.fail("robot.motions", f"expected a non-empty list of [left, right] pairs, got {motions_raw!r}")
    motions = []
    for i, m in enumerate(motions_raw):
        left, right = check.vector(m, f"robot.motions[{i}]", 2)
        if abs(left) > 1 or abs(right) > 1:
            check.fail(f"robot.motions[{i}]", f"wheel speeds are fractions of v_max in [-1, 1], got {m!r}")
        motions.append((left, right))
    if motions[0][0] + motions[0][1] != 0:
        check.fail(
            "robot.motions[0]",
            f"motion 0 is the safe fallback and must not translate (left = -right), got {list(motions[0])!r}",
        )
    robot = RobotModel(radius, wheel_base, wheel_radius, v_max, tuple(motions))

    robots_raw = check.array_of_tables(raw["robots"], "robots")
    if len(robots_raw) < 1:
        check.fail("robots", "a scenario needs at least one robot, got 0")
    starts, goals = [], []
    for i, r in enumerate(robots_raw):
        check.table(r, f"robots[{i}]", ("start", "goal"), ("start", "goal"))
        starts.append(check.vector(r["start"], f"robots[{i}].start", 3))
        goals.append(check.vector(r["goal"], f"robots[{i}].goal", 2))
    starts_arr = np.array(starts, dtype=np.float64).reshape(-1, 3)
    goals_arr = np.array(goals, dtype=np.float64).reshape(-1, 2)

    obstacles_raw = check.array_of_tables(raw.get("obstacles", []), "obstacles")
    centers, radii = [], []
    for j, o in enumerate(obstacles_raw):
        check.table(o, f"obstacles[{j}]", ("center", "radius"), ("center", "radius"))
        centers.append(check.vector(o["center"], f"obstacles[{j}].center", 2))
        radii.append(check.number(o["radius"], f"obstacles[{j}].radius", positive=True))
    centers_arr = np.array(centers, dtype=np.float64).reshape(-1, 2)
    radii_arr = np.array(radii, dtype=np.float64)

    disturbance_raw = check.table(raw.get("disturbance", {}), "disturbance", _DISTURBANCE_KEYS, ())
    kind = check.string(disturbance_raw.get("kind", "none"), "disturbance.kind")
    distribution = check.string(disturbance_raw.get("distribution", "bounded"), "disturbance.distribution")
    magnitude = check.number(disturbance_raw.get("magnitude", 0.4), "disturbance.magnitude", nonnegative=True)
    heading = check.number(disturbance_raw.get("heading", 0.0), "disturbance.heading", nonnegative=True)
    try:
        disturbance = Disturbance(kind, distribution, magnitude, heading)
    except ValueError as err:
        raise ValueError(f"{source}: {err}") from None

    # Any registered controller may have a table; its values are checked by the controller's
    # settings dataclass when it is built.
    from swarm_env.evaluation.registry import controller_names

    controllers_raw = check.table(raw.get("controllers", {}), "controllers", tuple(controller_names()), ())
    controllers = {}
    for cname, settings in controllers_raw.items():
        if not isinstance(settings, dict):
            check.fail(f"controllers.{cname}", f"expected a table of settings, got {settings!r}")
        controllers[cname] = dict(settings)

    _check_layout(check, starts_arr, goals_arr, centers_arr, radii_arr, radius)

    if "arena" in raw:
        arena_list = check.vector(raw["arena"], "arena", 4)
        if arena_list[0] >= arena_list[1] or arena_list[2] >= arena_list[3]:
            check.fail("arena", f"expected [xmin, xmax, ymin, ymax] with xmin < xmax and ymin < ymax, got {arena_list}")
        arena = tuple(arena_list)
    else:
        arena = _bounding_arena(starts_arr, goals_arr, centers_arr, radii_arr)

    return Scenario(
        name=name,
        dt=dt,
        max_steps=max_steps,
        goal_tolerance=goal_tolerance,
        robot=robot,
        starts=starts_arr,
        goals=goals_arr,
        obstacle_centers=centers_arr,
        obstacle_radii=radii_arr,
        disturbance=disturbance,
        arena=arena,
        controllers=controllers,
        description=description,
        source=source,
    )


def _check_layout(
    check: _Checker, starts: np.ndarray, goals: np.ndarray, centers: np.ndarray, radii: np.ndarray, radius: float
) -> None:
    """Starts and goals free of obstacles and of each other (true geometry, SPEC section 3)."""
    for label, points in (("start", starts[:, :2]), ("goal", goals)):
        for j, (c, r) in enumerate(zip(centers, radii, strict=True)):
            dist = np.linalg.norm(points - c, axis=1)
            for i in np.flatnonzero(dist < r + radius):
                check.fail(
                    f"robots[{i}].{label}",
                    f"{points[i].tolist()} is inside obstacles[{j}] (distance {dist[i]:.4f} m "
                    f"< obstacle radius + robot radius = {r + radius:.4f} m)",
                )
        for i in range(len(points)):
            for k in range(i + 1, len(points)):
                dist = float(np.linalg.norm(points[i] - points[k]))
                if dist < 2 * radius:
                    check.fail(
                        f"robots[{k}].{label}",
                        f"overlaps robots[{i}].{label} (distance {dist:.4f} m < 2 x robot radius = {2 * radius:.4f} m)",
                    )


def _bounding_arena(
    starts: np.ndarray, goals: np.ndarray, centers: np.ndarray, radii: np.ndarray, margin: float = 0.5
) -> tuple[float, float, float, float]:
    """Smallest box around starts, goals and obstacles, grown by ``margin`` (m)."""
    points = [starts[:, :2], goals]
    if len(radii):
        points += [centers - radii[:, None], centers + radii[:, None]]
    allp = np.concatenate(points)
    lo, hi = allp.min(axis=0) - margin, allp.max(axis=0) + margin
    return (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))


def _builtin_dir() -> Path:
    return Path(str(resources.files("swarm_env") / "scenarios"))


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package (load them by name)."""
    return sorted(p.stem for p in _builtin_dir().glob("*.toml"))


def load_scenario(name_or_path: str | Path | Scenario) -> Scenario:
    """Load a scenario by built-in name, by path, or by generator name.

    Args:
        name_or_path: a built-in name (``"thesis"``), a path to a TOML file, a generator
            name ``"random:N=6,obstacles=3,seed=4"`` (keys of :func:`random_scenario`), or a
            :class:`Scenario` (returned as is).

    Raises:
        ValueError: unknown name, unreadable TOML or any invalid field.
    """
    if isinstance(name_or_path, Scenario):
        return name_or_path
    text = str(name_or_path)
    if text.startswith("random:") or text == "random":
        return random_scenario(**_parse_random_name(text))
    path = Path(text)
    if not path.suffix and not path.exists():
        candidate = _builtin_dir() / f"{text}.toml"
        if not candidate.exists():
            raise ValueError(
                f"scenario {text!r}: not a built-in name ({', '.join(builtin_scenarios())}), "
                "not a file, and not a 'random:...' generator name"
            )
        path = candidate
    if not path.exists():
        raise ValueError(f"scenario {text!r}: file not found")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path}: invalid TOML: {err}") from None
    return scenario_from_dict(raw, source=str(path))


_RANDOM_KEYS = {
    "N": "n_robots",
    "obstacles": "n_obstacles",
    "seed": "seed",
    "arena": "arena_size",
    "spacing": "min_spacing",
}


def _parse_random_name(text: str) -> dict[str, Any]:
    """``"random:N=6,obstacles=3,seed=4"`` -> keyword arguments of :func:`random_scenario`."""
    kwargs: dict[str, Any] = {}
    body = text.partition(":")[2]
    for item in filter(None, body.split(",")):
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or key not in _RANDOM_KEYS:
            raise ValueError(f"scenario {text!r}: {item!r}: expected key=value with key in {sorted(_RANDOM_KEYS)}")
        try:
            number = float(value)
        except ValueError:
            raise ValueError(f"scenario {text!r}: {key}: expected a number, got {value!r}") from None
        kwargs[_RANDOM_KEYS[key]] = int(number) if key in ("N", "obstacles", "seed") else number
    return kwargs


def random_scenario(
    n_robots: int = 4,
    n_obstacles: int = 2,
    seed: int = 0,
    arena_size: float = 4.0,
    min_spacing: float = 0.3,
    obstacle_radius: tuple[float, float] = (0.1, 0.25),
    base: str = "thesis",
) -> Scenario:
    """A seeded random parking task whose output always validates.

    Starts, goals and obstacles are drawn uniformly in the square ``[-a/2, a/2]^2`` by
    rejection: every start and goal keeps ``min_spacing`` (m) of free space from every other
    start (goal) and from every obstacle surface beyond the robot radius. Robot model,
    ``dt``, tolerance and disturbance come from the ``base`` scenario.

    Raises:
        ValueError: a bad argument, or no layout found (arena too small for the request).
    """
    if isinstance(n_robots, bool) or not isinstance(n_robots, int) or n_robots < 1:
        raise ValueError(f"random_scenario: n_robots must be an integer >= 1, got {n_robots!r}")
    if isinstance(n_obstacles, bool) or not isinstance(n_obstacles, int) or n_obstacles < 0:
        raise ValueError(f"random_scenario: n_obstacles must be an integer >= 0, got {n_obstacles!r}")
    if not (arena_size > 0 and math.isfinite(arena_size)):
        raise ValueError(f"random_scenario: arena_size must be a positive number, got {arena_size!r}")
    if not (min_spacing >= 0 and math.isfinite(min_spacing)):
        raise ValueError(f"random_scenario: min_spacing must be >= 0, got {min_spacing!r}")
    template = load_scenario(base).to_dict()
    rng = np.random.default_rng(seed)
    half = arena_size / 2.0
    r_rob = template["robot"]["radius"]
    lo_r, hi_r = obstacle_radius
    for _attempt in range(200):
        radii = rng.uniform(lo_r, hi_r, n_obstacles)
        centers = rng.uniform(-half * 0.7, half * 0.7, (n_obstacles, 2))
        if n_obstacles > 1:
            gaps = np.linalg.norm(centers[:, None] - centers[None], axis=-1) - radii[:, None] - radii[None]
            np.fill_diagonal(gaps, np.inf)
            if gaps.min() < 2 * r_rob + min_spacing:
                continue
        points = []
        for _label in ("start", "goal"):
            chosen: list[np.ndarray] = []
            for _ in range(2000):
                if len(chosen) == n_robots:
                    break
                p = rng.uniform(-half + r_rob, half - r_rob, 2)
                if n_obstacles and np.any(np.linalg.norm(centers - p, axis=1) < radii + r_rob + min_spacing):
                    continue
                if chosen and np.min(np.linalg.norm(np.array(chosen) - p, axis=1)) < 2 * r_rob + min_spacing:
                    continue
                chosen.append(p)
            points.append(chosen)
        if all(len(c) == n_robots for c in points):
            break
    else:
        raise ValueError(
            f"random_scenario: could not place {n_robots} robots and {n_obstacles} obstacles in a "
            f"{arena_size} m arena with spacing {min_spacing} m; use a larger arena"
        )
    headings = rng.uniform(-np.pi, np.pi, n_robots)
    template.update(
        name=f"random:N={n_robots},obstacles={n_obstacles},seed={seed}",
        description=f"Random layout (seed {seed}) in a {arena_size:g} m square.",
        arena=[-half, half, -half, half],
        robots=[
            {"start": [float(s[0]), float(s[1]), float(h)], "goal": [float(g[0]), float(g[1])]}
            for s, g, h in zip(points[0], points[1], headings, strict=True)
        ],
        obstacles=[{"center": c.tolist(), "radius": float(r)} for c, r in zip(centers, radii, strict=True)],
        controllers={},
    )
    return scenario_from_dict(template, source=template["name"])
