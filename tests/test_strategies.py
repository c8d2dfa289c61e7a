"""The strategy objects of the switching MPCs (SPEC 5.1-5.3) against numbers derived by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from baselines.strategies import (
    BallMargin,
    BallPropagation,
    ChanceMargin,
    ExpectedCost,
    Margin,
    Propagation,
    StageCost,
    VariancePropagation,
    WorstCaseCost,
)

# Thesis robot under the seed's bounded multiplicative disturbance: D_M = 0.4 T a_1 for the
# backward arc, 0 for the spin (SPEC section 2).
D_M = 0.4 * 0.1 * 0.17


def test_cantelli_factor_at_the_default_epsilon_is_three():
    # Eq. (19): f(0.1) = sqrt(0.9 / 0.1) = sqrt(9).
    assert ChanceMargin(0.1).factor == 3.0


@pytest.mark.parametrize(
    ("epsilon", "expected"), [(0.2, 2.0), (0.25, math.sqrt(3.0)), (0.5, 1.0), (0.01, math.sqrt(99))]
)
def test_cantelli_factor_is_sqrt_of_one_minus_eps_over_eps(epsilon, expected):
    assert ChanceMargin(epsilon).factor == pytest.approx(expected, rel=1e-15)


def test_gaussian_quantile_is_less_conservative_than_cantelli():
    # Phi^-1(0.9) = 1.2816 (normal table), against Cantelli's 3 at the same epsilon.
    assert ChanceMargin(0.1, "gaussian").factor == pytest.approx(1.2816, abs=5e-5)
    assert ChanceMargin(0.05, "gaussian").factor == pytest.approx(1.6449, abs=5e-5)


def test_chance_margins_scale_the_standard_deviation():
    # Sigma = 1e-4 m^2 per axis: sigma = 0.01 m, margin f sigma; a pair adds the variances.
    m = ChanceMargin(0.1)
    np.testing.assert_allclose(m.single(np.array([1e-4, 4e-4])), [0.03, 0.06], rtol=1e-12)
    np.testing.assert_allclose(m.pair(np.array([1e-4]), np.array([3e-4])), [0.06], rtol=1e-12)


def test_ball_radius_grows_by_d_m_per_moving_step_only():
    # Eq. (12): motions (1, 0, 1, 1) give R_t = D, D, 2D, 3D; the all-spin sequence keeps 0.
    ball = BallPropagation(np.array([0.0, D_M]))
    r = ball.propagate(np.array([[1, 0, 1, 1], [0, 0, 0, 0]]))
    np.testing.assert_allclose(r, [[D_M, D_M, 2 * D_M, 3 * D_M], [0.0, 0.0, 0.0, 0.0]], rtol=1e-15)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.integers(0, 2), min_size=1, max_size=12))
def test_ball_radius_increments_are_the_motion_bounds(motions):
    bound = np.array([0.0, 0.0068, 0.0034])
    r = BallPropagation(bound).propagate(np.array([motions]))[0]
    increments = np.diff(np.concatenate([[0.0], r]))
    np.testing.assert_allclose(increments, bound[motions], atol=1e-15)
    assert np.all(increments[np.array(motions) == 0] == 0.0)  # spinning adds nothing


def test_variance_grows_by_sigma_d_per_moving_step_from_sigma_0():
    # Eq. (15): Sigma(0) = 1e-5, Sigma_D = 4e-6 for motion 1; motions (1, 1, 0, 1).
    var = VariancePropagation(np.array([0.0, 4e-6]), initial=1e-5)
    got = var.propagate(np.array([[1, 1, 0, 1]]))
    np.testing.assert_allclose(got, [[1.4e-5, 1.8e-5, 1.8e-5, 2.2e-5]], rtol=1e-12)


def test_worst_case_cost_by_hand():
    # Eq. (13): distances 0.3 and 0.4 m, radii 0 and 0.1 m: 0.3^2 + 0.5^2 = 0.34.
    stage = WorstCaseCost().stage(np.array([0.09, 0.16]), np.array([0.0, 0.1]))
    np.testing.assert_allclose(stage, [0.09, 0.25], rtol=1e-12)
    assert stage.sum() == pytest.approx(0.34, rel=1e-12)


def test_expected_cost_adds_both_axes_of_variance():
    # Eq. (16): |mu - goal|^2 = 0.25, Sigma = 0.01 per axis: 0.25 + 0.02.
    assert ExpectedCost().stage(np.array([0.25]), np.array([0.01]))[0] == pytest.approx(0.27, rel=1e-12)


def test_nominal_strategies_change_nothing():
    seq = np.array([[1, 0, 1]])
    assert not Propagation().propagate(seq).any()
    d2 = np.array([0.3, 0.2, 0.1])
    np.testing.assert_array_equal(StageCost().stage(d2, np.zeros(3)), d2)
    assert not Margin().single(np.ones(3)).any() and Margin().pair(np.ones(3), np.ones((2, 3))).shape == (2, 3)


def test_robust_margins_are_the_radii_and_their_sum():
    # Eq. (14): h . p >= S + R_t for an obstacle, R_t^i + R_t^j for a pair.
    np.testing.assert_array_equal(BallMargin().single(np.array([0.01, 0.02])), [0.01, 0.02])
    np.testing.assert_allclose(BallMargin().pair(np.array([0.01]), np.array([0.02])), [0.03], rtol=1e-15)
