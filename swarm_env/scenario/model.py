"""The scenario as validated data: the robot model, the :class:`Scenario` and its validator.

A scenario fixes the robot model (shared by all robots), the starts and goals, the circular
obstacles, the disturbance and optional per-controller settings (SPEC section 4).
:func:`scenario_from_dict` checks every field of a TOML-like table; a bad one raises
``ValueError`` naming the source, the field and the problem. Overrides
(:meth:`Scenario.with_overrides`, the env's keyword arguments) go through the same validator.
The ``[controllers.NAME]`` tables are kept as raw tables: the evaluator checks them where it
builds controllers (:func:`swarm_env.evaluation.registry.make_controller`), so that whether a
file is valid does not depend on which controllers are installed.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from functools import cached_property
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
    key_name,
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
#: Longest episode a scenario may ask for: 10^6 steps are 28 hours at the thesis's 0.1 s.
MAX_STEPS = 1_000_000
#: Largest magnitude of a length (m), a speed (m/s), a pose entry or a disturbance a scenario may hold:
#: observations are float32, whose resolution at 10^5 m is 8 mm, half a thesis robot's step.
MAX_MAGNITUDE = 1e5
#: Shortest largest displacement of one step ``a_1 T`` (m) of a robot that moves at all: the unit of progress.
MIN_STEP = 1e-12
#: Defaults of the ``[disturbance]`` keys, those of :class:`Disturbance`.
_DISTURBANCE_DEFAULTS = {f.name: f.default for f in dataclasses.fields(Disturbance)}
_DISTURBANCE_KEYS = tuple(_DISTURBANCE_DEFAULTS)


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

    Build one with :func:`~swarm_env.scenario.load_scenario`, a generator
    (:func:`~swarm_env.scenario.random_scenario`, ...) or :meth:`with_overrides`; all validate.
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
        if max_steps > MAX_STEPS:
            raise ValueError(f"max_steps: at most {MAX_STEPS}, got {max_steps}")
        goal_tolerance = check_number("goal_tolerance", raw["goal_tolerance"], positive=True)
        robot = _read_robot(raw["robot"])
        starts, goals = _read_robots(raw["robots"])
        centers, radii = _read_obstacles(raw.get("obstacles", []))
        disturbance = _read_disturbance(raw.get("disturbance", {}))
        controllers = _read_controllers(raw.get("controllers", {}))
        arena = _read_arena(raw["arena"]) if "arena" in raw else None
        _check_magnitudes(
            {"dt": dt, "goal_tolerance": goal_tolerance, "arena": arena or ()}
            | {f"robot.{k}": getattr(robot, k) for k in ("radius", "wheel_base", "wheel_radius", "v_max")}
            | {f"robots[{i}].start": s for i, s in enumerate(starts)}
            | {f"robots[{i}].goal": g for i, g in enumerate(goals)}
            | {f"obstacles[{j}].center": c for j, c in enumerate(centers)}
            | {f"obstacles[{j}].radius": r for j, r in enumerate(radii)}
            | {f"disturbance.{k}": getattr(disturbance, k) for k in ("magnitude", "heading")}
        )
        step = robot.max_speed * dt
        if robot.max_speed > 0 and not step > MIN_STEP:  # the progress reward is in units of this step
            raise ValueError(
                f"dt: {dt:g} s at the fastest motion's {robot.max_speed:g} m/s moves a robot {step:g} m per step, "
                f"below {MIN_STEP:g} m (robot.v_max or dt too small)"
            )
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
            arena=arena or _bounding_arena(starts, goals, centers, radii),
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
    values = {key: raw.get(key, _DISTURBANCE_DEFAULTS[key]) for key in _DISTURBANCE_KEYS}
    for key in ("kind", "distribution"):
        check_string(f"disturbance.{key}", values[key])
    # Disturbance checks the kind and the distribution against their registries.
    return Disturbance(**values)


def _read_controllers(raw: Any) -> dict[str, dict[str, Any]]:
    """``[controllers.<name>]`` tables, each a table of settings.

    Which names exist and which settings they take is the business of the controllers: the
    evaluator checks both when it builds one.
    """
    if not isinstance(raw, dict):
        raise ValueError(f"controllers: expected a table of [controllers.NAME] tables, got {raw!r}")
    controllers = {}
    for name, settings in raw.items():
        if not isinstance(settings, dict):
            raise ValueError(f"controllers.{key_name(name)}: expected a table of settings, got {settings!r}")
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


def _check_magnitudes(values: dict[str, Any]) -> None:
    """Every number at most :data:`MAX_MAGNITUDE` in absolute value (``values``: field -> number or numbers)."""
    for name, value in values.items():
        numbers = np.atleast_1d(np.asarray(value, dtype=np.float64))
        big = np.flatnonzero(np.abs(numbers) > MAX_MAGNITUDE)
        if big.size:
            raise ValueError(
                f"{name}: at most {MAX_MAGNITUDE:g} in magnitude, got {numbers[big[0]]:g} "
                "(beyond, the float32 observations lose precision or overflow)"
            )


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
