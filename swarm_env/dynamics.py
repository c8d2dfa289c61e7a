"""Robot kinematics: the motion table, the exact step of eq. (8) and the disturbed step.

Everything here is a pure numpy function over arrays whose leading axes are free
(robots, switching sequences, episodes); the last axis of a pose is ``(x, y, theta)``.
The environment, the batched simulator, every controller and the evaluator call these
functions, so each equation of the seed exists exactly once in the code base.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

# Disturbance is re-exported: scenarios, tests and users have always imported it from here.
from swarm_env.disturbances import DISTRIBUTIONS, Disturbance

__all__ = [
    "DISTRIBUTIONS",
    "Disturbance",
    "Increments",
    "advance",
    "disturbed_advance",
    "disturbed_step",
    "draw_noise",
    "motion_increments",
    "motion_table",
    "step",
    "wrap_angle",
]

#: Below this |omega| (rad/s) the arc of eq. (8) is replaced by its straight-line limit.
_OMEGA_EPS = 1e-12
_OMEGA_EPS_ARRAY = np.array(_OMEGA_EPS)  # a 0-d operand is not converted at every call


def motion_table(wheels: np.ndarray, v_max: float, wheel_base: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear and angular speed of each motion from its wheel speeds, eq. (1).

    Args:
        wheels: ``(M, 2)`` wheel speeds ``[left, right]`` as fractions of ``v_max``.
        v_max: maximum wheel linear speed (m/s).
        wheel_base: inter-wheel distance ``d_iw`` (m).

    Returns:
        ``(v, omega)``, two ``(M,)`` arrays in m/s and rad/s.
    """
    wheels = np.asarray(wheels, dtype=np.float64) * v_max  # (M, 2)
    v_l, v_r = wheels[:, 0], wheels[:, 1]
    return (v_r + v_l) / 2.0, (v_r - v_l) / wheel_base


class Increments(NamedTuple):
    """One step of a constant motion in the robot's own frame: eq. (8) with the heading factored out.

    ``along`` and ``across`` are the displacement ahead of and to the left of the heading the
    step starts from, ``turn = T omega`` the heading change. They depend on the motion only,
    so a simulator computes them once per motion and a step is a rotation by the heading.
    """

    along: np.ndarray
    across: np.ndarray
    turn: np.ndarray


def motion_increments(v: np.ndarray, omega: np.ndarray, dt: float) -> Increments:
    """The increments of eq. (8) for motions ``(v, omega)`` (any broadcastable shapes).

    ``along = v sin(T omega) / omega``, ``across = v (1 - cos(T omega)) / omega``, written
    ``2 v sin^2(T omega / 2) / omega`` (no cancellation for small turns); straight-line limit
    ``(v T, 0)`` for ``|omega| <= 1e-12``.
    """
    v = np.asarray(v, dtype=np.float64)
    omega = np.asarray(omega, dtype=np.float64)
    turn = dt * omega
    turning = np.abs(omega) > _OMEGA_EPS_ARRAY
    safe = np.where(turning, omega, 1.0)
    half = np.sin(0.5 * turn)
    along = np.where(turning, v * np.sin(turn) / safe, v * dt)
    across = np.where(turning, 2.0 * v * half * half / safe, 0.0)
    return Increments(along, across, turn)


def advance(poses: np.ndarray, increments: Increments) -> np.ndarray:
    """Exact discretisation of the unicycle under a constant motion, eq. (8), from its increments.

    ``x+ = x + along cos(theta) - across sin(theta)``, ``y+ = y + along sin(theta) + across
    cos(theta)``, ``theta+ = theta + T omega``: the trigonometric expansion of
    ``v (sin(theta + T omega) - sin(theta)) / omega`` and ``v (cos(theta) - cos(theta + T omega)) / omega``.

    Args:
        poses: ``(..., 3)`` poses ``(x, y, theta)``.
        increments: of the applied motions, broadcastable to ``poses.shape[:-1]``.

    Returns:
        ``(..., 3)`` poses one sampling time later (heading not wrapped).
    """
    along, across, turn = increments
    theta = poses[..., 2]
    cos, sin = np.cos(theta), np.sin(theta)
    dx = along * cos - across * sin  # has the full broadcast shape of poses and increments
    # Filling a preallocated array is several times cheaper than stack(broadcast_arrays(...))
    # for the few-robot case.
    out = np.empty(dx.shape + (3,))
    out[..., 0] = poses[..., 0] + dx
    out[..., 1] = poses[..., 1] + (along * sin + across * cos)
    out[..., 2] = theta + turn
    return out


