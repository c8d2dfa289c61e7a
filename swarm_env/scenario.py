"""Scenarios as validated data: the TOML format of SPEC section 4 and two seeded generators.

A scenario fixes the robot model (shared by all robots), the starts and goals, the circular
obstacles, the disturbance and optional per-controller settings. Files are parsed with
``tomllib`` and every field is checked; a bad file raises ``ValueError`` naming the file, the
field and the problem. Overrides (env keyword arguments) go through the same validator.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.dynamics import Disturbance, motion_table
from swarm_env.validation import (
    check_int,
    check_number,
    check_string,
    check_table,
    check_tables,
    check_vector,
    errors_from,
    is_range,
    parse_int,
    parse_int_range,
    parse_number,
)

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
_DEFAULT_DISTURBANCE = Disturbance()
_DISTURBANCE_KEYS = tuple(f.name for f in dataclasses.fields(Disturbance))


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
            "disturbance": {k: getattr(self.disturbance, k) for k in _DISTURBANCE_KEYS},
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


def scenario_from_dict(raw: dict[str, Any], source: str = "<dict>") -> Scenario:
    """Validate a raw TOML-like table and build the :class:`Scenario`.

    Raises:
        ValueError: ``"<source>: <field>: <problem>"`` for the first problem found.
    """
    with errors_from(source):
        check_table("", raw, _TOP_KEYS, _REQUIRED_TOP)
        name = check_string("name", raw["name"])
        description = check_string("description", raw.get("description", ""))
        dt = check_number("dt", raw["dt"], positive=True)
        max_steps = check_int("max_steps", raw["max_steps"], 1)
        goal_tolerance = check_number("goal_tolerance", raw["goal_tolerance"], positive=True)
        robot = _read_robot(raw["robot"])
        starts, goals = _read_robots(raw["robots"])
        centers, radii = _read_obstacles(raw.get("obstacles", []))
        disturbance = _read_disturbance(raw.get("disturbance", {}))
        controllers = _read_controllers(raw.get("controllers", {}))
        _check_layout(starts, goals, centers, radii, robot.radius)
        return Scenario(
            name=name,
            dt=dt,
            max_steps=max_steps,
            goal_tolerance=goal_tolerance,
            robot=robot,
            starts=starts,
            goals=goals,
            obstacle_centers=centers,
            obstacle_radii=radii,
            disturbance=disturbance,
            arena=_read_arena(raw["arena"]) if "arena" in raw else _bounding_arena(starts, goals, centers, radii),
            controllers=controllers,
            description=description,
            source=source,
        )


#: Index of the spinning motion: the safe fallback, never displaced by a multiplicative disturbance.
SAFE_MOTION = 0


def _read_robot(raw: Any) -> RobotModel:
    """The ``[robot]`` table; motion 0 must spin on the spot (the safe fallback)."""
    check_table("robot", raw, _ROBOT_KEYS, _ROBOT_KEYS)
    radius, wheel_base, wheel_radius, v_max = (
        check_number(f"robot.{key}", raw[key], positive=True)
        for key in ("radius", "wheel_base", "wheel_radius", "v_max")
    )
    motions_raw = raw["motions"]
    if not isinstance(motions_raw, list) or len(motions_raw) < 1:
        raise ValueError(f"robot.motions: expected a non-empty list of [left, right] pairs, got {motions_raw!r}")
    motions = []
    for i, m in enumerate(motions_raw):
        left, right = check_vector(f"robot.motions[{i}]", m, 2)
        if abs(left) > 1 or abs(right) > 1:
            raise ValueError(f"robot.motions[{i}]: wheel speeds are fractions of v_max in [-1, 1], got {m!r}")
        motions.append((left, right))
    if motions[SAFE_MOTION][0] + motions[SAFE_MOTION][1] != 0:
        raise ValueError(
            "robot.motions[0]: motion 0 is the safe fallback and must not translate (left = -right), "
            f"got {list(motions[0])!r}"
        )
    return RobotModel(radius, wheel_base, wheel_radius, v_max, tuple(motions))


def _read_robots(raw: Any) -> tuple[np.ndarray, np.ndarray]:
    """The ``[[robots]]`` tables: starts ``(N, 3)`` and goals ``(N, 2)``."""
    check_tables("robots", raw)
    if len(raw) < 1:
        raise ValueError("robots: a scenario needs at least one robot, got 0")
    starts, goals = [], []
    for i, r in enumerate(raw):
        check_table(f"robots[{i}]", r, ("start", "goal"), ("start", "goal"))
        starts.append(check_vector(f"robots[{i}].start", r["start"], 3))
        goals.append(check_vector(f"robots[{i}].goal", r["goal"], 2))
    return np.array(starts, dtype=np.float64).reshape(-1, 3), np.array(goals, dtype=np.float64).reshape(-1, 2)


def _read_obstacles(raw: Any) -> tuple[np.ndarray, np.ndarray]:
    """The ``[[obstacles]]`` tables: centres ``(K, 2)`` and radii ``(K,)``."""
    check_tables("obstacles", raw)
    centers, radii = [], []
    for j, o in enumerate(raw):
        check_table(f"obstacles[{j}]", o, ("center", "radius"), ("center", "radius"))
        centers.append(check_vector(f"obstacles[{j}].center", o["center"], 2))
        radii.append(check_number(f"obstacles[{j}].radius", o["radius"], positive=True))
    return np.array(centers, dtype=np.float64).reshape(-1, 2), np.array(radii, dtype=np.float64)


def _read_disturbance(raw: Any) -> Disturbance:
    """The ``[disturbance]`` table; absent keys take the defaults of :class:`Disturbance`."""
    check_table("disturbance", raw, _DISTURBANCE_KEYS)
    values = {key: raw.get(key, getattr(_DEFAULT_DISTURBANCE, key)) for key in _DISTURBANCE_KEYS}
    for key in ("kind", "distribution"):
        check_string(f"disturbance.{key}", values[key])
    # Disturbance checks the kind against the registry of disturbance models.
    return Disturbance(**values)


def _read_controllers(raw: Any) -> dict[str, dict[str, Any]]:
    """``[controllers.<name>]`` tables of registered controllers.

    Their values are checked by each controller's settings dataclass when it is built.
    """
    from swarm_env.evaluation.registry import settings_sections  # the registry imports this module

    check_table("controllers", raw, tuple(settings_sections()))
    controllers = {}
    for name, settings in raw.items():
        if not isinstance(settings, dict):
            raise ValueError(f"controllers.{name}: expected a table of settings, got {settings!r}")
        controllers[name] = dict(settings)
    return controllers


def _read_arena(raw: Any) -> tuple[float, float, float, float]:
    """``arena = [xmin, xmax, ymin, ymax]``."""
    xmin, xmax, ymin, ymax = check_vector("arena", raw, 4)
    if xmin >= xmax or ymin >= ymax:
        raise ValueError(
            f"arena: expected [xmin, xmax, ymin, ymax] with xmin < xmax and ymin < ymax, got {[xmin, xmax, ymin, ymax]}"
        )
    return (xmin, xmax, ymin, ymax)


def _check_layout(starts: np.ndarray, goals: np.ndarray, centers: np.ndarray, radii: np.ndarray, radius: float) -> None:
    """Starts and goals free of obstacles and of each other (true geometry, SPEC section 3)."""
    for label, points in (("start", starts[:, :2]), ("goal", goals)):
        for j, (c, r) in enumerate(zip(centers, radii, strict=True)):
            dist = np.linalg.norm(points - c, axis=1)
            for i in np.flatnonzero(dist < r + radius):
                raise ValueError(
                    f"robots[{i}].{label}: {points[i].tolist()} is inside obstacles[{j}] (distance {dist[i]:.4f} m "
                    f"< obstacle radius + robot radius = {r + radius:.4f} m)"
                )
        for i in range(len(points)):
            for k in range(i + 1, len(points)):
                dist = float(np.linalg.norm(points[i] - points[k]))
                if dist < 2 * radius:
                    raise ValueError(
                        f"robots[{k}].{label}: overlaps robots[{i}].{label} "
                        f"(distance {dist:.4f} m < 2 x robot radius = {2 * radius:.4f} m)"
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
            name ``"random:N=6,obstacles=3,seed=4"`` (keys of :func:`random_scenario`) or
            ``"thesis_like:seed=7"`` (keys ``seed``, ``obstacles``, ``radius``, ``offset`` of
            :func:`thesis_like_scenario`), or a
            :class:`Scenario` (returned as is). A generator name with a range
            (``seed=0..99``) names many scenarios: expand it with :func:`expand_scenarios`.

    Raises:
        ValueError: unknown name, a directory, unreadable TOML or any invalid field.
    """
    if isinstance(name_or_path, Scenario):
        return name_or_path
    text = str(name_or_path)
    if _generator(text) == "thesis_like":
        return thesis_like_scenario(**_parse_random_name(text))
    if _is_generator_name(text):
        return random_scenario(**_parse_random_name(text))
    path = _scenario_path(text)
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path}: invalid TOML: {err}") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"scenario {text!r}: cannot read {path}: {err}") from None
    return scenario_from_dict(raw, source=str(path))


