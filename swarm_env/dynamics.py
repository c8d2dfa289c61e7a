"""Robot kinematics: the motion table, the exact step of eq. (8) and the disturbed step.

Everything here is a pure numpy function over arrays whose leading axes are free
(robots, switching sequences, episodes); the last axis of a pose is ``(x, y, theta)``.
The environment, the batched simulator, every controller and the evaluator call these
functions, so each equation of the seed exists exactly once in the code base.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

# Disturbance is re-exported: scenarios, tests and users import it from here.
from swarm_env.disturbances import Disturbance
from swarm_env.noise import noise_distribution

__all__ = [
    "Disturbance",
    "Increments",
    "Stepper",
    "advance",
    "disturb",
    "disturbed_advance",
    "disturbed_step",
    "draw_noise",
    "motion_increments",
    "motion_table",
    "rotation_factors",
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


def rotation_factors(increments: Increments, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """The increments as the factors of :class:`Stepper`'s rotation: ``[[along, along], [-across, across]]``.

    Multiplied by ``[[cos, sin], [sin, cos]]`` of the heading and summed over the first axis,
    they give eq. (8)'s ``(dx, dy)``. ``-across`` is exact and ``a + (-b)`` is ``a - b`` bit
    for bit, so this is the arithmetic of the expanded equation, in two array operations.

    Args:
        increments: of the motions.
        shape: the trailing shape to broadcast them to (default: that of ``along`` and ``across``).

    Returns:
        ``(2, 2) + shape``.
    """
    along, across = increments.along, increments.across
    if shape is None:
        shape = np.broadcast(along, across).shape
    factors = np.empty((2, 2) + shape)
    factors[0] = along
    factors[1, 1] = across
    np.negative(factors[1, 1, ...], factors[1, 0, ...])  # (the Ellipsis keeps 0-d entries views)
    return factors


class Stepper:
    """Exact discretisation of the unicycle under a constant motion, eq. (8), in place on fixed poses.

    ``x+ = x + along cos(theta) - across sin(theta)``, ``y+ = y + along sin(theta) + across
    cos(theta)``, ``theta+ = theta + T omega``: the trigonometric expansion of
    ``v (sin(theta + T omega) - sin(theta)) / omega`` and ``v (cos(theta) - cos(theta + T omega)) / omega``,
    with the motion's increments (:func:`motion_increments`) as :func:`rotation_factors`.

    The one implementation of eq. (8): :func:`advance` and :func:`step` build a stepper per
    call; a simulator keeps one over its pose buffer, as the views and the scratch are made
    here, once (a step of a few robots costs numpy's per-call overhead, about 0.4 us a call,
    not arithmetic).

    Args:
        rows: ``(3, ...)`` float64 poses ``(x, y, theta)`` (coordinates first), stepped in place.
    """

    def __init__(self, rows: np.ndarray) -> None:
        shape = rows.shape[1:]
        self.rows = rows
        self._positions, self._theta = rows[:2], rows[2, ...]  # views, 0-d ones included
        self._trig = np.empty((2, 2) + shape)  # [[cos, sin], [sin, cos]] of the headings
        self._cos, self._sin = self._trig[0, 0, ...], self._trig[0, 1, ...]
        self._sin_copy, self._cos_copy = self._trig[1, 0, ...], self._trig[1, 1, ...]
        self._products = np.empty((2, 2) + shape)
        self._along_terms, self._across_terms = self._products[0], self._products[1]
        self._delta = np.empty((2,) + shape)

    def advance(self, factors: np.ndarray, turn: np.ndarray) -> None:
        """One step of eq. (8), heading not wrapped.

        Args:
            factors: :func:`rotation_factors` of the applied motions, ``(2, 2)`` then a shape
                broadcastable to the poses'.
            turn: ``T omega`` of the applied motions, broadcastable to the poses' shape.
        """
        theta = self._theta
        np.cos(theta, self._cos)
        np.sin(theta, self._sin)
        self._sin_copy[...] = self._sin
        self._cos_copy[...] = self._cos
        np.multiply(factors, self._trig, self._products)
        np.add(self._along_terms, self._across_terms, self._delta)  # (dx, dy)
        np.add(self._positions, self._delta, self._positions)
        np.add(theta, turn, theta)


def advance(poses: np.ndarray, increments: Increments) -> np.ndarray:
    """Eq. (8) from the motions' increments (:class:`Stepper`), as a new array.

    Args:
        poses: ``(..., 3)`` poses ``(x, y, theta)``.
        increments: of the applied motions, broadcastable to ``poses.shape[:-1]``.

    Returns:
        ``(..., 3)`` poses one sampling time later (heading not wrapped), of the full
        broadcast shape of the poses and the increments.
    """
    poses = np.asarray(poses)
    shape = np.broadcast(poses[..., 0], increments.along, increments.across, increments.turn).shape
    out = np.empty(shape + (3,))
    rows = out.transpose((len(shape), *range(len(shape))))  # (3, ...) view of the result
    rows[...] = poses.transpose((poses.ndim - 1, *range(poses.ndim - 1)))
    Stepper(rows).advance(rotation_factors(increments, shape), increments.turn)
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

    The registered distribution draws it (:meth:`swarm_env.noise.NoiseDistribution.draw`):
    bounded, ``(d1, d2)`` uniform in the unit disc and ``d3`` uniform in ``[-1, 1]``; gaussian,
    three independent ``N(0, 1/9)`` values (so that ``magnitude`` is 3 sigma). Scaling by the
    magnitudes happens in :func:`disturbed_step`.
    """
    return noise_distribution(distribution).draw(rng, shape)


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
    """:func:`disturbed_step` from the motions' increments (a simulator computes them once per motion)."""
    return disturb(poses, advance(poses, increments), increments.turn, dt, disturbance, noise)


