"""Point-cloud validation, file round trips, malformed files, and the fast/naive op twins."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from stableplace.geometry.cloud_io import CLOUD_SUFFIXES, read_cloud, write_cloud
from stableplace.geometry.pointcloud import (
    PointCloud,
    PointCloudError,
    _estimate_normals_naive,
    _voxel_downsample_naive,
    estimate_normals,
    validate_points,
    voxel_downsample,
)


def _box_points(n: int = 200, seed: int = 0) -> np.ndarray:
    """Points filling a 10 x 6 x 4 cm box around (0.1, -0.2, 0.3): a valid, non-degenerate cloud."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-0.5, 0.5, size=(n, 3)) * [0.10, 0.06, 0.04] + [0.1, -0.2, 0.3]


def _sphere_points(n: int = 2000, radius: float = 0.05, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    directions = rng.normal(size=(n, 3))
    return radius * directions / np.linalg.norm(directions, axis=1, keepdims=True)


def _cloud(with_normals: bool) -> PointCloud:
    points = _box_points()
    normals = np.random.default_rng(2).normal(size=points.shape) if with_normals else None
    return PointCloud(points, normals)


def _assert_one_line_error(message: str) -> None:
    assert message and "\n" not in message


# --------------------------------------------------------------------------- PointCloud


def test_pointcloud_is_read_only_float64_with_unit_normals():
    source = _box_points().astype(np.float32)
    cloud = PointCloud(source, np.tile([0.0, 0.0, 2.0], (len(source), 1)))
    assert cloud.points.dtype == np.float64 and not cloud.points.flags.writeable
    np.testing.assert_allclose(np.linalg.norm(cloud.normals, axis=1), 1.0)
    source[:] = 0.0  # the cloud holds its own copy
    assert np.ptp(cloud.points[:, 0]) > 0.05
    assert len(cloud) == len(source)


def test_transformed_rotates_points_and_normals():
    cloud = _cloud(with_normals=True)
    quarter_turn_z = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    moved = cloud.transformed(quarter_turn_z, [0.0, 0.0, 1.0])
    np.testing.assert_allclose(moved.points, cloud.points @ quarter_turn_z.T + [0, 0, 1])
    np.testing.assert_allclose(moved.normals, cloud.normals @ quarter_turn_z.T)
    np.testing.assert_allclose(moved.centroid, quarter_turn_z @ cloud.centroid + [0, 0, 1])


def test_subset_keeps_matching_normals():
    cloud = _cloud(with_normals=True)
    part = cloud.subset(np.arange(0, len(cloud), 2))
    np.testing.assert_array_equal(part.points, cloud.points[::2])
    np.testing.assert_allclose(part.normals, cloud.normals[::2], rtol=0, atol=1e-15)


@pytest.mark.parametrize(
    ("points", "expected"),
    [
        (np.empty((0, 3)), "empty"),
        (np.array([]), "empty"),
        (np.zeros((50, 2)), "(N, 3)"),
        (np.vstack([_box_points(), [[np.nan, 0.0, 0.0]]]), "NaN"),
        (_box_points(10), "only 10 points"),
        (np.linspace(0, 0.1, 100)[:, None] * [1.0, 2.0, 3.0], "on a line"),
        (_box_points() * [1.0, 1.0, 0.0], "on a plane"),
        (_box_points() * 50.0, "millimetres"),  # 5 m across
        (_box_points() * 1e-3, "less than 1 mm"),
    ],
    ids=["empty", "empty-1d", "two-columns", "nan", "too-few", "line", "plane", "5m", "tiny"],
)
def test_validate_points_rejects_bad_clouds_in_one_line(points, expected):
    with pytest.raises(PointCloudError) as caught:
        validate_points(points, label="scan.ply")
    message = str(caught.value)
    _assert_one_line_error(message)
    assert message.startswith("scan.ply:") and expected in message


def test_a_wide_table_with_a_small_part_on_it_is_not_a_plane():
    """A scene is mostly table: half a million points on a metre of table and a few
    hundred on a 4 mm pin are flat on average (their smallest singular value is tiny),
    but not a plane; a plane with noise of a micrometre is one."""
    rng = np.random.default_rng(0)
    table = np.c_[rng.uniform(-0.8, 0.8, (200_000, 2)), rng.normal(0, 2e-4, 200_000)]
    pin = np.c_[rng.uniform(-0.02, 0.02, (300, 1)), rng.uniform(-0.002, 0.002, (300, 1)),
                rng.uniform(0.0, 0.004, (300, 1))]
    assert len(PointCloud(np.vstack([table, pin]))) == 200_300
    with pytest.raises(PointCloudError, match="on a plane"):
        validate_points(np.c_[table[:, :2], rng.normal(0, 1e-7, len(table))])


@pytest.mark.parametrize(
    ("normals", "expected"),
    [
        (np.ones((10, 3)), "shape"),
        (np.vstack([np.ones((199, 3)), [[np.inf, 0, 0]]]), "infinite"),
        (np.vstack([np.ones((199, 3)), [[0.0, 0, 0]]]), "zero length"),
    ],
)
def test_validate_points_rejects_bad_normals(normals, expected):
    with pytest.raises(PointCloudError, match=expected) as caught:
        PointCloud(_box_points(), normals)
    _assert_one_line_error(str(caught.value))


# --------------------------------------------------------------------------- round trips

_FORMATS = [
    (".ply", True, 0.0),
    (".ply", False, 0.0),
    (".pcd", True, 1e-6),  # PCD is written as float32
    (".pcd", False, 1e-6),
    (".npy", True, 0.0),
    (".xyz", False, 0.0),
]


@pytest.mark.parametrize("with_normals", [False, True], ids=["points", "normals"])
@pytest.mark.parametrize(("suffix", "binary", "atol"), _FORMATS, ids=lambda v: str(v))
def test_round_trip_preserves_points_and_order(tmp_path, suffix, binary, atol, with_normals):
    cloud = _cloud(with_normals)
    path = tmp_path / f"cloud{suffix}"
    write_cloud(cloud, path, binary=binary)
    back = read_cloud(path)
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left behind
    if atol == 0.0:
        np.testing.assert_array_equal(back.points, cloud.points)
    else:
        np.testing.assert_allclose(back.points, cloud.points, rtol=0, atol=atol)
    if with_normals:
        np.testing.assert_allclose(back.normals, cloud.normals, rtol=0, atol=max(atol, 1e-12))
    else:
        assert back.normals is None


def test_supported_suffixes_are_all_round_tripped():
    assert {suffix for suffix, _, _ in _FORMATS} == set(CLOUD_SUFFIXES)


def test_binary_ply_with_colour_between_coordinates(tmp_path):
    points = _box_points(64)
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment from a scanner\n"
        "element vertex 64\nproperty float x\nproperty uchar red\nproperty uchar green\n"
        "property uchar blue\nproperty float y\nproperty float z\nproperty int intensity\n"
        "element face 0\nproperty list uchar int vertex_indices\nend_header\n"
    )
    body = b"".join(struct.pack("<f3Bffi", x, 10, 20, 30, y, z, -7) for x, y, z in points)
    path = tmp_path / "scan.ply"
    path.write_bytes(header.encode("ascii") + body)
    cloud = read_cloud(path)
    np.testing.assert_allclose(cloud.points, points, rtol=0, atol=1e-6)
    assert cloud.normals is None


