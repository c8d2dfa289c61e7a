"""The auxiliary switching law of section 3.4, eq. (20)-(23), against the exact dynamics and by hand."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from baselines.auxiliary import SwitchedAffine, auxiliary_motions, rotated_coordinates
from swarm_env.dynamics import step
from swarm_env.scenario import load_scenario, scenario_from_dict

THESIS = load_scenario("thesis")
SYSTEM = SwitchedAffine.from_robot(THESIS.robot, THESIS.dt)


def _with_motions(motions):
    raw = THESIS.to_dict()
    raw["robot"]["motions"] = motions
    return scenario_from_dict(raw, source="test")


def test_thesis_robot_matrices_by_hand():
    # Spin: omega T = -0.4 / 0.105 * 0.1 = -0.38095 rad, v = 0, so B_0 = 0 and DeltaV_0 = 0.
    a0 = -0.4 / 0.105 * 0.1
    np.testing.assert_allclose(SYSTEM.A[0], [[np.cos(a0), np.sin(a0)], [-np.sin(a0), np.cos(a0)]], atol=1e-15)
    np.testing.assert_allclose(SYSTEM.B[0], [0.0, 0.0], atol=1e-15)
    # Backward arc: radius v / omega = -0.17 / -0.5714 = 0.2975 m, omega T = -0.057143 rad, and
    # eq. (23) B_1 = (v / omega) [1 - cos(omega T), sin(omega T)] = [4.8558e-4, -1.699075e-2]:
    # its length is the chord 2 * 0.2975 * sin(0.057143 / 2) = 0.0170 m of SPEC's table.
    np.testing.assert_allclose(SYSTEM.B[1], [4.8558e-4, -1.699075e-2], atol=1e-8)
    assert np.linalg.norm(SYSTEM.B[1]) == pytest.approx(2 * 0.2975 * np.sin(0.0571429 / 2), rel=1e-5)


@settings(max_examples=60, deadline=None)
@given(
    st.floats(-2, 2),
    st.floats(-2, 2),
    st.floats(-np.pi, np.pi),
    st.floats(-2, 2),
    st.floats(-2, 2),
    st.sampled_from([0, 1, 2]),
)
def test_affine_form_matches_the_exact_step(x, y, theta, rx, ry, motion):
    # z+ = A z + B (21) with the reference fixed, against eq. (8) and the change of coordinates (20).
    sc = _with_motions([[1.0, -1.0], [-0.7, -1.0], [0.3, 1.0]])
    system = SwitchedAffine.from_robot(sc.robot, sc.dt)
    pose, ref = np.array([x, y, theta]), np.array([rx, ry])
    after = step(pose, sc.robot.v[motion], sc.robot.omega[motion], sc.dt)
    z = rotated_coordinates(pose, ref)
    np.testing.assert_allclose(system.step(z, np.array(motion)), rotated_coordinates(after, ref), atol=1e-12)
    # |z| is the distance to the reference: R(theta) is a rotation.
    assert np.linalg.norm(z) == pytest.approx(np.linalg.norm(pose[:2] - ref), abs=1e-12)


def test_delta_v_is_affine_in_z_and_equals_the_lyapunov_difference():
    rng = np.random.default_rng(0)
    z = rng.normal(size=(200, 2))
    direct = ((np.einsum("mij,nj->nmi", SYSTEM.A, z) + SYSTEM.B) ** 2).sum(-1) - (z**2).sum(-1, keepdims=True)
    np.testing.assert_allclose(SYSTEM.delta_v(z), direct, atol=1e-12)
    # Affine: DeltaV(a z1 + (1 - a) z2) = a DeltaV(z1) + (1 - a) DeltaV(z2), gradient 2 A^T B.
    a = rng.uniform(size=(200, 1))
    mixed = SYSTEM.delta_v(a * z + (1 - a) * z[::-1])
    np.testing.assert_allclose(mixed, a * SYSTEM.delta_v(z) + (1 - a) * SYSTEM.delta_v(z[::-1]), atol=1e-12)
    gradient = 2 * np.einsum("mji,mj->mi", SYSTEM.A, SYSTEM.B)
    np.testing.assert_allclose(SYSTEM.delta_v(z), z @ gradient.T + (SYSTEM.B**2).sum(-1), atol=1e-12)


def test_law_by_hand_for_the_thesis_robot():
    # At z = 0 the arc gains |B_1|^2 = 2.89e-4 > 0 while the spin keeps V: spin.
    assert SYSTEM.law(np.zeros(2)) == 0
    # z = (0, 0.1): A_1 z = 0.1 [sin(-0.057143), cos(-0.057143)], DeltaV_1 = 2 (A_1 z) . B_1 + |B_1|^2
    # = 2 (-5.7112e-3 * 4.8558e-4 + 0.099837 * -1.69907e-2) + 2.8896e-4 = -3.1092e-3 < 0: the arc.
    z = np.array([0.0, 0.1])
    np.testing.assert_allclose(SYSTEM.delta_v(z), [0.0, -3.1092e-3], atol=1e-7)
    assert SYSTEM.law(z) == 1
    # Behind the arc's chord the arc moves away: z = (0, -0.1) gives DeltaV_1 > 0, spin.
    assert SYSTEM.delta_v(-z)[1] > 0 and SYSTEM.law(-z) == 0


def test_ties_go_to_the_lowest_index_the_spin():
    # Motion 2 is a copy of the spin and motion 3 of the arc: every tie goes to the lower index.
    sc = _with_motions([[1.0, -1.0], [-0.7, -1.0], [1.0, -1.0], [-0.7, -1.0]])
    system = SwitchedAffine.from_robot(sc.robot, sc.dt)
    z = np.random.default_rng(1).normal(scale=0.3, size=(500, 2))
    chosen = system.law(z)
    np.testing.assert_array_equal(chosen, SYSTEM.law(z))
    assert set(np.unique(chosen)) == {0, 1}


def test_auxiliary_motions_of_poses_towards_references():
    # A robot 0.1 m in front of its reference (heading +x, reference behind it) backs towards it:
    # z = (e_x sin 0 - e_y cos 0, e_x cos 0 + e_y sin 0) = (0, 0.1), the arc; one on its reference spins.
    poses = np.array([[0.1, 0.0, 0.0], [0.5, 0.5, 1.0]])
    refs = np.array([[0.0, 0.0], [0.5, 0.5]])
    np.testing.assert_allclose(rotated_coordinates(poses, refs)[0], [0.0, 0.1], atol=1e-15)
    assert auxiliary_motions(poses, refs, SYSTEM).tolist() == [1, 0]
