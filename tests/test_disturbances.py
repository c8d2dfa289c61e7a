"""Disturbance models (SPEC section 2), one class per kind, against hand-derived numbers."""

import textwrap

import numpy as np
import pytest

from swarm_env import Disturbance, load_scenario
from swarm_env.disturbances import (
    DISTURBANCES,
    AdditiveDisturbance,
    DisturbanceModel,
    MultiplicativeDisturbance,
    NoDisturbance,
    disturbance_kinds,
    disturbance_model,
)
from swarm_env.dynamics import disturbed_step, step

# Thesis robot (SPEC section 1): motion 0 spins (v = 0), motion 1 drives at v = -0.17 m/s.
V = np.array([0.0, -0.17])
DT = 0.1


def test_the_three_kinds_of_spec_section_2_are_entry_points():
    assert disturbance_kinds() == ("additive", "multiplicative", "none")
    assert isinstance(disturbance_model("none"), NoDisturbance)
    assert isinstance(disturbance_model("multiplicative"), MultiplicativeDisturbance)
    assert isinstance(disturbance_model("additive"), AdditiveDisturbance)
    with pytest.raises(
        ValueError,
        match=r"disturbance.kind: unknown kind 'wind'; expected one of \['additive', 'multiplicative', 'none'\]",
    ):
        disturbance_model("wind")


def test_multiplicative_bound_is_the_seeds_d_m_only_while_moving():
    # D_M = 0.4 * a_1 * T = 0.4 * 0.17 * 0.1 = 0.0068 m; the spinning motion gets 0 (sigma(k) D_M).
    model = MultiplicativeDisturbance()
    np.testing.assert_allclose(model.displacement_bound(0.4, V, DT), [0.0, 0.0068], rtol=1e-12, atol=0)
    # Gaussian: std D_M / 3 = 0.0022667 m, variance 5.1378e-6 m^2 per axis.
    np.testing.assert_allclose(model.variance(0.4, "gaussian", V, DT), [0.0, 0.0068**2 / 9], rtol=1e-12)
    assert model.variance(0.4, "gaussian", V, DT)[1] == pytest.approx(5.1378e-6, rel=1e-4)
    # Uniform in a disc of radius r: per-axis variance r^2 / 4 = 1.156e-5 m^2.
    np.testing.assert_allclose(model.variance(0.4, "bounded", V, DT), [0.0, 1.156e-5], rtol=1e-12)


def test_additive_bound_is_magnitude_times_t_in_every_motion():
    model = AdditiveDisturbance()
    # D_d = 0.05 m/s * 0.1 s = 0.005 m, spinning included.
    np.testing.assert_allclose(model.displacement_bound(0.05, V, DT), [0.005, 0.005], rtol=1e-12)
    # Sigma = (magnitude / 3 * T)^2 = (0.05 / 3 * 0.1)^2 = 2.7778e-6 m^2.
    np.testing.assert_allclose(model.variance(0.05, "gaussian", V, DT), [2.7777777777e-6] * 2, rtol=1e-9)
    np.testing.assert_allclose(model.variance(0.05, "bounded", V, DT), [6.25e-6] * 2, rtol=1e-12)


def test_none_has_no_bound_and_never_needs_noise():
    model = NoDisturbance()
    np.testing.assert_array_equal(model.displacement_bound(0.4, V, DT), [0.0, 0.0])
    assert not model.active(0.4, 0.3)
    assert not Disturbance("none", magnitude=0.4, heading=0.3).active
    assert Disturbance("additive", magnitude=0.0, heading=0.1).active
    assert not Disturbance("additive", magnitude=0.0, heading=0.0).active


def test_multiplicative_displacement_by_hand():
    # Nominal move Delta = (0.01, 0) from the origin; d = (0.5, 0.2):
    # p+ = (1 + 0.5) * (0.01, 0) + 0.2 * (0, 0.01) = (0.015, 0.002).
    poses = np.array([0.0, 0.0, 0.0])
    nominal = np.array([0.01, 0.0, 0.0])
    out = MultiplicativeDisturbance().displace(poses, nominal, np.array([0.5, 0.2]), DT)
    np.testing.assert_allclose(out, [0.015, 0.002], rtol=1e-12)