def test_big_endian_ply_with_element_before_vertex(tmp_path):
    points = _box_points(40)
    header = (
        "ply\nformat binary_big_endian 1.0\n"
        "element camera 2\nproperty double f\nproperty ushort id\n"
        "element vertex 40\nproperty double x\nproperty double y\nproperty double z\n"
        "property int8 label\nend_header\n"
    )
    camera = struct.pack(">dH", 1.0, 1) * 2
    body = b"".join(struct.pack(">dddb", x, y, z, 3) for x, y, z in points)
    path = tmp_path / "scan.ply"
    path.write_bytes(header.encode("ascii") + camera + body)
    np.testing.assert_array_equal(read_cloud(path).points, points)


def test_pcd_nan_rows_are_dropped(tmp_path):
    points = _box_points(50)
    with_holes = np.insert(points, [0, 10, 10, 50], np.nan, axis=0)
    lines = [
        "VERSION 0.7", "FIELDS x y z rgb", "SIZE 4 4 4 4", "TYPE F F F U", "COUNT 1 1 1 1",
        f"WIDTH {len(with_holes)}", "HEIGHT 1", f"POINTS {len(with_holes)}", "DATA ascii",
    ]  # fmt: skip
    lines += [f"{x:.17g} {y:.17g} {z:.17g} 4278190080" for x, y, z in with_holes]
    path = tmp_path / "organised.pcd"
    path.write_text("\n".join(lines) + "\n")
    np.testing.assert_allclose(read_cloud(path).points, points, rtol=0, atol=1e-12)


