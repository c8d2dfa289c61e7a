"""Noise distributions of SPEC section 2: the law of a disturbance's unit noise, one class each.

A distribution draws the unit noise ``(d1, d2, d3)`` of each robot-step (the simulator scales
``(d1, d2)`` by the magnitude, ``d3`` by the heading bound) and says what it means for the
controllers (the per-axis variance ``Sigma_D``) and for the observation bounds (how far a
draw can reach). Every distribution, ours included, is an entry point of the group
``swarm_env.distributions`` (``name = "module:Class"``), found by :func:`noise_distribution`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np

from swarm_env.plugins import Plugins, instance_of_subclass

#: Gaussian noise enters the observation bounds at this many standard deviations (a 2-D draw
#: beyond it has probability exp(-72), about 5e-32): the normal law has no finite bound.
GAUSSIAN_SIGMAS = 12.0


class NoiseDistribution(ABC):
    """The law of the unit noise of a disturbance. Instances hold no state."""

    reach: ClassVar[float] = 1.0
    """Largest displacement of one draw in units of the disturbance kind's bound ``D_M``, as
    the observation bounds count it (1 for a law bounded by ``D_M``)."""

    @abstractmethod
    def draw(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        """Unit noise for ``shape`` robot-steps, ``shape + (3,)``: ``(d1, d2)`` and ``d3``.

        Args:
            rng: the episode's generator; the draws must come from it alone, in a fixed order.
            shape: leading axes (steps, robots).
        """

    @abstractmethod
    def variance(self, bound: np.ndarray) -> np.ndarray:
        """Per-axis position variance ``Sigma_D`` of a displacement whose bound is ``bound`` (m).

        Args:
            bound: ``(M,)`` per-motion bound ``D_M`` of the disturbance kind, scaled from the
                unit noise as the simulator scales it.
        """


class BoundedNoise(NoiseDistribution):
    """``(d1, d2)`` uniform in the unit disc, ``d3`` uniform in ``[-1, 1]``: the disturbance is bounded by ``D_M``."""

    def draw(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        """Three uniforms per robot-step; the disc by the square root of the first (radius) and the second (angle)."""
        u = rng.random(shape + (3,))
        radius = np.sqrt(u[..., 0])
        angle = 2.0 * np.pi * u[..., 1]
        return np.stack([radius * np.cos(angle), radius * np.sin(angle), 2.0 * u[..., 2] - 1.0], axis=-1)

    def variance(self, bound: np.ndarray) -> np.ndarray:
        """A disc of radius ``r`` has per-axis variance ``r^2 / 4``."""
        return bound**2 / 4.0


class GaussianNoise(NoiseDistribution):
    """Three independent ``N(0, 1/9)`` values: the magnitudes (and so ``D_M``) are 3 sigma."""

    reach = GAUSSIAN_SIGMAS / 3.0

    def draw(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        """Standard normals divided by 3."""
        return rng.standard_normal(shape + (3,)) / 3.0

    def variance(self, bound: np.ndarray) -> np.ndarray:
        """``(D_M / 3)^2``: the bound is 3 sigma."""
        return (bound / 3.0) ** 2


NOISE: Plugins[NoiseDistribution] = Plugins(
    "swarm_env.distributions",
    "disturbance.distribution",
    "distribution",
    instance_of_subclass(NoiseDistribution),
    "a NoiseDistribution subclass",
)


def distribution_names() -> tuple[str, ...]:
    """Registered noise distributions, sorted (nothing is imported)."""
    return tuple(NOISE.names())


def noise_distribution(name: str) -> NoiseDistribution:
    """The distribution registered as ``name``.

    Raises:
        ValueError: ``"disturbance.distribution: unknown distribution ..."`` naming the registered ones.
    """
    return NOISE.load(name)