def _scenario_path(text: str) -> Path:
    """The TOML file a scenario name or path stands for; a built-in name wins over a folder."""
    choices = (
        f"a built-in name ({', '.join(builtin_scenarios())}), a TOML file "
        "or a 'random:...' or 'thesis_like:...' generator name"
    )
    if not text.strip():
        raise ValueError(f"scenario {text!r}: empty name; expected {choices}")
    path = Path(text)
    if path.is_file():
        return path
    builtin = _builtin_dir() / f"{text}.toml"
    if not path.suffix and builtin.is_file():
        return builtin
    if path.is_dir():
        raise ValueError(f"scenario {text!r}: {path} is a directory; expected {choices}")
    if not path.suffix:
        raise ValueError(
            f"scenario {text!r}: not a built-in name, not a file, and not a generator name; expected {choices}"
        )
    raise ValueError(f"scenario {text!r}: file not found")


#: Fields of a generator name: key -> (keyword of random_scenario, lowest integer or None for a
#: real number, whether a real must be > 0).
_RANDOM_FIELDS: dict[str, tuple[str, int | None, bool]] = {
    "N": ("n_robots", 1, False),
    "obstacles": ("n_obstacles", 0, False),
    "seed": ("seed", 0, False),
    "arena": ("arena_size", None, True),
    "spacing": ("min_spacing", None, False),
}