def test_additive_displacement_by_hand():
    # p+ = nominal + T d = (1, 2) + 0.1 * (0.3, -0.4) = (1.03, 1.96), whatever the move.
    out = AdditiveDisturbance().displace(np.zeros(3), np.array([1.0, 2.0, 0.5]), np.array([0.3, -0.4]), DT)
    np.testing.assert_allclose(out, [1.03, 1.96], rtol=1e-12)


def test_the_record_delegates_to_its_kinds_model():
    record = Disturbance("multiplicative", "gaussian", 0.4)
    assert isinstance(record.model, MultiplicativeDisturbance)
    np.testing.assert_array_equal(record.displacement_bound(V, DT), record.model.displacement_bound(0.4, V, DT))
    np.testing.assert_array_equal(record.variance(V, DT), record.model.variance(0.4, "gaussian", V, DT))


# Three motions: spinning, the fastest (|v| = a_1 = 0.17 m/s) and half as fast.
V3 = np.array([0.0, -0.17, 0.085])


def test_a_single_bound_is_scaled_by_speed_under_multiplicative_noise():
    # 0.01 m for the fastest motion: 0.01 * 0.085 / 0.17 = 0.005 m for the slower one, 0 for spinning.
    d = Disturbance("multiplicative", magnitude=0.4)
    np.testing.assert_allclose(d.per_motion(0.01, V3, DT), [0.0, 0.01, 0.005], rtol=1e-12, atol=0)
    # A variance scales with the square of the speed: 1e-4 * (1 / 2)^2 = 2.5e-5 m^2.
    np.testing.assert_allclose(d.per_motion(1e-4, V3, DT, power=2), [0.0, 1e-4, 2.5e-5], rtol=1e-12, atol=0)
    # The scenario's own bound has the same shape: 0.4 * |v| * T.
    np.testing.assert_allclose(d.per_motion(0.0068, V3, DT), d.displacement_bound(V3, DT), rtol=1e-12, atol=0)


def test_a_single_bound_is_the_same_in_every_motion_under_additive_noise():
    # The push does not depend on the motion: spinning gets the whole 0.01 m (and 1e-4 m^2).
    d = Disturbance("additive", magnitude=0.05)
    np.testing.assert_array_equal(d.per_motion(0.01, V3, DT), [0.01, 0.01, 0.01])
    np.testing.assert_array_equal(d.per_motion(1e-4, V3, DT, power=2), [1e-4, 1e-4, 1e-4])
    np.testing.assert_allclose(d.per_motion(0.005, V3, DT), d.displacement_bound(V3, DT), rtol=1e-12)


def test_a_single_bound_without_a_simulated_disturbance_follows_the_seed_s_speed_scaling():
    # kind "none" draws nothing; a bound set anyway is the seed's sigma(k) D_M, eq. (6).
    d = Disturbance("none")
    np.testing.assert_allclose(d.per_motion(0.01, V3, DT), [0.0, 0.01, 0.005], rtol=1e-12, atol=0)
    np.testing.assert_array_equal(Disturbance("none").per_motion(0.01, np.zeros(2), DT), [0.0, 0.0])
    with pytest.raises(ValueError, match="power: expected 1 .* got 3"):
        d.per_motion(0.01, V3, DT, power=3)


def test_a_new_kind_s_profile_is_the_shape_of_its_own_bound():
    class Headwind(DisturbanceModel):
        """A test kind: ``magnitude * (0.1 + |v|) * T``, so spinning is displaced by a tenth of a unit."""

        def displace(self, poses, nominal, d, dt):
            return nominal[..., :2]

        def displacement_bound(self, magnitude, v, dt):
            return magnitude * (0.1 + np.abs(np.asarray(v, dtype=np.float64))) * dt

    # bound at unit magnitude (0.01, 0.027, 0.0185) m, divided by its largest
    np.testing.assert_allclose(Headwind().motion_profile(V3, DT), [0.1 / 0.27, 1.0, 0.185 / 0.27], rtol=1e-12)


