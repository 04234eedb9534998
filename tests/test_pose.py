"""Pose: a rigid transform that composes like its 4×4 matrix."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stableplace.geometry.pose import Pose


def random_pose(rng: np.random.Generator) -> Pose:
    return Pose(Rotation.random(random_state=rng).as_matrix(), rng.normal(size=3))


@pytest.fixture
def rng():
    return np.random.default_rng(7)


def test_composition_and_inverse_agree_with_the_matrices(rng):
    for _ in range(20):
        a, b = random_pose(rng), random_pose(rng)
        assert np.allclose((a @ b).matrix, a.matrix @ b.matrix)
        assert np.allclose(a.inverse().matrix, np.linalg.inv(a.matrix))
        assert a @ a.inverse() == Pose.identity()


def test_apply_is_the_homogeneous_product_for_any_batch_shape(rng):
    pose = random_pose(rng)
    points = rng.normal(size=(4, 5, 3))
    naive = np.einsum("ij,...j->...i", pose.matrix, np.concatenate(
        [points, np.ones((4, 5, 1))], axis=-1))[..., :3]
    assert np.allclose(pose.apply(points), naive)
    assert np.allclose(pose.inverse().apply(pose.apply(points)), points)


def test_quaternion_is_xyzw_with_w_non_negative_and_round_trips(rng):
    for _ in range(20):
        pose = random_pose(rng)
        quat = pose.quaternion_xyzw
        assert quat[3] >= 0 and np.isclose(np.linalg.norm(quat), 1.0)
        assert Pose.from_quaternion(quat, pose.translation) == pose
    turn = Pose.from_rotvec([0.0, 0.0, np.pi / 2])
    assert np.allclose(turn.quaternion_xyzw, [0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)])


def test_json_round_trip_by_quaternion_or_matrix(rng):
    pose = random_pose(rng)
    data = json.loads(json.dumps(pose.to_dict()))
    assert Pose.from_dict(data) == pose
    assert Pose.from_dict({"matrix": data["matrix"]}) == pose


def test_poses_are_values(rng):
    rotation, translation = Rotation.random(random_state=rng).as_matrix(), rng.normal(size=3)
    pose = Pose(rotation, translation)
    rotation[0, 0] += 1.0                         # the caller's arrays are copied
    assert not np.allclose(pose.rotation, rotation)
    with pytest.raises(ValueError):
        pose.translation[0] = 1.0                 # and the pose's own cannot be changed
    assert pose != Pose(pose.rotation, pose.translation + 1e-6)