#: Fields of a ``thesis_like:`` name (see :func:`thesis_like_scenario`), as in ``_RANDOM_FIELDS``.
_THESIS_LIKE_FIELDS: dict[str, tuple[str, int | None, bool]] = {
    "seed": ("seed", 0, False),
    "obstacles": ("n_obstacles", 0, False),
    "radius": ("obstacle_radius", None, True),
    "offset": ("max_offset", None, False),
}


def _generator(text: str) -> str | None:
    """The generator a scenario name calls (``"random"``, ``"thesis_like"``), or ``None``."""
    for prefix in ("random", "thesis_like"):
        if text == prefix or text.startswith(prefix + ":"):
            return prefix
    return None


def _is_generator_name(text: str) -> bool:
    return _generator(text) is not None


def _generator_fields(text: str) -> dict[str, tuple[str, int | None, bool]]:
    return _THESIS_LIKE_FIELDS if _generator(text) == "thesis_like" else _RANDOM_FIELDS


def _split_random_name(text: str) -> list[tuple[str, str]]:
    """``"random:N=6,seed=4"`` -> ``[("N", "6"), ("seed", "4")]``, keys checked (any generator)."""
    fields = _generator_fields(text)
    items = []
    for item in filter(None, text.partition(":")[2].split(",")):
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or key not in fields:
            raise ValueError(f"scenario {text!r}: {item!r}: expected key=value with key in {sorted(fields)}")
        items.append((key, value.strip()))
    return items


def _parse_random_name(text: str) -> dict[str, Any]:
    """``"random:N=6,obstacles=3,seed=4"`` -> keyword arguments of the generator it names.

    Counts and seeds must be written as integers: ``N=3.7`` is an error, not 3 robots.
    """
    fields = _generator_fields(text)
    kwargs: dict[str, Any] = {}
    with errors_from(f"scenario {text!r}"):
        for key, value in _split_random_name(text):
            keyword, low, positive = fields[key]
            if low is None:
                kwargs[keyword] = parse_number(key, value, positive=positive)
            elif is_range(value):
                count = len(parse_int_range(key, value, low))
                raise ValueError(
                    f"{key}: {value!r} is a range of {count} scenarios; expand the name first "
                    "(swarm_env.scenario.expand_scenarios) and load each"
                )
            else:
                kwargs[keyword] = parse_int(key, value, low)
    return kwargs


def expand_scenarios(name: str) -> list[str]:
    """The scenario names a name with a range stands for (SPEC section 9).

    ``"random:N=3,obstacles=2,seed=0..99"`` gives the 100 names ``...,seed=0`` to
    ``...,seed=99`` (inclusive range). One integer field (``N``, ``obstacles``, ``seed``) may
    carry a range ``A..B``. A name without a range (a built-in name, a path) is returned alone.

    Raises:
        ValueError: a bad range (``5..2``, ``1..``, a range on a real field, two ranges), or a
            bad field of the generator name.
    """
    if not _is_generator_name(name):
        return [name]
    items = _split_random_name(name)
    ranged = [i for i, (_, value) in enumerate(items) if is_range(value)]
    if not ranged:
        _parse_random_name(name)
        return [name]
    with errors_from(f"scenario {name!r}"):
        if len(ranged) > 1:
            keys = [items[i][0] for i in ranged]
            raise ValueError(f"{', '.join(keys)}: only one field may carry a range A..B, got {len(keys)}")
        key, value = items[ranged[0]]
        fields = _generator_fields(name)
        low = fields[key][1]
        if low is None:
            integers = ", ".join(k for k, spec in fields.items() if spec[1] is not None)
            raise ValueError(f"{key}: a range A..B needs an integer field ({integers}), got {value!r}")
        values = parse_int_range(key, value, low)
    names = []
    for v in values:
        expanded = list(items)
        expanded[ranged[0]] = (key, str(v))
        names.append(f"{_generator(name)}:" + ",".join(f"{k}={x}" for k, x in expanded))
    _parse_random_name(names[0])  # the other fields, checked once: they are the same in every name
    return names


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
    """Up to ``count`` positions (2000 draws at most) clear of the obstacles and of each other."""
    chosen: list[np.ndarray] = []
    for _ in range(2000):
        if len(chosen) == count:
            break
        p = rng.uniform(-half + r_rob, half - r_rob, 2)
        if len(radii) and np.any(np.linalg.norm(centers - p, axis=1) < radii + r_rob + min_spacing):
            continue
        if chosen and np.min(np.linalg.norm(np.array(chosen) - p, axis=1)) < 2 * r_rob + min_spacing:
            continue
        chosen.append(p)
    return chosen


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