def test_pcd_all_nan_is_an_error(tmp_path):
    lines = ["VERSION .7", "FIELDS x y z", "SIZE 4 4 4", "TYPE F F F", "WIDTH 40", "HEIGHT 1"]
    lines.append("DATA ascii")
    path = tmp_path / "blank.pcd"
    path.write_text("\n".join(lines + ["nan nan nan"] * 40) + "\n")
    with pytest.raises(PointCloudError, match="all 40 points are NaN"):
        read_cloud(path)


def test_binary_compressed_pcd_is_refused(tmp_path):
    path = tmp_path / "packed.pcd"
    header = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 40\n"
    header += "DATA binary_compressed\n"
    path.write_bytes(header.encode("ascii") + b"\x00\x01")
    with pytest.raises(PointCloudError, match="binary_compressed PCD is not supported"):
        read_cloud(path)


def test_xyz_with_commas_and_comments(tmp_path):
    points = _box_points(40)
    text = "# exported\n\n" + "\n".join(f"{x:.17g}, {y:.17g},{z:.17g}  # p" for x, y, z in points)
    path = tmp_path / "cloud.xyz"
    path.write_text(text)
    np.testing.assert_array_equal(read_cloud(path).points, points)


def test_read_cloud_min_points_is_honoured(tmp_path):
    path = tmp_path / "small.npy"
    np.save(path, _box_points(10))
    with pytest.raises(PointCloudError, match="only 10 points"):
        read_cloud(path)
    assert len(read_cloud(path, min_points=8).subset(slice(0, 9))) == 9


# --------------------------------------------------------------------------- bad files


def _truncated_binary_ply(tmp_path):
    path = tmp_path / "short.ply"
    write_cloud(PointCloud(_box_points()), path, binary=True)
    path.write_bytes(path.read_bytes()[:-100])
    return path


def _text_named_ply(tmp_path):
    path = tmp_path / "notes.ply"
    path.write_text("these are my notes\nnot a cloud\n")
    return path


def _npy_with_points_on_a_line(tmp_path):
    path = tmp_path / "line.npy"
    np.save(path, np.linspace(0, 0.1, 100)[:, None] * [1.0, 2.0, 3.0])
    return path


def _xyz_in_millimetres(tmp_path):
    path = tmp_path / "mm.xyz"
    np.savetxt(path, _box_points() * 1000.0)
    return path