@pytest.mark.parametrize(
    ("kind", "expected"), [("multiplicative", [0.0, 0.01]), ("additive", [0.01, 0.01]), ("none", [0.0, 0.01])]
)
def test_every_controller_spreads_a_single_bound_as_the_kind_says(kind, expected):
    from baselines.cbf import CBFController
    from baselines.distributed import DistributedMPC
    from baselines.mpc import RobustMPC, StochasticMPC
    from baselines.shield import Shield

    scenario = load_scenario("thesis").with_overrides(disturbance=kind, magnitude=0.05)
    for controller in (
        RobustMPC(scenario, disturbance_bound=0.01),
        Shield(scenario, disturbance_bound=0.01),
        CBFController(scenario, disturbance_bound=0.01),
    ):
        np.testing.assert_allclose(controller.disturbance_bound, expected, rtol=1e-12, atol=0)
    variance = StochasticMPC(scenario, variance=1e-4).variance
    np.testing.assert_allclose(variance, np.square(expected), rtol=1e-12, atol=0)  # (0.01 m)^2 = 1e-4 m^2
    distributed = DistributedMPC(scenario, strategy="robust", disturbance_bound=0.01)
    np.testing.assert_allclose(distributed.problem.propagation.bound, expected, rtol=1e-12, atol=0)


STEADY = """
import numpy as np

from swarm_env.disturbances import DisturbanceModel


class Steady(DisturbanceModel):
    \"\"\"A constant push of 0.2 m/s along +x, whatever the noise (a test kind).\"\"\"

    def displace(self, poses, nominal, d, dt):
        return nominal[..., :2] + np.array([0.2 * dt, 0.0])

    def displacement_bound(self, magnitude, v, dt):
        return np.full_like(np.asarray(v, dtype=np.float64), magnitude * dt)


class NotAModel:
    pass
"""


def _install(root, name, entry_points):
    """A throwaway distribution ``name`` on ``sys.path``: a module and its entry points (as pip would leave them)."""
    info = root / f"{name}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(textwrap.dedent(entry_points))


@pytest.fixture
def steady(tmp_path, monkeypatch):
    """A package declaring the kind ``steady`` (and a bad entry point ``hollow``), installed for one test."""
    (tmp_path / "acme_steady.py").write_text(STEADY)
    _install(
        tmp_path,
        "acme_steady",
        """
        [swarm_env.disturbances]
        steady = acme_steady:Steady
        hollow = acme_steady:NotAModel
        """,
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    DISTURBANCES.refresh()
    yield tmp_path
    monkeypatch.undo()
    DISTURBANCES.refresh()


def test_a_new_kind_is_one_class_and_one_entry_point(steady):
    assert "steady" in disturbance_kinds()
    # The scenario loader, the simulator and the controllers' bound all see it.
    scenario = load_scenario("thesis").with_overrides(disturbance="steady", magnitude=0.2)
    assert type(scenario.disturbance.model).__name__ == "Steady"
    np.testing.assert_allclose(scenario.disturbance.displacement_bound(scenario.robot.v, scenario.dt), [0.02, 0.02])
    poses = scenario.starts
    v, omega = scenario.robot.v[[1, 0, 1]], scenario.robot.omega[[1, 0, 1]]
    moved = disturbed_step(poses, v, omega, scenario.dt, scenario.disturbance, np.zeros((3, 3)))
    nominal = step(poses, v, omega, scenario.dt)
    np.testing.assert_allclose(moved[:, :2] - nominal[:, :2], [[0.02, 0.0]] * 3, atol=1e-15)


def test_an_entry_point_that_is_no_model_is_refused_naming_it(steady):
    with pytest.raises(ValueError, match="disturbance.kind: entry point 'hollow' = 'acme_steady:NotAModel' is not a"):
        Disturbance("hollow")


def test_a_kind_claimed_twice_is_refused_naming_both_packages(steady):
    _install(steady, "acme_twice", "[swarm_env.disturbances]\nadditive = acme_steady:Steady\n")
    DISTURBANCES.refresh()
    with pytest.raises(ValueError, match=r"'additive' is registered twice, by .*acme_twice.* and .*swarm_env"):
        disturbance_model("additive")
