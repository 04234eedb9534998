"""Segmentation of scene clouds (stableplace.perception.segment) on synthetic scenes: observed
parts on a sampled, noisy table patch, moved into a random "world" frame (tests/scenes.py)."""

import json
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from scenes import coarsened, make_scene, random_world, table_patch
from scipy.spatial import cKDTree

import stableplace
from stableplace.geometry.cloud_io import read_cloud, write_cloud
from stableplace.geometry.pointcloud import PointCloud, PointCloudError, as_point_cloud
from stableplace.geometry.pose import Pose
from stableplace.perception.plane_fit import (_count_inliers_naive, count_inliers, fit_plane,
                                              plane_hypotheses, point_spacing)
from stableplace.perception.segment import SegmentationError, segment, table_frame
from stableplace.perception.table import find_table

#: Parts with large flat faces, the hardest case for find_table's false positives.
FLAT_FACED = ("t_nut", "square_nut", "hex_nut", "angle_bracket", "key", "spur_gear",
              "flange_nut", "retaining_ring")
ONE_DEGREE = np.cos(np.radians(1.0))


@pytest.fixture(scope="module")
def parts():
    """Two observed parts, the first larger, on a 1.5 mm grid (table frame, z = 0 table)."""
    big, _ = stableplace.observe("t_nut:0", noise=True, seed=0)
    small, _ = stableplace.observe("hex_nut:1", noise=True, seed=1, scale=0.6)
    return coarsened(big, 0.0015), coarsened(small, 0.0015)


@pytest.fixture(scope="module")
def clean_clouds():
    """Object-only observed clouds of flat-faced parts, as ``observe`` writes them."""
    return {f"{name}:{k % 2}": stableplace.observe(f"{name}:{k % 2}", noise=bool(k % 2),
                                                    seed=k)[0]
            for k, name in enumerate(FLAT_FACED)}


def two_part_scene(parts, seed, height=0.75):
    rng = np.random.default_rng(seed)
    world = random_world(rng, height)
    return make_scene(parts, [(0.0, 0.0), (0.06, 0.025)], rng, world)


@pytest.mark.parametrize("seed", range(4))
def test_plane_and_table_frame_match_the_truth(parts, seed):
    scene = two_part_scene(parts, seed, height=0.75 if seed else 0.0)
    result = segment(scene.cloud)
    world = scene.world_from_table
    up = world.rotation[:, 2]                      # the true table normal, world frame
    assert result.plane[:3] @ up > ONE_DEGREE      # oriented toward the cameras' side
    assert abs(result.plane[3] + up @ world.translation) < 0.002
    # The recovered frame differs from the true one by a turn about z and a shift in xy.
    difference = result.table_from_input @ world
    assert difference.rotation[2, 2] > ONE_DEGREE
    assert abs(difference.translation[2]) < 0.002
    assert 0.0 < result.noise < 0.001 and result.margin < 0.002


@pytest.mark.parametrize("noise", [1e-4, 1.5e-3])
def test_the_noise_is_measured_on_the_table(parts, noise):
    """Noise well under and well over the point spacing (1.5 mm here)."""
    rng = np.random.default_rng(7)
    scene = make_scene(parts, [(0.0, 0.0), (0.06, 0.025)], rng, random_world(rng),
                       noise=noise)
    result = segment(scene.cloud)
    assert abs(result.noise / noise - 1.0) < 0.2
    difference = result.table_from_input @ scene.world_from_table
    assert difference.rotation[2, 2] > ONE_DEGREE and abs(difference.translation[2]) < 0.002
    assert np.mean(scene.labels[result.object_index] == 1) > 0.99


@pytest.mark.parametrize("seed", range(3))
def test_the_object_cloud_is_the_part_in_the_table_frame(parts, seed):
    scene = two_part_scene(parts, 10 + seed)
    result = segment(scene.cloud)
    labels = scene.labels[result.object_index]
    assert np.mean(labels == 1) > 0.99                      # the larger part, little else
    truth = scene.objects_in_table[0]
    assert np.count_nonzero(labels == 1) >= 0.9 * len(truth)
    # Same shape: each kept point is where the true frame change puts the part's point.
    mine = result.object_cloud.points
    difference = result.table_from_input @ scene.world_from_table
    gaps, _ = cKDTree(difference.apply(truth)).query(mine[labels == 1])
    assert gaps.max() < 1e-4
    heights = mine[:, 2]
    assert abs(heights.min() - truth[:, 2].min()) < 0.002   # the bottom edge survives
    assert abs(heights.max() - truth[:, 2].max()) < 0.001
    assert np.linalg.norm(mine.mean(axis=0)[:2]) < 1e-9     # centred above x = y = 0
    # Normals turn with the points: the object's normals, still facing the cameras.
    assert np.allclose(result.object_cloud.normals, scene.cloud.normals[result.object_index]
                       @ result.table_from_input.rotation.T)
    chosen = [c for c in result.clusters if c.chosen]
    # The cluster less its stray points (statistical_inliers) is the object.
    assert len(chosen) == 1 and 0.95 * chosen[0].size <= len(result.object_index) \
        <= chosen[0].size
    assert len(result.clusters) == 2