def _pickled_npy(tmp_path):
    path = tmp_path / "objects.npy"
    np.save(path, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    return path


@pytest.mark.parametrize(
    ("make_file", "expected"),
    [
        (_truncated_binary_ply, "truncated"),
        (_text_named_ply, "not a PLY file"),
        (_npy_with_points_on_a_line, "on a line"),
        (_xyz_in_millimetres, "millimetres"),
        (_pickled_npy, "corrupt"),
        (lambda tmp_path: tmp_path / "missing.ply", "no such file"),
        (lambda tmp_path: tmp_path / "cloud.txt", "unknown point-cloud suffix '.txt'"),
    ],
    ids=["truncated-ply", "text-ply", "line-npy", "mm-xyz", "pickle-npy", "missing", "txt"],
)
def test_bad_files_raise_one_line_naming_the_file(tmp_path, make_file, expected):
    path = make_file(tmp_path)
    with pytest.raises(PointCloudError) as caught:
        read_cloud(path)
    message = str(caught.value)
    _assert_one_line_error(message)
    assert message.startswith(str(path)) and expected in message


def test_write_refuses_unknown_suffix_and_missing_folder(tmp_path):
    cloud = _cloud(with_normals=False)
    with pytest.raises(PointCloudError, match="supported: .ply, .pcd, .npy, .xyz"):
        write_cloud(cloud, tmp_path / "cloud.obj")
    with pytest.raises(PointCloudError, match="does not exist"):
        write_cloud(cloud, tmp_path / "nowhere" / "cloud.ply")


# --------------------------------------------------------------------------- operations


def test_voxel_downsample_matches_naive():
    rng = np.random.default_rng(3)
    points = rng.uniform(-0.05, 0.05, size=(3000, 3))  # negative keys exercise floor()
    normals = rng.normal(size=points.shape)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    fast_points, fast_normals = voxel_downsample(points, 0.01, normals)
    slow_points, slow_normals = _voxel_downsample_naive(points, 0.01, normals)
    assert 100 < len(fast_points) < len(points)
    np.testing.assert_allclose(fast_points, slow_points, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast_normals, slow_normals, rtol=0, atol=1e-9)
    shuffled, _ = voxel_downsample(points[rng.permutation(len(points))], 0.01)
    np.testing.assert_allclose(shuffled, fast_points, rtol=0, atol=1e-12)


def test_estimate_normals_matches_naive():
    points = _box_points(300, seed=4)
    fast = estimate_normals(points, k=10, viewpoint=[0.0, 0.0, 1.0])
    slow = _estimate_normals_naive(points, k=10, viewpoint=[0.0, 0.0, 1.0])
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-8)


def test_estimate_normals_on_a_sphere_point_outwards():
    points = _sphere_points()
    normals = estimate_normals(points, k=16)
    radial = points / np.linalg.norm(points, axis=1, keepdims=True)
    agreement = np.einsum("ij,ij->i", normals, radial)
    assert np.mean(agreement > 0.95) > 0.99


def test_estimate_normals_towards_viewpoint_on_a_plane():
    rng = np.random.default_rng(5)
    points = np.column_stack([rng.uniform(0, 0.2, size=(500, 2)), np.zeros(500)])
    unoriented = estimate_normals(points)
    np.testing.assert_allclose(np.abs(unoriented[:, 2]), 1.0, atol=1e-9)
    below = estimate_normals(points, viewpoint=[0.1, 0.1, -1.0])
    np.testing.assert_allclose(below[:, 2], -1.0, atol=1e-9)


def test_statistical_inliers_agree_with_the_naive_reference_and_drop_strays():
    from stableplace.geometry.pointcloud import (_statistical_inliers_naive,
                                                 statistical_inliers)
    rng = np.random.default_rng(3)
    surface = _box_points(400)
    strays = rng.uniform(-1, 1, (6, 3)) * 0.05 + [0.0, 0.0, 0.08]
    points = np.vstack([surface, strays])
    fast = statistical_inliers(points)
    assert np.array_equal(fast, _statistical_inliers_naive(points))
    assert not fast[-6:].any() and fast[:-6].mean() > 0.95
    assert statistical_inliers(points[:5]).all()          # too few to judge: all kept

