"""Collision, clearance and the polytope of eq. (10)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_env.geometry import (
    DiscClearances,
    face_normals,
    min_clearances,
    obstacle_clearances,
    polygon_vertices,
    polytope_margin,
    polytope_offsets,
    robot_clearances,
)

coords = st.floats(-3.0, 3.0, allow_nan=False)


@pytest.mark.parametrize("episodes_inner", [False, True])
def test_a_clearance_table_follows_its_buffers_and_answers_in_c_order(episodes_inner):
    # Built once over buffers (as the simulator does), each call must see the values the
    # buffers hold then, whatever their memory order, and give |p - c| - reach - margin.
    rng = np.random.default_rng(0)
    points = np.empty((2, 3, 40)).transpose(0, 2, 1) if episodes_inner else np.empty((2, 40, 3))
    centers = rng.uniform(-1, 1, (2, 40, 5))
    reach, margin = rng.uniform(0, 0.2, (40, 3, 5)), 0.055
    table = DiscClearances(points, centers, reach, margin)
    for _ in range(3):
        points[...] = rng.uniform(-1, 1, (2, 40, 3))
        got = table()
        by_hand = np.hypot(
            points[0][..., :, None] - centers[0][..., None, :], points[1][..., :, None] - centers[1][..., None, :]
        )
        np.testing.assert_allclose(got, by_hand - reach - margin, atol=1e-12)
        assert got.flags.c_contiguous


def test_clearances_by_hand():
    positions = np.array([[0.0, 0.0], [0.3, 0.4], [2.0, 0.0]])
    clear = robot_clearances(positions, 0.055)
    assert clear[0, 1] == pytest.approx(0.5 - 0.11)
    assert clear[0, 2] == pytest.approx(2.0 - 0.11)
    assert np.isinf(clear[1, 1])
    obs = obstacle_clearances(positions, np.array([[0.0, 1.0]]), np.array([0.15]), 0.055)
    assert obs[:, 0] == pytest.approx([1.0 - 0.205, math.hypot(0.3, 0.6) - 0.205, math.hypot(2, 1) - 0.205])
    robots, obstacles = min_clearances(positions, np.zeros((0, 2)), np.zeros(0), 0.055)
    assert robots[2] == pytest.approx(math.hypot(1.7, 0.4) - 0.11)
    assert np.all(np.isinf(obstacles))


def test_face_convention_of_spec_section_3():
    normals = face_normals(8)
    np.testing.assert_allclose(normals[0], [1, 0], atol=1e-15)
    np.testing.assert_allclose(normals[2], [0, 1], atol=1e-15)
    offsets = polytope_offsets(np.array([1.0, 2.0]), 0.5, normals)
    np.testing.assert_allclose(offsets, normals @ [1.0, 2.0] + 0.5)
    with pytest.raises(ValueError, match="faces"):
        face_normals(2)


def test_polytope_margin_is_zero_on_faces_and_vertices_of_the_polygon():
    normals = face_normals(6)
    vertices = polygon_vertices(np.array([0.5, -0.2]), 0.3, normals)
    np.testing.assert_allclose(polytope_margin(vertices, np.array([0.5, -0.2]), 0.3, normals), 0.0, atol=1e-12)
    # the point straight out along face 0's normal at distance rho is on the face
    assert polytope_margin(np.array([0.8, -0.2]), np.array([0.5, -0.2]), 0.3, normals) == pytest.approx(0.0)


@settings(max_examples=300, deadline=None)
@given(px=coords, py=coords, cx=coords, cy=coords, rho=st.floats(0.01, 1.0), n=st.integers(3, 32))
def test_a_point_outside_the_polytope_is_outside_the_circle(px, py, cx, cy, rho, n):
    p, c = np.array([px, py]), np.array([cx, cy])
    if polytope_margin(p, c, rho, face_normals(n)) >= 0:
        assert np.linalg.norm(p - c) >= rho - 1e-12


@settings(max_examples=300, deadline=None)
@given(px=coords, py=coords, cx=coords, cy=coords, rho=st.floats(0.01, 1.0), n=st.integers(3, 32))
def test_a_point_outside_the_circumscribed_circle_is_outside_the_polytope(px, py, cx, cy, rho, n):
    p, c = np.array([px, py]), np.array([cx, cy])
    if np.linalg.norm(p - c) > rho / math.cos(math.pi / n) + 1e-9:
        assert polytope_margin(p, c, rho, face_normals(n)) > 0
