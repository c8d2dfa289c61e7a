"""What the three switching MPCs of SPEC 5.1-5.3 do differently, as small strategy objects.

The engine (:class:`baselines.problem.SwitchingProblem`, solved by :mod:`baselines.search`)
enumerates switching sequences, rolls them out and solves the integer program; it asks a
:class:`Propagation` how the prediction uncertainty grows along a sequence, a
:class:`StageCost` what one prediction step costs, and a :class:`Margin` how much a polytope
constraint is tightened; the three together are one design, :class:`Strategies`. Every method
works on whole sequence tables at once: ``(S, N_p)`` arrays, one row per switching sequence.
:func:`per_motion` turns a setting (or the scenario's disturbance) into the per-motion
``D_M`` or ``Sigma_D`` table that :class:`BallPropagation` and :class:`VariancePropagation` take.

| controller | propagation | stage cost | margin |
|---|---|---|---|
| nominal | none | eq. (9) | none |
| robust | ball radius ``R_t``, eq. (11)-(12) | worst case, eq. (13) | ``R_t``, eq. (14) |
| stochastic | variance ``Sigma``, eq. (15) | expectation, eq. (16) | chance, eq. (18)-(19) |
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.stats import norm

from swarm_env.scenario import Scenario

QUANTILES = ("cantelli", "gaussian")


@dataclass(frozen=True)
class Propagation:
    """No uncertainty: the prediction is exact (nominal design, section 3.1)."""

    def propagate(self, sequences: np.ndarray) -> np.ndarray:
        """Uncertainty at prediction steps ``k = 1..N_p`` of each sequence, ``(S, N_p)``."""
        return np.zeros(sequences.shape, dtype=np.float64)


@dataclass(frozen=True)
class BallPropagation(Propagation):
    """Prediction error ball radius, eq. (11)-(12): ``R_t(k+1) = R_t(k) + D_M(sigma(k))``.

    Attributes:
        bound: ``(M,)`` per-motion ``D_M`` (m per step); 0 for the spinning motion under the
            multiplicative model, so the ball grows only while moving.
    """

    bound: np.ndarray

    def propagate(self, sequences: np.ndarray) -> np.ndarray:
        """``R_t(k)``, ``k = 1..N_p``, eq. (12) with ``R_t(0) = 0``."""
        return np.cumsum(self.bound[sequences], axis=-1)


@dataclass(frozen=True)
class VariancePropagation(Propagation):
    """Per-axis position variance, eq. (15): ``Sigma(k+1) = Sigma(k) + Sigma_D(sigma(k))``.

    Attributes:
        variance: ``(M,)`` per-motion, per-axis ``Sigma_D`` (m^2 per step).
        initial: ``Sigma(0)`` (m^2).
    """

    variance: np.ndarray
    initial: float = 0.0

    def propagate(self, sequences: np.ndarray) -> np.ndarray:
        """``Sigma(k)``, ``k = 1..N_p``, isotropic (the same on both axes)."""
        return self.initial + np.cumsum(self.variance[sequences], axis=-1)


@dataclass(frozen=True)
class StageCost:
    """Squared distance to the goal, eq. (9): ``|p(k) - goal|^2``."""

    def stage(self, squared_distance: np.ndarray, uncertainty: np.ndarray) -> np.ndarray:
        """Stage cost of every prediction step; ``uncertainty`` broadcasts against the distance."""
        return squared_distance


@dataclass(frozen=True)
class WorstCaseCost(StageCost):
    """Worst case over the error ball, eq. (13): ``(|p(k) - goal| + R_t(k))^2``."""

    def stage(self, squared_distance: np.ndarray, uncertainty: np.ndarray) -> np.ndarray:
        return (np.sqrt(squared_distance) + uncertainty) ** 2


@dataclass(frozen=True)
class ExpectedCost(StageCost):
    """Expectation, eq. (16): ``|mu(k) - goal|^2 + 2 Sigma(k)`` (two axes of variance ``Sigma``)."""

    def stage(self, squared_distance: np.ndarray, uncertainty: np.ndarray) -> np.ndarray:
        return squared_distance + 2.0 * uncertainty


@dataclass(frozen=True)
class Margin:
    """No tightening: ``h . p >= S`` (eq. 10)."""

    def single(self, uncertainty: np.ndarray) -> np.ndarray:
        """Tightening of a robot-obstacle constraint for one robot's uncertainty."""
        return np.zeros_like(uncertainty)

    def pair(self, uncertainty_i: np.ndarray, uncertainty_j: np.ndarray) -> np.ndarray:
        """Tightening of a robot-robot constraint (broadcasting the two uncertainties)."""
        return np.zeros(np.broadcast_shapes(np.shape(uncertainty_i), np.shape(uncertainty_j)))