def test_near_picks_the_other_object(parts):
    scene = two_part_scene(parts, 20)
    small_centre = scene.world_from_table.apply(scene.objects_in_table[1].mean(axis=0))
    result = segment(scene.cloud, near=small_centre + 0.01)
    assert np.mean(scene.labels[result.object_index] == 2) > 0.99
    assert np.linalg.norm(result.object_cloud.points.mean(axis=0)[:2]) < 1e-9


def test_two_equal_objects_without_near_are_refused(parts):
    rng = np.random.default_rng(3)
    scene = make_scene([parts[0], parts[0]], [(0.0, 0.0), (0.06, 0.0)], rng,
                       random_world(rng))
    with pytest.raises(SegmentationError, match="--near"):
        segment(scene.cloud)
    both = segment(scene.cloud, near=scene.world_from_table.apply([0.06, 0.0, 0.01]))
    assert np.mean(scene.labels[both.object_index] == 2) > 0.99


def test_a_cloud_without_a_table_is_refused(parts, clean_clouds):
    blob = np.random.default_rng(0).normal(0.0, 0.02, (3000, 3))
    with pytest.raises(SegmentationError, match="no support plane"):
        segment(blob)
    for cloud in list(clean_clouds.values())[:3]:            # object-only clouds
        with pytest.raises(SegmentationError, match="no support plane"):
            segment(cloud)


def test_a_table_with_nothing_on_it_is_refused():
    rng = np.random.default_rng(0)
    table, normals = table_patch([np.zeros((1, 3))], 0.002, 0.1, rng)
    world = random_world(rng)
    empty = PointCloud(table, normals).transformed(world.rotation, world.translation)
    for cloud in (empty, empty.points):                      # with and without normals
        with pytest.raises(SegmentationError, match="nothing stands on the support plane"):
            segment(cloud)


def test_segmentation_is_reproducible_and_takes_any_cloud(parts):
    scene = two_part_scene(parts, 30)
    first = segment(scene.cloud)
    again = stableplace.segment(SimpleNamespace(points=scene.cloud.points,
                                                normals=scene.cloud.normals))
    assert first.table_from_input == again.table_from_input
    np.testing.assert_array_equal(first.object_index, again.object_index)
    bare = stableplace.segment(scene.cloud.points)            # no normals: side of the objects
    assert bare.plane[:3] @ first.plane[:3] > ONE_DEGREE
    assert bare.object_cloud.normals is None
    data = json.loads(json.dumps(first.to_dict()))
    assert np.allclose(data["table_from_input"], first.table_from_input.matrix, atol=1e-8)
    assert sum(c["chosen"] for c in data["clusters"]) == 1


def test_as_point_cloud_coerces_arrays_and_cloud_objects():
    points = np.random.default_rng(0).normal(size=(100, 3)) * 0.01
    normals = points / np.linalg.norm(points, axis=1, keepdims=True)
    cloud = as_point_cloud(points)
    assert cloud.normals is None and np.array_equal(cloud.points, points)
    assert as_point_cloud(cloud) is cloud
    assert np.allclose(as_point_cloud(np.hstack([points, normals])).normals, normals)
    with_normals = as_point_cloud(SimpleNamespace(points=points.tolist(), normals=normals))
    assert np.allclose(with_normals.normals, normals)
    # Open3D keeps an empty normals array on a cloud without normals.
    assert as_point_cloud(SimpleNamespace(points=points, normals=np.empty((0, 3)))).normals \
        is None
    with pytest.raises(PointCloudError, match="scene"):
        as_point_cloud("not a cloud", "scene")
    with pytest.raises(PointCloudError, match=r"\(N, 3\)"):
        as_point_cloud(points[:, :2])


# -- find_table --------------------------------------------------------------------------
def test_find_table_sees_no_table_in_object_clouds(clean_clouds):
    for name, cloud in clean_clouds.items():
        assert find_table(cloud) is None, name
        assert find_table(cloud.points) is None, name         # without normals too


@pytest.mark.parametrize("width", [0.01, 0.03])
def test_find_table_sees_a_table_ring_around_the_object(clean_clouds, width):
    rng = np.random.default_rng(int(width * 1000))
    for name, cloud in clean_clouds.items():
        spacing = point_spacing(cloud.points, rng)
        ring, ring_normals = table_patch([cloud.points], spacing, width, rng, shape="ring")
        world = random_world(rng)
        scene = PointCloud(np.concatenate([cloud.points, ring]),
                           np.concatenate([cloud.normals, ring_normals])
                           ).transformed(world.rotation, world.translation)
        for given in (scene, scene.points):
            table = find_table(given)
            assert table is not None, name
            assert table.normal @ world.rotation[:, 2] > ONE_DEGREE, name
            assert table.inliers[len(cloud):].mean() > 0.95, name


