"""Peers nobody here wrote: navground's ORCA, HRVO, social-force and human-like behaviours (SPEC section 15).

Per robot and step, a navground 0.7.0 behaviour (``Behavior.make_type``: ``ORCA``, ``HRVO``,
``SocialForce``, ``HL``) with navground's two-wheel differential-drive kinematics
(``TwoWheelsDifferentialDriveKinematics``: ``max_speed = v_max``, ``wheel_axis = d_iw``) and the
robot's radius computes a command ``(v, omega)`` from the true poses: its own pose and target (the
goal), every other robot as a ``Neighbor`` (position, radius, velocity), every obstacle as a
``Disc``. :class:`NavgroundTeam` holds those behaviours; :class:`NavgroundController` maps the
commands to the finite motion set, and ``swarm-peers`` (:mod:`baselines.experiments.peers`)
applies them as they are, the continuous-control reference.

**How a robot is shown to navground.** navground's behaviours drive forwards. The thesis robot's
only moving motion runs backwards (motion 1, ``v = -0.17`` m/s), so where the fastest motion of
the set has ``v < 0`` the behaviour sees the robot turned by ``pi``: forwards for navground is
backwards for the robot, and a command's speed ``v`` is the robot's ``-v``. The angular speed is
the same in both frames.

**State.** A behaviour's twist is the command it issued last, as if actuated (navground's
``assume_cmd_is_actuated``, its default, keeps that command as ``actuated_twist``), so one that
relaxes its speed towards the optimal one (HL, social force) gets up to speed although the
motion set cannot follow each command. Positions are the true ones at every step; a neighbour's velocity
is its displacement over the last step divided by ``T`` (what a sensor measures, the
disturbance included; zero at the first step).

**Snapping to the motion set** (:func:`snap`): the motion whose one-step position, eq. (8), is
nearest the position the command reaches in one step along the exact unicycle arc. The heading
is not compared: the motion set may turn one way only, and every heading is reached by spinning.
Ties (within :data:`TIE_M`) go to the spinning motion, the safe one; among other tied motions,
to the smallest heading error. So a command that does not move is a spin, and so is one that
moves less than about half a moving motion's step: for the thesis robot a straight command
snaps to the backward arc only beyond ``|v| = |c|^2 / (2 |c_x| T) = 0.085`` m/s (``c`` the arc's
one-step chord, ``a_1 / 2`` to within 0.1 %); slower commands spin.

navground is imported with this module, which the registry imports only when one of these names
is used: the package works without navground, ``swarm-eval --controller all`` leaves these out
when it is missing, and naming one of them raises a ``ValueError`` naming the extra ``peers``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.dynamics import step, wrap_angle
from swarm_env.evaluation.controller import Controller, Metric, Plan, build_settings
from swarm_env.scenario import SAFE_MOTION, Scenario
from swarm_env.validation import check_number

try:
    import navground.core as nav
except ImportError:
    # A ValueError, as the registry reports a controller that cannot load: the message names the extra.
    raise ValueError(
        "navground is not installed; the controllers hl, hrvo, orca and social-force need it: "
        "pip install -e '.[peers]' (navground==0.7.0)"
    ) from None

#: Our controller names -> navground's behaviour types.
BEHAVIOURS = {"orca": "ORCA", "hrvo": "HRVO", "social-force": "SocialForce", "hl": "HL"}
#: navground behaviours whose ``tau`` is a relaxation time (setting ``relaxation_time``).
RELAXING = ("HL", "SocialForce")
#: Distance (m) below which two candidate positions tie in :func:`snap`.
TIE_M = 1e-9


@dataclass(frozen=True)
class PeerSettings:
    """Settings of the navground behaviours (``[controllers.orca]``, ``[controllers.hrvo]``, ...)."""

    sensing_horizon: float = 5.0
    """navground's Behavior.horizon (m): how far around the robot neighbours and obstacles are considered."""
    safety_margin: float = 0.0
    """navground's Behavior.safety_margin (m): the clearance the behaviour keeps from neighbours and obstacles."""
    optimal_speed: float | None = None
    """navground's Behavior.optimal_speed (m/s); None: a_1, the largest linear speed of a motion."""
    target_tolerance: float | None = None
    """Distance to the goal (m) at which the behaviour stops; None: half the scenario's goal tolerance."""
    relaxation_time: float | None = None
    """navground's tau (s) of hl and social-force, the time to relax towards the desired velocity; None: navground's."""

    def __post_init__(self) -> None:
        check_number("sensing_horizon", self.sensing_horizon, positive=True)
        check_number("safety_margin", self.safety_margin)
        if self.optimal_speed is not None:
            check_number("optimal_speed", self.optimal_speed, positive=True)
        if self.target_tolerance is not None:
            check_number("target_tolerance", self.target_tolerance, positive=True)
        if self.relaxation_time is not None:
            check_number("relaxation_time", self.relaxation_time, positive=True)


