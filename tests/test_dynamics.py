"""The motion table, the exact step of eq. (8) and the disturbance models, against hand values."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_env import load_scenario
from swarm_env.dynamics import (
    Disturbance,
    Increments,
    Stepper,
    advance,
    disturbed_step,
    draw_noise,
    motion_increments,
    motion_table,
    rotation_factors,
    step,
    wrap_angle,
)

THESIS = load_scenario("thesis")
V, OMEGA, DT = THESIS.robot.v, THESIS.robot.omega, THESIS.dt
angles = st.floats(-10.0, 10.0, allow_nan=False)
coords = st.floats(-5.0, 5.0, allow_nan=False)


def test_motion_table_matches_spec_table():
    # SPEC section 1: [1, -1] and [-0.7, -1] times v_max = 0.2 m/s, d_iw = 0.105 m.
    v, omega = motion_table(np.array([[1.0, -1.0], [-0.7, -1.0]]), 0.2, 0.105)
    assert v == pytest.approx([0.0, -0.17])
    assert omega == pytest.approx([-0.4 / 0.105, -0.06 / 0.105])
    assert omega[0] == pytest.approx(-3.8095, abs=1e-4)
    assert abs(v[1] / omega[1]) == pytest.approx(0.2975, abs=1e-12)


def test_motion_zero_never_moves_the_centre():
    poses = np.array([[0.3, -1.2, 0.0], [5.0, 2.0, 2.5]])
    for _ in range(50):
        poses = step(poses, V[0], OMEGA[0], DT)
    np.testing.assert_array_equal(poses[:, :2], [[0.3, -1.2], [5.0, 2.0]])
    assert poses[0, 2] == pytest.approx(50 * DT * OMEGA[0])


def test_motion_one_traces_a_circle_of_radius_0_2975():
    # Centre of the arc: p + (v / omega) [-sin th, cos th] (from integrating eq. 2).
    pose = np.array([-1.6, -1.6, 0.0])
    radius = V[1] / OMEGA[1]
    centre = pose[:2] + radius * np.array([-math.sin(pose[2]), math.cos(pose[2])])
    for _ in range(200):
        pose = step(pose, V[1], OMEGA[1], DT)
        assert np.linalg.norm(pose[:2] - centre) == pytest.approx(0.2975, abs=1e-9)


def test_heading_after_k_steps_and_chord_length():
    pose = np.array([0.0, 0.0, 0.4])
    for _ in range(7):
        pose = step(pose, V[1], OMEGA[1], DT)
    assert pose[2] == pytest.approx(0.4 + 7 * DT * (-0.06 / 0.105))
    one = step(np.zeros(3), V[1], OMEGA[1], DT)
    # chord of an arc of radius r and angle a: 2 r sin(a / 2); SPEC: 0.0170 m.
    chord = 2 * 0.2975 * math.sin(abs(OMEGA[1]) * DT / 2)
    assert np.linalg.norm(one[:2]) == pytest.approx(chord, rel=1e-9)
    assert chord == pytest.approx(0.0170, abs=5e-5)


def test_straight_line_limit_for_zero_omega():
    pose = step(np.array([1.0, 2.0, math.pi / 3]), 0.5, 0.0, 0.2)
    np.testing.assert_allclose(
        pose, [1.0 + 0.1 * math.cos(math.pi / 3), 2.0 + 0.1 * math.sin(math.pi / 3), math.pi / 3]
    )
    near = step(np.array([1.0, 2.0, math.pi / 3]), 0.5, 1e-9, 0.2)
    np.testing.assert_allclose(near, pose, atol=1e-9)


def test_step_is_vectorised_over_leading_axes():
    rng = np.random.default_rng(0)
    poses = rng.normal(size=(4, 5, 3))
    modes = rng.integers(0, 2, size=(4, 5))
    batched = step(poses, V[modes], OMEGA[modes], DT)
    for i in range(4):
        for j in range(5):
            np.testing.assert_array_equal(batched[i, j], step(poses[i, j], V[modes[i, j]], OMEGA[modes[i, j]], DT))


@settings(max_examples=200, deadline=None)
@given(x=coords, y=coords, theta=angles, seed=st.integers(0, 2**32 - 1), magnitude=st.floats(0.0, 0.9))
def test_bounded_multiplicative_deviation_is_within_magnitude_times_delta(x, y, theta, seed, magnitude):
    pose = np.array([x, y, theta])
    noise = draw_noise(np.random.default_rng(seed), (), "bounded")
    disturbance = Disturbance("multiplicative", "bounded", magnitude)
    nominal = step(pose, V[1], OMEGA[1], DT)
    disturbed = disturbed_step(pose, V[1], OMEGA[1], DT, disturbance, noise)
    delta = np.linalg.norm(nominal[:2] - pose[:2])
    assert np.linalg.norm(disturbed[:2] - nominal[:2]) <= magnitude * delta + 1e-12
    assert disturbed[2] == nominal[2]


@settings(max_examples=200, deadline=None)
@given(x=coords, y=coords, theta=angles, seed=st.integers(0, 2**32 - 1), dist=st.sampled_from(["bounded", "gaussian"]))
def test_spinning_is_never_displaced_under_multiplicative_disturbance(x, y, theta, seed, dist):
    pose = np.array([x, y, theta])
    noise = draw_noise(np.random.default_rng(seed), (), dist)
    disturbed = disturbed_step(pose, V[0], OMEGA[0], DT, Disturbance("multiplicative", dist, 0.9), noise)
    assert disturbed[0] == x and disturbed[1] == y


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), magnitude=st.floats(0.0, 2.0))
def test_additive_bounded_pushes_in_every_mode_within_magnitude_times_dt(seed, magnitude):
    noise = draw_noise(np.random.default_rng(seed), (2,), "bounded")
    poses = np.zeros((2, 3))
    disturbed = disturbed_step(poses, V, OMEGA, DT, Disturbance("additive", "bounded", magnitude), noise)
    nominal = step(poses, V, OMEGA, DT)
    push = np.linalg.norm(disturbed[:, :2] - nominal[:, :2], axis=1)
    assert np.all(push <= magnitude * DT + 1e-12)


def test_gaussian_noise_has_std_magnitude_over_three():
    noise = draw_noise(np.random.default_rng(1), (200_000,), "gaussian")
    np.testing.assert_allclose(noise.std(axis=0), 1 / 3, rtol=0.01)
    bounded = draw_noise(np.random.default_rng(1), (200_000,), "bounded")
    assert np.all(np.hypot(bounded[:, 0], bounded[:, 1]) <= 1.0)
    # uniform in the unit disc: per-axis variance 1/4
    np.testing.assert_allclose(bounded[:, :2].var(axis=0), 0.25, rtol=0.02)


def test_heading_disturbance_scales_the_turn():
    disturbance = Disturbance("multiplicative", "bounded", 0.0, heading=0.5)
    noise = np.array([0.0, 0.0, 1.0])
    pose = disturbed_step(np.zeros(3), V[0], OMEGA[0], DT, disturbance, noise)
    assert pose[2] == pytest.approx(1.5 * DT * OMEGA[0])


def test_controller_side_bounds_follow_spec_section_2():
    v = THESIS.robot.v
    mult = Disturbance("multiplicative", "bounded", 0.4)
    np.testing.assert_allclose(mult.displacement_bound(v, DT), [0.0, 0.4 * 0.17 * 0.1])
    gauss = Disturbance("multiplicative", "gaussian", 0.4)
    np.testing.assert_allclose(gauss.variance(v, DT), [0.0, (0.4 / 3 * 0.17 * 0.1) ** 2])
    add = Disturbance("additive", "gaussian", 0.05)
    np.testing.assert_allclose(add.displacement_bound(v, DT), [0.005, 0.005])
    np.testing.assert_allclose(add.variance(v, DT), [(0.05 / 3 * 0.1) ** 2] * 2)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"kind": "wind"}, "disturbance.kind"),
        ({"distribution": "cauchy"}, "disturbance.distribution"),
        ({"magnitude": -0.1}, "disturbance.magnitude"),
        ({"magnitude": float("nan")}, "disturbance.magnitude"),
        ({"heading": "big"}, "disturbance.heading"),
    ],
)
def test_disturbance_rejects_bad_values_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Disturbance(**kwargs)


@settings(max_examples=200, deadline=None)
@given(
    theta=st.floats(-20.0, 20.0),
    v=st.floats(-0.3, 0.3),
    omega=st.floats(-5.0, 5.0).filter(lambda w: abs(w) > 1e-2),  # the textbook form cancels for tiny turns
)
def test_the_increment_form_is_the_textbook_eq_8(theta, v, omega):
    # eq. (8) as the seed writes it, in Python floats: x+ = x + v (sin(theta + T omega) - sin theta) / omega, ...
    dt = 0.1
    x_next = 0.3 + v * (math.sin(theta + dt * omega) - math.sin(theta)) / omega
    y_next = -0.2 + v * (-math.cos(theta + dt * omega) + math.cos(theta)) / omega
    got = step(np.array([0.3, -0.2, theta]), v, omega, dt)
    assert got[0] == pytest.approx(x_next, abs=1e-12) and got[1] == pytest.approx(y_next, abs=1e-12)
    assert got[2] == pytest.approx(theta + dt * omega, abs=1e-12)


def test_increments_of_the_thesis_arc_by_hand():
    robot = load_scenario("thesis").robot
    along, across, turn = motion_increments(robot.v, robot.omega, 0.1)
    # motion 1: v = -0.17, omega = -4 / 7: along = v sin(T omega) / omega, across = v (1 - cos(T omega)) / omega
    w = (-1.0 + 0.7) * 0.2 / 0.105  # (v_r - v_l) / d_iw, eq. (1)
    assert w == pytest.approx(robot.omega[1])
    assert along[1] == pytest.approx(-0.17 * math.sin(0.1 * w) / w, rel=1e-12)
    assert across[1] == pytest.approx(-0.17 * (1 - math.cos(0.1 * w)) / w, rel=1e-9)
    assert math.hypot(along[1], across[1]) == pytest.approx(0.0170, abs=5e-5)  # the chord of SPEC 1
    assert along[0] == 0.0 and across[0] == 0.0 and turn[0] == pytest.approx(-0.38095, abs=1e-5)
    np.testing.assert_allclose(
        advance(np.zeros(3), Increments(along[1], across[1], turn[1]))[:2], [along[1], across[1]]
    )


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), robots=st.integers(1, 7))
def test_the_stepper_is_the_expanded_eq_8_bit_for_bit(seed, robots):
    # The stepper multiplies [[along, along], [-across, across]] by [[cos, sin], [sin, cos]] and
    # sums; written out, x + (along cos - across sin) and y + (along sin + across cos). IEEE
    # arithmetic makes a + (-b) and a - b the same number, so the bits must be equal, step after step.
    rng = np.random.default_rng(seed)
    poses = np.concatenate([rng.uniform(-3, 3, (2, robots, 2)), rng.uniform(-4, 4, (2, robots, 1))], axis=-1)
    rows = np.ascontiguousarray(poses.transpose(2, 0, 1))
    stepper = Stepper(rows)
    for _ in range(5):
        motions = rng.integers(0, 2, (2, robots))
        along, across, turn = (t[motions] for t in motion_increments(V, OMEGA, DT))
        x, y, theta = poses[..., 0], poses[..., 1], poses[..., 2]
        cos, sin = np.cos(theta), np.sin(theta)
        poses = np.stack([x + (along * cos - across * sin), y + (along * sin + across * cos), theta + turn], -1)
        stepper.advance(rotation_factors(Increments(along, across, turn)), turn)
        np.testing.assert_array_equal(stepper.rows, poses.transpose(2, 0, 1))


def test_wrap_angle_in_place_is_the_same_as_a_new_array():
    theta = np.linspace(-40.0, 40.0, 1001)
    wrapped = wrap_angle(theta)
    assert wrapped.min() >= -math.pi and wrapped.max() < math.pi
    np.testing.assert_allclose(np.cos(wrapped), np.cos(theta), atol=1e-12)
    again = theta.copy()
    assert wrap_angle(again, again) is again
    np.testing.assert_array_equal(again, wrapped)
    assert wrap_angle(np.float64(4.0)) == pytest.approx(4.0 - 2 * math.pi)