def disturb(
    poses: np.ndarray,
    nominal: np.ndarray,
    turn: np.ndarray,
    dt: float,
    disturbance: Disturbance,
    noise: np.ndarray | None,
) -> np.ndarray:
    """The disturbed step of SPEC section 2, from the undisturbed one.

    The kind's :class:`~swarm_env.disturbances.DisturbanceModel` displaces the positions;
    the heading disturbance ``d3`` is common to every kind: ``theta+ = theta + (1 + d3) T omega``.

    Args:
        poses: ``(..., 3)`` poses before the step.
        nominal: ``(..., 3)`` poses after the undisturbed step, eq. (8) (returned when the
            disturbance is inactive).
        turn: ``T omega`` of the applied motions.
        dt, disturbance, noise: as for :func:`disturbed_step`.
    """
    model = disturbance.model
    if noise is None or not model.active(disturbance.magnitude, disturbance.heading):
        return nominal
    position = model.displace(poses, nominal, disturbance.magnitude * noise[..., :2], dt)
    theta = poses[..., 2] + (1.0 + disturbance.heading * noise[..., 2]) * turn
    return np.concatenate([position, theta[..., None]], axis=-1)


_PI = np.array(np.pi)
_TWO_PI = np.array(2.0 * np.pi)


def wrap_angle(theta: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Heading wrapped to ``[-pi, pi)``; into the array ``out`` when given (``out=theta`` wraps in place)."""
    theta = np.asarray(theta)
    if theta.dtype != np.float64:
        return np.subtract(np.remainder(np.add(theta, np.pi, out), 2.0 * np.pi, out), np.pi, out)
    # 0-d array operands skip the conversion of a Python float (a third of the cost of each
    # call on a few robots); the same values, but they would promote float32.
    if out is None:
        return (theta + _PI) % _TWO_PI - _PI
    np.add(theta, _PI, out)
    np.remainder(out, _TWO_PI, out)
    return np.subtract(out, _PI, out)