def test_find_table_sees_the_table_of_a_whole_scene(parts):
    scene = two_part_scene(parts, 40)
    table = find_table(scene.cloud)
    assert table is not None
    assert table.normal @ scene.world_from_table.rotation[:, 2] > ONE_DEGREE
    assert table.inliers[scene.labels == 0].mean() > 0.95


# -- RANSAC's vectorised scoring ------------------------------------------------------------
def test_inlier_counts_match_the_naive_reference():
    rng = np.random.default_rng(0)
    points = np.concatenate([np.column_stack([rng.uniform(-1, 1, (150, 2)),
                                              rng.normal(0, 0.01, 150)]),
                             rng.uniform(-1, 1, (50, 3))])
    triples = rng.integers(0, len(points), (70, 3))          # > one block of planes
    triples[0] = [3, 3, 4]                                    # degenerate: a repeated point
    normals, offsets = plane_hypotheses(points, triples)
    assert np.isnan(offsets[0])
    valid = np.isfinite(offsets)
    assert np.allclose(np.linalg.norm(normals[valid], axis=1), 1.0)
    for k in np.flatnonzero(valid)[:5]:                       # each plane holds its triple
        assert np.allclose(points[triples[k]] @ normals[k] + offsets[k], 0.0, atol=1e-12)
    for threshold in (0.005, 0.05):
        np.testing.assert_array_equal(
            count_inliers(points, normals[valid], offsets[valid], threshold),
            _count_inliers_naive(points, normals[valid], offsets[valid], threshold))


def test_fit_plane_finds_a_plane_among_outliers():
    rng = np.random.default_rng(1)
    plane = np.column_stack([rng.uniform(-0.1, 0.1, (2000, 2)), rng.normal(0, 2e-4, 2000)])
    outliers = rng.uniform(-0.1, 0.1, (3000, 3))
    pose = Pose.from_rotvec([0.4, -0.9, 0.2], [0.1, 0.2, 0.7])
    points = pose.apply(np.concatenate([plane, outliers]))
    fitted = fit_plane(points, point_spacing(points, rng), rng)
    assert abs(fitted.normal @ pose.rotation[:, 2]) > ONE_DEGREE
    assert abs(fitted.equation[3] * np.sign(fitted.normal @ pose.rotation[:, 2])
               + pose.rotation[:, 2] @ pose.translation) < 5e-4
    assert fitted.inliers[:2000].mean() > 0.95
    assert 1e-4 < fitted.noise < 4e-4


# -- the command ----------------------------------------------------------------------------
def test_segment_command_writes_the_object_and_the_frame(parts, tmp_path):
    scene = two_part_scene(parts, 50)
    scene_file, out, table = tmp_path / "scene.ply", tmp_path / "object.ply", tmp_path / "t.json"
    write_cloud(scene.cloud, scene_file)
    result = subprocess.run([sys.executable, "-m", "stableplace", "segment", str(scene_file),
                             "-o", str(out), "--table-out", str(table), "--json"],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    printed = json.loads(result.stdout)
    assert printed == json.loads(table.read_text())
    expected = segment(read_cloud(scene_file))
    assert np.allclose(printed["table_from_input"], expected.table_from_input.matrix,
                       atol=1e-8)
    assert np.allclose(read_cloud(out).points, expected.object_cloud.points)


def test_segment_command_takes_near_and_prints_the_frame(parts, tmp_path):
    scene = two_part_scene(parts, 60)
    scene_file, out = tmp_path / "scene.npy", tmp_path / "small.xyz"
    write_cloud(scene.cloud, scene_file)
    near = scene.world_from_table.apply(scene.objects_in_table[1].mean(axis=0))
    result = subprocess.run([sys.executable, "-m", "stableplace", "segment", str(scene_file),
                             "-o", str(out), "--near", ",".join(f"{v:.4f}" for v in near)],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "table_from_input" in result.stdout and "cluster 2 of 2" in result.stdout
    small = np.count_nonzero(scene.labels == 2)
    assert 0.9 * small <= len(read_cloud(out)) <= small


@pytest.mark.parametrize("normal", [[1.0, 0.0, 0.0], [0.3, -0.5, 0.8], [0.0, 0.0, -1.0]])
def test_table_frame_is_right_handed_with_z_along_the_normal(normal):
    normal = np.array(normal) / np.linalg.norm(normal)
    centre = np.array([0.2, -0.1, 0.5])
    frame = table_frame(np.append(normal, -0.3), centre)
    rotation = frame.rotation
    assert np.allclose(rotation @ rotation.T, np.eye(3)) and np.linalg.det(rotation) > 0
    assert np.allclose(rotation[2], normal)
    origin = frame.inverse().translation
    assert np.isclose(origin @ normal, 0.3)                 # on the plane
    assert np.allclose(np.cross(origin - centre, normal), 0.0)   # under the centre
    x_axis = rotation[0]
    reference = np.eye(3)[1] if abs(normal[0]) > 0.99 else np.eye(3)[0]
    assert x_axis @ reference > 0.0 and abs(x_axis @ normal) < 1e-12