def step(poses: np.ndarray, v: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
    """Exact discretisation of the unicycle under a constant motion, eq. (8).

    Args:
        poses: ``(..., 3)`` poses ``(x, y, theta)``.
        v: linear speed, broadcastable to ``poses.shape[:-1]``.
        omega: angular speed, broadcastable to ``poses.shape[:-1]``.
        dt: sampling time ``T`` (s).

    Returns:
        ``(..., 3)`` poses one sampling time later (heading not wrapped).
    """
    return advance(poses, motion_increments(v, omega, dt))


def draw_noise(rng: np.random.Generator, shape: tuple[int, ...], distribution: str) -> np.ndarray:
    """Unit noise for ``shape`` robot-steps, ``shape + (3,)``: ``(d1, d2)`` and ``d3``.

    Bounded: ``(d1, d2)`` uniform in the unit disc, ``d3`` uniform in ``[-1, 1]``.
    Gaussian: three independent ``N(0, 1/9)`` values (so that ``magnitude`` is 3 sigma).
    Scaling by the magnitudes happens in :func:`disturbed_step`.
    """
    if distribution == "gaussian":
        return rng.standard_normal(shape + (3,)) / 3.0
    u = rng.random(shape + (3,))
    radius = np.sqrt(u[..., 0])
    angle = 2.0 * np.pi * u[..., 1]
    return np.stack([radius * np.cos(angle), radius * np.sin(angle), 2.0 * u[..., 2] - 1.0], axis=-1)


def disturbed_step(
    poses: np.ndarray,
    v: np.ndarray,
    omega: np.ndarray,
    dt: float,
    disturbance: Disturbance,
    noise: np.ndarray | None,
) -> np.ndarray:
    """One simulated step under the disturbance models of SPEC section 2.

    Args:
        poses: ``(..., 3)`` current poses.
        v, omega: speeds of the applied motions, broadcastable to ``poses.shape[:-1]``.
        dt: sampling time (s).
        disturbance: the disturbance.
        noise: ``(..., 3)`` unit noise from :func:`draw_noise` (ignored when inactive).

    Returns:
        ``(..., 3)`` next poses.
    """
    return disturbed_advance(poses, motion_increments(v, omega, dt), dt, disturbance, noise)


def disturbed_advance(
    poses: np.ndarray, increments: Increments, dt: float, disturbance: Disturbance, noise: np.ndarray | None
) -> np.ndarray:
    """:func:`disturbed_step` from the motions' increments (a simulator computes them once per motion).

    The kind's :class:`~swarm_env.disturbances.DisturbanceModel` displaces the positions;
    the heading disturbance ``d3`` is common to every kind: ``theta+ = theta + (1 + d3) T omega``.
    """
    nominal = advance(poses, increments)
    model = disturbance.model
    if noise is None or not model.active(disturbance.magnitude, disturbance.heading):
        return nominal
    position = model.displace(poses, nominal, disturbance.magnitude * noise[..., :2], dt)
    theta = poses[..., 2] + (1.0 + disturbance.heading * noise[..., 2]) * increments.turn
    return np.concatenate([position, theta[..., None]], axis=-1)


_PI = np.array(np.pi)
_TWO_PI = np.array(2.0 * np.pi)


def wrap_angle(theta: np.ndarray) -> np.ndarray:
    """Heading wrapped to ``[-pi, pi)``."""
    theta = np.asarray(theta)
    if theta.dtype == np.float64:
        # 0-d array operands skip the conversion of a Python float (a third of the cost of
        # each call on a few robots); the same values, but they would promote float32.
        return (theta + _PI) % _TWO_PI - _PI
    return (theta + np.pi) % (2.0 * np.pi) - np.pi
