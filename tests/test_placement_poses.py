"""Placements as standard poses (predict/poses.py): the algebra of the input frame."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from stableplace.geometry.pointcloud import PointCloud, as_point_cloud
from stableplace.geometry.pose import Pose
from stableplace.predict import Pipeline, PredictConfig
from stableplace.predict.poses import PLACEMENTS_FORMAT, placement_result, placements_record
from stableplace.training.stages import make_stage
from stableplace.weights import LearnedStages
from tests.clouds import box_cloud


@pytest.fixture(scope="module")
def prediction_of_a_box():
    torch.manual_seed(0)
    models = {name: make_stage(name).build_model("cpu").eval()
              for name in ("generator", "refiner", "discriminator")}
    stages = LearnedStages(folders={}, points=256, **models)
    cloud = PointCloud(box_cloud((0.02, 0.03, 0.05), count=600) + [0.05, -0.02, 0.025])
    prediction = Pipeline(stages, PredictConfig(noises=16, score_threshold=0.0)).predict(cloud)
    assert prediction.placements
    return cloud, prediction


def _random_pose(rng) -> Pose:
    return Pose(Rotation.random(random_state=rng.integers(2**31)).as_matrix(),
                rng.uniform(-1, 1, 3))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_transform_moves_the_input_cloud_onto_the_same_table(prediction_of_a_box, seed):
    """Whatever frame the cloud came in, ``transform`` applied to the input points gives
    the placed cloud resting on the table, and its gravity direction is ``down``."""
    cloud, prediction = prediction_of_a_box
    rng = np.random.default_rng(seed)
    table_from_input = _random_pose(rng)
    input_points = table_from_input.to_local(cloud.points)
    result = placement_result(prediction, cloud, table_from_input)
    for pose, placement in zip(result.placements, prediction.placements):
        placed_input = Pose.from_matrix(pose.transform).apply(input_points)
        placed_table = table_from_input.apply(placed_input)
        expected = (cloud.points - prediction.centroid) @ placement.rotation.T \
            + placement.position
        assert np.allclose(placed_table, expected, atol=1e-9)
        # The table-frame up direction, seen in the input frame, is −down after the move.
        up_input = table_from_input.rotation.T @ [0.0, 0.0, 1.0]
        moved_down = Pose.from_matrix(pose.transform).rotation @ pose.down
        assert np.allclose(moved_down, -up_input, atol=1e-6)
        # quaternion + translation is the same motion as the 4×4.
        again = Pose.from_quaternion(pose.quaternion_xyzw, pose.translation)
        assert np.allclose(again.matrix, pose.transform, atol=1e-9)


def test_object_in_table_maps_the_object_frame_into_the_placement(prediction_of_a_box):
    """For a mesh observed at pose O, object_in_table takes the object's own points to
    where the placed cloud lies; for a cloud (O = I) it is transform's table-frame form."""
    cloud, prediction = prediction_of_a_box
    rng = np.random.default_rng(5)
    table_from_input, observation = _random_pose(rng), _random_pose(rng)
    result = placement_result(prediction, cloud, table_from_input, observation)
    object_points = (table_from_input @ observation).to_local(cloud.points)
    for pose, placement in zip(result.placements, prediction.placements):
        expected = (cloud.points - prediction.centroid) @ placement.rotation.T \
            + placement.position
        assert np.allclose(Pose.from_matrix(pose.object_in_table).apply(object_points),
                           expected, atol=1e-9)


def test_the_record_names_its_format_units_frames_and_keeps_the_old_fields(
        prediction_of_a_box):
    import json
    cloud, prediction = prediction_of_a_box
    table_from_input = _random_pose(np.random.default_rng(3))
    record = json.loads(json.dumps(placements_record(
        placement_result(prediction, cloud, table_from_input), "scene.ply")))
    assert record["format"] == PLACEMENTS_FORMAT and record["units"] == "m"
    assert {"input", "table", "object"} <= set(record["frames"])
    assert Pose.from_dict(record["table_from_input"]) == table_from_input
    for entry in record["placements"]:
        matrix = np.array(entry["transform"])
        assert np.allclose(matrix[3], [0, 0, 0, 1])
        assert np.allclose(matrix[:3, :3] @ matrix[:3, :3].T, np.eye(3), atol=1e-6)
        assert np.allclose(Pose.from_quaternion(entry["quaternion_xyzw"],
                                                entry["translation"]).matrix, matrix,
                           atol=1e-6)
        assert {"rotation", "position", "score", "type"} <= set(entry)   # deprecated, kept
    # Each placement's gravity direction is near one of its type's (input frame; a type
    # can hold several, the faces a symmetry makes one type).
    downs = {t["id"]: np.array(t["downs"]) for t in record["types"]}
    for entry in record["placements"]:
        assert (downs[entry["type"]] @ np.array(entry["down"])).max() > np.cos(np.deg2rad(45))


def test_anything_cloud_like_becomes_a_point_cloud():
    points = box_cloud((0.02, 0.03, 0.05), count=200)

    class Open3DLike:
        def __init__(self, points, normals):
            self.points, self.normals = points, normals

    normals = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    assert np.array_equal(as_point_cloud(points).points, points)
    cloud = as_point_cloud(Open3DLike(points, normals))
    assert cloud.normals is not None and as_point_cloud(cloud) is cloud
    assert as_point_cloud(Open3DLike(points, np.zeros((0, 3)))).normals is None
    from stableplace.geometry.pointcloud import PointCloudError
    with pytest.raises(PointCloudError):
        as_point_cloud("not a cloud")
