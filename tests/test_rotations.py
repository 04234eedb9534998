import numpy as np
import pytest

from stableplace.geometry.rotations import (angle_between, geodesic_distance,
                                            gravity_direction, matrix_to_quat,
                                            placement_rotation, quat_to_matrix,
                                            random_rotations, rotation_about_z, shortest_arc)


@pytest.fixture
def rotations():
    return random_rotations(64, np.random.default_rng(0))


def test_random_rotations_are_proper(rotations):
    eye = np.broadcast_to(np.eye(3), rotations.shape)
    assert np.allclose(rotations @ rotations.transpose(0, 2, 1), eye, atol=1e-12)
    assert np.allclose(np.linalg.det(rotations), 1.0)


def test_geodesic_distance_to_itself_is_zero_and_symmetric(rotations):
    assert np.allclose(geodesic_distance(rotations, rotations), 0.0, atol=1e-6)
    d12 = geodesic_distance(rotations[:-1], rotations[1:])
    assert np.allclose(d12, geodesic_distance(rotations[1:], rotations[:-1]))
    assert np.all((d12 >= 0) & (d12 <= np.pi + 1e-12))


def test_geodesic_distance_of_a_known_turn():
    assert np.isclose(geodesic_distance(rotation_about_z(0.7), np.eye(3)), 0.7)


def test_quaternion_round_trip_has_nonnegative_w(rotations):
    quats = matrix_to_quat(rotations)
    assert np.all(quats[:, 3] >= 0)
    assert np.allclose(quat_to_matrix(quats), rotations, atol=1e-12)


def test_yaw_leaves_gravity_direction_unchanged(rotations):
    turned = rotation_about_z(1.234) @ rotations
    assert np.allclose(gravity_direction(turned), gravity_direction(rotations), atol=1e-12)


def test_min_over_yaw_of_geodesic_is_angle_between_gravity_directions(rotations):
    yaws = np.linspace(-np.pi, np.pi, 3601)
    turns = np.stack([rotation_about_z(y) for y in yaws])
    for r1, r2 in zip(rotations[:8], rotations[8:16]):
        best = geodesic_distance(turns @ r1, r2).min()
        expected = angle_between(gravity_direction(r1), gravity_direction(r2))
        assert abs(best - expected) < 2e-3


def test_shortest_arc_maps_and_is_minimal():
    rng = np.random.default_rng(1)
    for _ in range(20):
        a, b = rng.standard_normal((2, 3))
        a /= np.linalg.norm(a)
        b /= np.linalg.norm(b)
        rot = shortest_arc(a, b)
        assert np.allclose(rot @ a, b, atol=1e-12)
        assert np.isclose(geodesic_distance(rot, np.eye(3)), angle_between(a, b))
    flip = shortest_arc([0, 0, 1.0], [0, 0, -1.0])
    assert np.allclose(flip @ [0, 0, 1.0], [0, 0, -1.0])


def test_placement_rotation_has_requested_gravity_direction():
    down = np.array([0.3, -0.5, 0.8])
    down /= np.linalg.norm(down)
    assert np.allclose(gravity_direction(placement_rotation(down, yaw=2.0)), down)