def presentation_sign(scenario: Scenario) -> float:
    """``+1`` when navground sees the robot's own heading, ``-1`` when it sees it turned by ``pi``.

    ``-1`` where the fastest motion of the set drives backwards (the thesis robot's motion 1).
    """
    v = scenario.robot.v
    return -1.0 if v[int(np.argmax(np.abs(v)))] < 0 else 1.0


class NavgroundTeam:
    """One navground behaviour per robot, stepped from the true poses: the command of every robot.

    Args:
        behaviour: a navground behaviour type (``"ORCA"``, ``"HRVO"``, ``"SocialForce"``, ``"HL"``).
        scenario: the scenario (robot model, goals, obstacles, ``T``).
        settings: the behaviours' settings.

    Raises:
        ValueError: a behaviour type navground does not have, or ``relaxation_time`` for one without it.
    """

    def __init__(self, behaviour: str, scenario: Scenario, settings: PeerSettings) -> None:
        if behaviour not in nav.Behavior.types:
            known = sorted(BEHAVIOURS.values())
            raise ValueError(f"behaviour: navground has no {behaviour!r}; expected one of {known}")
        if settings.relaxation_time is not None and behaviour not in RELAXING:
            given = settings.relaxation_time
            raise ValueError(f"relaxation_time: {behaviour} has none (only {sorted(RELAXING)} do); got {given!r}")
        self.behaviour = behaviour
        self.scenario = scenario
        self.settings = settings
        self.sign = presentation_sign(scenario)
        self.reset()

    def reset(self) -> None:
        """Fresh behaviours at rest (navground behaviours keep state between commands)."""
        sc, s = self.scenario, self.settings
        robot = sc.robot
        tolerance = 0.5 * sc.goal_tolerance if s.target_tolerance is None else s.target_tolerance
        self.obstacles = [nav.Disc(c, r) for c, r in zip(sc.obstacle_centers, sc.obstacle_radii, strict=True)]
        self.behaviours = []
        for goal in sc.goals:
            b = nav.Behavior.make_type(self.behaviour)
            b.kinematics = nav.kinematics.TwoWheelsDifferentialDriveKinematics(
                max_speed=robot.v_max, wheel_axis=robot.wheel_base
            )
            b.radius = robot.radius
            b.horizon = s.sensing_horizon
            b.safety_margin = s.safety_margin
            b.optimal_speed = robot.max_speed if s.optimal_speed is None else s.optimal_speed
            b.target = nav.Target.Point(goal, tolerance)
            if s.relaxation_time is not None:
                b.set("tau", s.relaxation_time)
            self.behaviours.append(b)
        self.previous: np.ndarray | None = None

    def commands(self, poses: np.ndarray) -> np.ndarray:
        """``(N, 2)`` commands ``(v, omega)`` in the robot's own frame, within the wheel-speed limits.

        Args:
            poses: ``(N, 3)`` true poses.
        """
        sc = self.scenario
        velocities = np.zeros((sc.n_robots, 2)) if self.previous is None else (poses[:, :2] - self.previous) / sc.dt
        self.previous = poses[:, :2].copy()
        radius = sc.robot.radius
        neighbours = [nav.Neighbor(poses[i, :2], radius, velocities[i], i) for i in range(sc.n_robots)]
        relative, shown = nav.Frame.relative, np.pi if self.sign < 0 else 0.0
        out = np.empty((sc.n_robots, 2))
        for i, b in enumerate(self.behaviours):
            b.pose = nav.Pose2(poses[i, :2], float(poses[i, 2]) + shown)
            b.twist = b.actuated_twist
            state = b.environment_state
            if isinstance(state, nav.GeometricState):
                state.neighbors = neighbours[:i] + neighbours[i + 1 :]
                state.static_obstacles = self.obstacles
            cmd = b.compute_cmd(sc.dt, relative, True)
            out[i] = self.sign * float(cmd.velocity[0]), float(cmd.angular_speed)
        return out


