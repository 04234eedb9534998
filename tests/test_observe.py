"""Simulated cameras: what they see of a part resting on the table."""

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from stableplace.geometry.cloud_io import read_cloud, write_cloud
from stableplace.geometry.pose import Pose
from stableplace.objects.catalog import make_part
from stableplace.observation import observe
from stableplace.sim.camera import CameraPose, DepthNoise, Intrinsics, object_points
from stableplace.sim.observe import ObservationConfig, observe_placement
from stableplace.sim.world import World, resting_position


@pytest.fixture(scope="module")
def t_nut():
    return make_part("t_nut", 0, "test")


@pytest.fixture(scope="module")
def t_nut_cloud(t_nut):
    rotation = np.eye(3)
    position = resting_position(t_nut, rotation) + [0.05, -0.02, 0.0]
    return observe_placement(t_nut, Pose(rotation, position),
                             rng=np.random.default_rng(0)), position


def test_one_view_of_a_box_back_projects_onto_its_faces(solids):
    box = solids["box"]
    with World() as world:
        body = world.add_object(box, visual=True)
        position = resting_position(box, np.eye(3))
        world.set_pose(body, np.eye(3), position)
        pose = CameraPose.look_at([0.3, 0.1, 0.25], position)
        points = object_points(world, body, Intrinsics(), pose, DepthNoise(),
                               np.random.default_rng(0))
    distance = np.abs(trimesh.proximity.signed_distance(box.mesh, points - position))
    assert len(points) > 1000
    assert distance.max() < 1e-4


def test_noise_free_cloud_lies_on_the_surface(t_nut, t_nut_cloud):
    cloud, position = t_nut_cloud
    distance = np.abs(trimesh.proximity.signed_distance(t_nut.mesh, cloud.points - position))
    assert distance.max() < 2e-3
    assert np.median(distance) < 5e-4


def test_underside_is_hidden_and_sides_and_top_are_covered(t_nut, t_nut_cloud):
    cloud, position = t_nut_cloud
    local = cloud.points - position
    _, _, faces = trimesh.proximity.closest_point(t_nut.mesh, local)
    normals = t_nut.mesh.face_normals[faces]
    on_underside = (normals[:, 2] < -0.9) & (cloud.points[:, 2] < 1e-3)
    assert on_underside.mean() < 0.01
    # Surface facing up or sideways has an observed point nearby almost everywhere (the
    # rest is the inside of the bore, which no camera outside sees whole).
    samples, sample_faces = trimesh.sample.sample_surface(t_nut.mesh, 3000, seed=1)
    not_down = t_nut.mesh.face_normals[sample_faces][:, 2] > -0.5
    nearest, _ = cKDTree(local).query(samples[not_down])
    assert np.mean(nearest < 3e-3) > 0.8
    # The table itself is not in the cloud.
    assert cloud.points[:, 2].min() > -5e-4


def test_normals_point_out_of_the_part(t_nut, t_nut_cloud):
    cloud, position = t_nut_cloud
    _, _, faces = trimesh.proximity.closest_point(t_nut.mesh, cloud.points - position)
    agreement = np.sum(cloud.normals * t_nut.mesh.face_normals[faces], axis=1)
    assert np.mean(agreement > 0.5) > 0.9


def test_fixed_seed_gives_an_identical_cloud_and_noise_changes_it(t_nut):
    first, pose_1 = observe(t_nut, seed=5)
    second, pose_2 = observe(t_nut, seed=5)
    assert np.array_equal(first.points, second.points) and pose_1 == pose_2
    noisy, _ = observe(t_nut, seed=5, noise=True)
    assert len(noisy) != len(first) or not np.allclose(noisy.points, first.points)


@pytest.mark.parametrize("suffix", [".ply", ".pcd", ".npy", ".xyz"])
def test_observed_cloud_round_trips_through_files(t_nut_cloud, tmp_path, suffix):
    cloud, _ = t_nut_cloud
    path = tmp_path / f"cloud{suffix}"
    write_cloud(cloud, path)
    again = read_cloud(path)
    assert np.allclose(again.points, cloud.points, atol=1e-6)


def test_observe_cli_writes_a_cloud_and_rejects_bad_input(t_nut, tmp_path):
    mesh = tmp_path / "t_nut.obj"
    t_nut.mesh.export(mesh)
    out = tmp_path / "cloud.npy"
    cli = [sys.executable, "-m", "stableplace", "observe"]
    ok = subprocess.run([*cli, str(mesh), "-o", str(out), "--views", "4"],
                        capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert len(read_cloud(out)) > 500
    for bad in ([str(tmp_path / "missing.obj"), "-o", str(out)],
                [str(mesh), "-o", str(tmp_path / "cloud.txt")],
                [str(mesh), "-o", str(out), "--placement", "sideways"]):
        result = subprocess.run([*cli, *bad], capture_output=True, text=True)
        assert result.returncode == 2
        assert result.stderr.startswith("error:") and result.stderr.count("\n") == 1


def test_default_cameras_are_within_reach_and_above_the_table():
    from stableplace.sim.observe import camera_poses
    target = np.array([0.0, 0.0, 0.01])
    poses = camera_poses(target, ObservationConfig(), np.random.default_rng(0))
    assert len(poses) == 6
    for pose in poses:
        assert 0.3 <= np.linalg.norm(pose.position - target) <= 0.6
        assert pose.position[2] > target[2]
        assert np.allclose(pose.rotation.T @ pose.rotation, np.eye(3))


def test_dataset_stores_observations(tmp_path, t_nut):
    mesh = tmp_path / "t_nut.obj"
    t_nut.mesh.export(mesh)
    cli = [sys.executable, "-m", "stableplace", "dataset"]
    subprocess.run([*cli, "build", "--meshes", str(mesh), "--drops", "80", "--touching", "4",
                    "--observations", "3", "-o", str(tmp_path / "ds"), "--quiet"],
                   check=True, capture_output=True)
    info = json.loads(subprocess.run([*cli, "info", str(tmp_path / "ds"), "--json"],
                                     check=True, capture_output=True, text=True).stdout)
    observations = info["objects"][0]["observations"]
    assert len(observations) == 3 and all(o["points"] > 500 for o in observations)
    from stableplace.dataset.storage import object_files, read_object
    record = read_object(object_files(tmp_path / "ds")[0])
    cloud, pose = record.observation(1)
    distance = np.abs(trimesh.proximity.signed_distance(record.obj.mesh,
                                                        pose.to_local(cloud.points)))
    assert distance.max() < 2e-3
    assert len(record.surface["points"]) == 2048