@dataclass(frozen=True)
class BallMargin(Margin):
    """Robust tightening, eq. (14): ``R_t(k)``; robot pairs ``R_t^i(k) + R_t^j(k)``."""

    def single(self, uncertainty: np.ndarray) -> np.ndarray:
        return uncertainty

    def pair(self, uncertainty_i: np.ndarray, uncertainty_j: np.ndarray) -> np.ndarray:
        return uncertainty_i + uncertainty_j


@dataclass(frozen=True)
class ChanceMargin(Margin):
    """Chance constraint (17) made deterministic, eq. (18): ``f(eps) sqrt(h Sigma h^T)``.

    For the isotropic ``Sigma`` of eq. (15) and a unit normal ``h``, ``h Sigma h^T = Sigma``;
    a robot pair adds both variances. ``quantile = "cantelli"`` uses eq. (19),
    ``f(eps) = sqrt((1 - eps) / eps)``, valid for any distribution; ``"gaussian"`` uses the
    normal quantile ``Phi^-1(1 - eps)``, exact for Gaussian errors and less conservative
    (1.28 instead of 3.0 at ``eps = 0.1``).

    Attributes:
        epsilon: allowed violation probability per constraint, in ``(0, 1)``.
        quantile: ``"cantelli"`` or ``"gaussian"``.
    """

    epsilon: float = 0.1
    quantile: str = "cantelli"

    @property
    def factor(self) -> float:
        """``f(eps)``."""
        if self.quantile == "gaussian":
            return float(norm.ppf(1.0 - self.epsilon))
        return float(np.sqrt((1.0 - self.epsilon) / self.epsilon))

    def single(self, uncertainty: np.ndarray) -> np.ndarray:
        return self.factor * np.sqrt(uncertainty)

    def pair(self, uncertainty_i: np.ndarray, uncertainty_j: np.ndarray) -> np.ndarray:
        return self.factor * np.sqrt(uncertainty_i + uncertainty_j)


class Strategies(NamedTuple):
    """One switching MPC design: how uncertainty grows, what a step costs, how constraints tighten."""

    propagation: Propagation
    stage_cost: StageCost
    margin: Margin


def per_motion(name: str, value: float | tuple[float, ...] | None, scenario: Scenario, power: int) -> np.ndarray:
    """A per-motion table ``(M,)`` of ``D_M`` (``power`` 1) or ``Sigma_D`` (``power`` 2).

    Args:
        name: the setting's name, for the error message.
        value: ``None``: the scenario disturbance's own bound or variance; a tuple: one value
            per motion, as is; a number: the value of the most displaced motion, spread over the
            others as the scenario's disturbance kind says
            (:meth:`swarm_env.disturbances.Disturbance.per_motion`: scaled by
            ``(|v_sigma| / a_1)^power`` under multiplicative noise, the same in every motion
            under additive noise).
        scenario: the motions and the disturbance.
        power: 1 for a displacement bound, 2 for a variance.

    Raises:
        ValueError: a tuple whose length is not the number of motions, or ``power`` not 1 or 2.
    """
    if power not in (1, 2):
        raise ValueError(f"power: expected 1 (a bound) or 2 (a variance), got {power!r}")
    speeds, d = scenario.robot.v, scenario.disturbance
    if value is None:
        return d.displacement_bound(speeds, scenario.dt) if power == 1 else d.variance(speeds, scenario.dt)
    if isinstance(value, tuple):
        if len(value) != len(speeds):
            raise ValueError(f"{name}: expected {len(speeds)} values (one per motion), got {list(value)!r}")
        return np.array(value, dtype=np.float64)
    return d.per_motion(value, speeds, scenario.dt, power)