def snap(poses: np.ndarray, commands: np.ndarray, scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """The motion of each robot nearest its command, and the distance between where each goes.

    The rule of the module docstring: nearest one-step position, ties to the spin, then to the
    smallest heading error.

    Args:
        poses: ``(N, 3)`` poses.
        commands: ``(N, 2)`` ``(v, omega)`` in the robot's own frame.
        scenario: the robot model and ``T``.

    Returns:
        ``(motions, error)``: ``(N,)`` motion indices and ``(N,)`` distances (m) between the
        command's one-step position and the chosen motion's.
    """
    robot = scenario.robot
    target = step(poses, commands[:, 0], commands[:, 1], scenario.dt)  # (N, 3)
    reached = step(poses[:, None, :], robot.v[None], robot.omega[None], scenario.dt)  # (N, M, 3)
    distance = np.linalg.norm(reached[..., :2] - target[:, None, :2], axis=-1)  # (N, M)
    heading = np.abs(wrap_angle(reached[..., 2] - target[:, None, 2]))  # (N, M)
    tied = distance <= distance.min(axis=1, keepdims=True) + TIE_M
    key = np.where(tied, heading, np.inf)
    key[:, SAFE_MOTION] = np.where(tied[:, SAFE_MOTION], -1.0, np.inf)
    motions = np.argmin(key, axis=1)
    return motions, distance[np.arange(len(poses)), motions]


class NavgroundController(Controller):
    """A navground behaviour per robot, its command snapped to the finite motion set (:func:`snap`).

    Subclasses name the behaviour: ``orca``, ``hrvo``, ``social-force``, ``hl``. The plan reports
    ``snap_error``, the mean over robot-steps of the distance (m) between the command's one-step
    position and the applied motion's.

    Args:
        scenario: a :class:`Scenario`, a built-in name or a path.
        settings: :class:`PeerSettings` overrides.

    Raises:
        ValueError: an invalid setting.
    """

    settings_class = PeerSettings
    #: Where ``swarm-eval --actuation continuous`` finds the commands applied as they are.
    continuous_reference = "baselines.peers_continuous"

    def __init__(self, scenario: Scenario | str | Path, **settings: Any) -> None:
        super().__init__(scenario)
        self.settings = build_settings(self.settings_class, self.name, self.scenario, settings)
        self.team = NavgroundTeam(BEHAVIOURS[self.name], self.scenario, self.settings)

    def reset(self) -> None:
        super().reset()
        self.team.reset()

    def plan(self, poses: np.ndarray) -> Plan:
        motions, error = snap(poses, self.team.commands(poses), self.scenario)
        cost = float(np.sum((poses[:, :2] - self.scenario.goals) ** 2))
        metrics = {"snap_error": Metric(float(error.sum()), "rate", 5)}
        return Plan(motions[:, None].astype(np.int64), cost, "optimal", info={"metrics": metrics})


class ORCAController(NavgroundController):
    """navground's ORCA (optimal reciprocal collision avoidance, RVO2 inside), snapped to the motions."""

    name = "orca"


class HRVOController(NavgroundController):
    """navground's HRVO (hybrid reciprocal velocity obstacles), snapped to the motions."""

    name = "hrvo"


class SocialForceController(NavgroundController):
    """navground's social-force model (Helbing and Molnar), snapped to the motions."""

    name = "social-force"


class HLController(NavgroundController):
    """navground's HL, the human-like behaviour (Guzzi et al. 2013), snapped to the motions."""

    name = "hl"
