"""Disturbance models of SPEC section 2: one class per kind, each an entry point.

A kind says how a step is displaced (the simulator) and how far it can be displaced (the
controllers' ``D_M`` per motion and ``Sigma_D``). Every kind, ours included, is an entry point
of the group ``swarm_env.disturbances`` (``name = "module:Class"``, the name being the kind
that scenarios and the CLI use). Everything that needs a kind asks :func:`disturbance_model`:
:class:`Disturbance` (the scenario's record of kind, distribution and magnitudes), the
simulator :func:`swarm_env.dynamics.disturbed_step`, the scenario loader and the CLI choices.
Adding a kind is one subclass of :class:`DisturbanceModel` and one entry-point line.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from swarm_env.noise import NoiseDistribution, noise_distribution
from swarm_env.plugins import Plugins, instance_of_subclass
from swarm_env.validation import check_number


class DisturbanceModel(ABC):
    """One kind of disturbance. Instances hold no state; the magnitudes come as arguments.

    Its name (``[disturbance] kind = "..."``) is that of its entry point.
    """

    def active(self, magnitude: float, heading: float) -> bool:
        """Whether the simulator needs random numbers at all."""
        return magnitude > 0 or heading > 0

    @abstractmethod
    def displace(self, poses: np.ndarray, nominal: np.ndarray, d: np.ndarray, dt: float) -> np.ndarray:
        """Disturbed positions ``(..., 2)`` after one step.

        Args:
            poses: ``(..., 3)`` poses before the step.
            nominal: ``(..., 3)`` poses after the undisturbed step, eq. (8).
            d: ``(..., 2)`` noise already scaled by the magnitude.
            dt: sampling time ``T`` (s).
        """

    @abstractmethod
    def displacement_bound(self, magnitude: float, v: np.ndarray, dt: float) -> np.ndarray:
        """Per-motion bound ``D_M`` (m per step) on the position error, ``(M,)`` from the speeds ``v``.

        For a gaussian distribution the same formula gives the 3-sigma value.
        """

    def variance(self, magnitude: float, distribution: str, v: np.ndarray, dt: float) -> np.ndarray:
        """Per-motion, per-axis position variance ``Sigma_D`` added in one step, ``(M,)``.

        The noise distribution turns the bound into a variance (:meth:`NoiseDistribution.variance`):
        gaussian ``(D_M / 3)^2`` (``magnitude`` is 3 sigma), bounded ``D_M^2 / 4`` (a disc).
        """
        return noise_distribution(distribution).variance(self.displacement_bound(magnitude, v, dt))

    def motion_profile(self, v: np.ndarray, dt: float) -> np.ndarray:
        """How the bound depends on the motion: ``(M,)`` factors, the largest 1 (all 0: never displaced).

        A single number given as a bound (a controller's ``disturbance_bound``) is the bound of
        the most displaced motion; the others get it times their factor
        (:meth:`Disturbance.per_motion`). The shape of this kind's own :meth:`displacement_bound`
        at unit magnitude, so a new kind needs nothing more.
        """
        bound = self.displacement_bound(1.0, v, dt)
        top = float(np.max(bound, initial=0.0))
        return bound / top if top > 0 else np.zeros_like(bound)


class NoDisturbance(DisturbanceModel):
    """The nominal step, eq. (8): no random numbers, no bounds."""

    def active(self, magnitude: float, heading: float) -> bool:
        """Never: the magnitudes of a ``none`` disturbance are kept for the record only."""
        return False

    def displace(self, poses: np.ndarray, nominal: np.ndarray, d: np.ndarray, dt: float) -> np.ndarray:
        """The nominal positions."""
        return nominal[..., :2]

    def displacement_bound(self, magnitude: float, v: np.ndarray, dt: float) -> np.ndarray:
        """Zero in every motion."""
        return np.zeros_like(np.asarray(v, dtype=np.float64))

    def motion_profile(self, v: np.ndarray, dt: float) -> np.ndarray:
        """``|v_sigma| / a_1``: a bound set for a disturbance the simulation does not draw is the seed's, eq. (6)."""
        return _speed_profile(v)


class MultiplicativeDisturbance(DisturbanceModel):
    """Eq. (5)/(6): ``p+ = p + (1 + d1) Delta + d2 Delta_perp``, relative to the nominal move.

    A motion that does not translate (``v = 0``) is never displaced: spinning is always safe.
    """

    def displace(self, poses: np.ndarray, nominal: np.ndarray, d: np.ndarray, dt: float) -> np.ndarray:
        """Nominal displacement scaled by ``1 + d1`` plus ``d2`` times its 90-degree rotation."""
        delta = nominal[..., :2] - poses[..., :2]  # (..., 2)
        delta_perp = np.stack([-delta[..., 1], delta[..., 0]], axis=-1)
        return poses[..., :2] + (1.0 + d[..., :1]) * delta + d[..., 1:2] * delta_perp

    def displacement_bound(self, magnitude: float, v: np.ndarray, dt: float) -> np.ndarray:
        """``magnitude * |v_sigma| * T``: the seed's ``sigma(k) D_M`` (0 for a spinning motion)."""
        return magnitude * np.abs(np.asarray(v, dtype=np.float64)) * dt

    def motion_profile(self, v: np.ndarray, dt: float) -> np.ndarray:
        """``|v_sigma| / a_1``: the displacement scales with the speed (0 for a spinning motion)."""
        return _speed_profile(v)


class AdditiveDisturbance(DisturbanceModel):
    """Eq. (7): ``p+ = p + Delta + T d``, an external push (m/s) present in every motion."""

    def displace(self, poses: np.ndarray, nominal: np.ndarray, d: np.ndarray, dt: float) -> np.ndarray:
        """Nominal positions pushed by ``T d``."""
        return nominal[..., :2] + dt * d

    def displacement_bound(self, magnitude: float, v: np.ndarray, dt: float) -> np.ndarray:
        """``magnitude * T`` in every motion, spinning included."""
        return np.full_like(np.asarray(v, dtype=np.float64), magnitude * dt)

    def motion_profile(self, v: np.ndarray, dt: float) -> np.ndarray:
        """1 in every motion: the push does not depend on the motion, spinning included."""
        return np.ones_like(np.asarray(v, dtype=np.float64))


def _speed_profile(v: np.ndarray) -> np.ndarray:
    """``|v_sigma| / max |v|`` (all 0 when no motion translates)."""
    speed = np.abs(np.asarray(v, dtype=np.float64))
    top = float(np.max(speed, initial=0.0))
    return speed / top if top > 0 else np.zeros_like(speed)


DISTURBANCES: Plugins[DisturbanceModel] = Plugins(
    "swarm_env.disturbances",
    "disturbance.kind",
    "kind",
    instance_of_subclass(DisturbanceModel),
    "a DisturbanceModel subclass",
)


def disturbance_kinds() -> tuple[str, ...]:
    """Registered kinds, sorted (nothing is imported)."""
    return tuple(DISTURBANCES.names())


def disturbance_model(kind: str) -> DisturbanceModel:
    """The model registered as ``kind``.

    Raises:
        ValueError: ``"disturbance.kind: unknown kind ..."`` naming the registered ones.
    """
    return DISTURBANCES.load(kind)


@dataclass(frozen=True)
class Disturbance:
    """Disturbance acting on the simulated robots (SPEC section 2), as a scenario records it.

    The behaviour of each kind lives in its :class:`DisturbanceModel` (:attr:`model`); the
    methods here delegate to it with this record's magnitudes.

    Attributes:
        kind: a registered kind: ours are ``"none"``, ``"multiplicative"`` (eq. 5/6) and
            ``"additive"`` (eq. 7).
        distribution: a registered noise distribution (:mod:`swarm_env.noise`): ours are
            ``"bounded"`` (uniform in a disc) and ``"gaussian"`` (std = magnitude / 3).
        magnitude: disc radius; relative for multiplicative, m/s for additive.
        heading: relative heading disturbance ``d3`` bound (uniform in ``[-heading, heading]``,
            or std ``heading / 3`` when gaussian); 0 disables it.
    """

    kind: str = "none"
    distribution: str = "bounded"
    magnitude: float = 0.4
    heading: float = 0.0

    def __post_init__(self) -> None:
        # Resolving both plugins here validates the names (and caches them for the step).
        _ = self.model, self.noise
        for name in ("magnitude", "heading"):
            check_number(f"disturbance.{name}", getattr(self, name))

    @cached_property
    def model(self) -> DisturbanceModel:
        """The registered model of :attr:`kind`."""
        return disturbance_model(self.kind)

    @cached_property
    def noise(self) -> NoiseDistribution:
        """The registered distribution of :attr:`distribution`."""
        return noise_distribution(self.distribution)

    @property
    def active(self) -> bool:
        """Whether the simulator needs random numbers at all."""
        return self.model.active(self.magnitude, self.heading)

    def displacement_bound(self, v: np.ndarray, dt: float) -> np.ndarray:
        """Per-motion bound ``D_M`` (m per step) on the position error, ``(M,)``; see the kind's model."""
        return self.model.displacement_bound(self.magnitude, v, dt)

    def variance(self, v: np.ndarray, dt: float) -> np.ndarray:
        """Per-motion, per-axis position variance ``Sigma_D`` added in one step, ``(M,)``."""
        return self.model.variance(self.magnitude, self.distribution, v, dt)

    def per_motion(self, value: float, v: np.ndarray, dt: float, power: int = 1) -> np.ndarray:
        """A single bound (``power`` 1) or variance (``power`` 2) ``value`` spread over the motions, ``(M,)``.

        ``value`` is that of the most displaced motion; motion ``m`` gets
        ``value * profile(m)^power`` with this kind's :meth:`DisturbanceModel.motion_profile`:
        multiplicative (and ``none``) scale it by ``|v_sigma| / a_1`` (spinning gets 0),
        additive keeps it in every motion (spinning included). The one rule every controller's
        scalar ``disturbance_bound`` or ``variance`` follows.

        Raises:
            ValueError: ``power`` not 1 or 2.
        """
        if power not in (1, 2):
            raise ValueError(f"power: expected 1 (a bound) or 2 (a variance), got {power!r}")
        return value * self.model.motion_profile(v, dt) ** power
