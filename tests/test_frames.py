"""Camera folders (perception.frames), their fusion (perception.fusion) and the simulated
frames of ``observe --frames``: real files, real renders."""

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import trimesh
from PIL import Image
from scipy.spatial import cKDTree

from stableplace.geometry.cloud_io import read_cloud
from stableplace.geometry.pose import Pose
from stableplace.objects.catalog import make_part
from stableplace.observation import observe_frames, pose_from_xyz_rpy
from stableplace.perception.frames import (DepthFrame, PinholeIntrinsics, _back_project_naive,
                                           back_project, depth_edges, read_frames,
                                           write_frames)
from stableplace.perception.fusion import (_seen_through_naive, _smooth_depth_naive, fuse,
                                           seen_through, smooth_depth)
from stableplace.sim.camera import CameraPose, DepthNoise, Intrinsics, render_frame
from stableplace.sim.world import World, resting_position

SMALL = PinholeIntrinsics(40, 30, 50.0, 52.0, 19.5, 14.0)


def random_frame(rng, intrinsics=SMALL, scale=1e-3, color=True) -> DepthFrame:
    units = rng.integers(0, 3000, (intrinsics.height, intrinsics.width))
    units[rng.random(units.shape) < 0.1] = 0
    pose = Pose.from_rotvec(rng.normal(size=3), rng.normal(size=3))
    image = rng.integers(0, 256, (intrinsics.height, intrinsics.width, 3), dtype=np.uint8)
    return DepthFrame(units * scale, intrinsics, pose, image if color else None)


def test_png_frames_round_trip_exactly_with_per_frame_intrinsics(tmp_path):
    rng = np.random.default_rng(0)
    other = replace(SMALL, fx=60.0, cx=20.25)
    frames = [random_frame(rng), random_frame(rng, other, color=False)]
    write_frames(tmp_path, frames)
    data = json.loads((tmp_path / "camera.json").read_text())
    assert data["fy"] == SMALL.fy and "fx" not in data
    assert data["frames"][1]["fx"] == 60.0 and "color" not in data["frames"][1]
    assert Image.open(tmp_path / "depth_000.png").mode == "I;16"
    again = read_frames(tmp_path)
    for frame, read in zip(frames, again):
        assert read.intrinsics == frame.intrinsics
        assert np.array_equal(read.depth, frame.depth)
        assert read.camera_to_world == frame.camera_to_world
    assert np.array_equal(again[0].color, frames[0].color) and again[1].color is None


def test_npy_frames_round_trip_to_float32(tmp_path):
    frame = random_frame(np.random.default_rng(1))
    write_frames(tmp_path, [frame], depth_format="npy")
    read = read_frames(tmp_path)[0]
    assert np.array_equal(read.depth, frame.depth.astype(np.float32).astype(np.float64))


def test_back_projection_matches_the_naive_loop():
    rng = np.random.default_rng(2)
    depth = rng.uniform(0.2, 1.0, (SMALL.height, SMALL.width))
    mask = rng.random(depth.shape) < 0.5
    assert np.allclose(back_project(depth, SMALL, mask), _back_project_naive(depth, SMALL, mask),
                       rtol=0, atol=1e-15)


def test_depth_edges_match_the_naive_loop():
    rng = np.random.default_rng(3)
    depth = rng.choice([0.0, 0.5, 0.51, 0.8], size=(12, 15))
    edges = depth_edges(depth, 0.05)
    naive = np.zeros_like(edges)
    for v in range(12):
        for u in range(15):
            for dv, du in ((0, 1), (1, 0), (0, -1), (-1, 0)):
                if 0 <= v + dv < 12 and 0 <= u + du < 15:
                    a, b = sorted((depth[v, u], depth[v + dv, u + du]))
                    naive[v, u] |= a > 0 and b - a > 0.05 * a
    assert np.array_equal(edges, naive)


def test_a_rendered_box_read_back_from_files_lies_on_its_faces(solids, tmp_path):
    """The simulator's frames follow the plain pinhole model (no offset left to apply)."""
    box = solids["box"]
    with World() as world:
        body = world.add_object(box, visual=True)
        position = resting_position(box, np.eye(3))
        world.set_pose(body, np.eye(3), position)
        frame = render_frame(world, Intrinsics(), CameraPose.look_at([0.3, 0.1, 0.25], position),
                             DepthNoise(), np.random.default_rng(0))
    write_frames(tmp_path, [frame], depth_format="npy")
    points = read_frames(tmp_path)[0].world_points()
    on_box = points[:, 2] > 1e-4
    distance = np.abs(trimesh.proximity.signed_distance(box.mesh, points[on_box] - position))
    assert on_box.sum() > 1000
    assert distance.max() < 2e-6
    # The table (z = 0): the renderer draws the plane less precisely than the box.
    table = np.abs(points[~on_box, 2])
    assert np.median(table) < 1e-5 and table.max() < 1e-4


WALL = 0.1    # the wall x = WALL stands on the floor z = 0


def corner_frames(rng, sigma: float, views: int = 4) -> list[DepthFrame]:
    """Frames of a floor (z = 0) and a wall (x = ``WALL``) from ``views`` cameras 0.4 m
    away, looking at the corner from the room's side, with depth noise ``sigma``."""
    intrinsics = PinholeIntrinsics(160, 120, 150.0, 150.0, 79.5, 59.5)
    rays = back_project(np.ones((120, 160)), intrinsics, np.ones((120, 160), bool))
    frames = []
    for k in range(views):
        angle = np.pi + np.deg2rad(-40 + 80 * k / max(views - 1, 1))
        eye = 0.4 * np.array([0.7 * np.cos(angle), 0.7 * np.sin(angle), 0.7])
        camera = CameraPose.look_at(eye, [0.05, 0.0, 0.0]).as_pose()
        directions = rays @ camera.rotation.T
        with np.errstate(divide="ignore"):
            hits = np.stack([-camera.translation[2] / directions[:, 2],
                             (WALL - camera.translation[0]) / directions[:, 0]])
        depth = np.where(hits > 0, hits, np.inf).min(axis=0).reshape(120, 160)
        depth += rng.normal(0.0, sigma, depth.shape)
        frames.append(DepthFrame(depth, intrinsics, camera))
    return frames


def corner_error(points: np.ndarray) -> np.ndarray:
    return np.minimum(np.abs(points[:, 2]), np.abs(points[:, 0] - WALL))


def test_fusing_noisy_frames_averages_the_noise_and_normals_face_the_room():
    frames = corner_frames(np.random.default_rng(4), sigma=1e-3)
    fused = fuse(frames)
    assert np.median(corner_error(fused.points)) < 0.5 * np.median(
        corner_error(frames[0].world_points()))
    on_floor = fused.points[:, 2] < 0.5 * (WALL - fused.points[:, 0])
    assert np.mean(fused.normals[on_floor, 2] > 0.9) > 0.95
    assert np.mean(fused.normals[~on_floor, 0] < -0.9) > 0.95
    exact = fuse(corner_frames(np.random.default_rng(4), sigma=0.0))
    assert np.median(corner_error(exact.points)) < 1e-9   # the crease itself is rounded
    assert np.percentile(corner_error(exact.points), 99) < 1e-3


def test_fusion_drops_far_readings_and_points_a_camera_sees_through():
    frames = corner_frames(np.random.default_rng(5), sigma=0.0)
    assert len(fuse(frames, max_depth=0.4)) < len(fuse(frames))
    # A floating speck 5 cm in front of what frame 0 sees: the other cameras see the
    # floor or the wall behind it, so it goes.
    depth = frames[0].depth.copy()
    depth[55:62, 75:82] -= 0.05
    specked = [replace(frames[0], depth=depth), *frames[1:]]
    assert corner_error(fuse(specked).points).max() < 0.01
    assert corner_error(fuse(specked[:1]).points).max() > 0.01


def test_depth_smoothing_matches_the_naive_loop_and_is_exact_on_a_sloped_plane():
    rng = np.random.default_rng(7)
    depth = rng.uniform(0.4, 0.404, (14, 17))
    depth[3:6, 4:9] = 0.6                                   # a step
    depth[rng.random(depth.shape) < 0.1] = 0.0              # holes
    assert np.allclose(smooth_depth(depth), _smooth_depth_naive(depth), rtol=0, atol=1e-15)
    # A steep plane: 1/z affine in (u, v).
    v, u = np.indices((30, 40), dtype=float)
    plane = 1.0 / (2.5 + 0.03 * u - 0.05 * v)
    assert np.allclose(smooth_depth(plane), plane, rtol=1e-12, atol=0)


def test_free_space_check_matches_the_naive_loop():
    frames = corner_frames(np.random.default_rng(8), sigma=2e-3, views=3)
    rng = np.random.default_rng(9)
    surface = np.concatenate([f.world_points()[::97] for f in frames])
    points = np.concatenate([surface, surface + rng.normal(0, 0.02, surface.shape)])
    fast = seen_through(points, frames, 1e-3)
    assert np.array_equal(fast, _seen_through_naive(points, frames, 1e-3))
    assert 0 < fast.sum() < len(points)


def test_a_turned_and_shifted_world_gives_the_same_cloud_moved():
    frames = corner_frames(np.random.default_rng(6), sigma=5e-4)
    table = pose_from_xyz_rpy([0.3, -0.2, 0.75, 4.0, -3.0, 130.0])
    moved = fuse([replace(f, camera_to_world=table @ f.camera_to_world) for f in frames])
    plain = fuse(frames)
    back = table.to_local(moved.points)
    # The voxel grid stays with the world, so points merge differently: the clouds match
    # point for point only up to a voxel, both ways.
    gap, _ = cKDTree(plain.points).query(back)
    gap_back, _ = cKDTree(back).query(plain.points)
    assert np.percentile(gap, 99) < 1.5e-3 and np.percentile(gap_back, 99) < 1.5e-3
    assert abs(len(moved) - len(plain)) < 0.1 * len(plain)
    _, nearest = cKDTree(plain.points).query(back)
    agreement = np.sum((moved.normals @ table.rotation) * plain.normals[nearest], axis=1)
    assert np.mean(agreement > 0.95) > 0.95


def test_table_pose_moves_every_camera_and_the_object_pose(tmp_path):
    part = make_part("square_nut", 0, "test")
    table = pose_from_xyz_rpy([0.1, 0.2, 0.75, 0.0, 5.0, 30.0])
    plain, pose = observe_frames(part, tmp_path / "a", views=2, seed=3)
    moved, moved_pose = observe_frames(part, tmp_path / "b", views=2, seed=3, table_pose=table)
    assert moved_pose == table @ pose
    for a, b in zip(plain, moved):
        assert b.camera_to_world == table @ a.camera_to_world
        assert np.array_equal(a.depth, b.depth)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """``observe --frames`` with a second part, noise and a turned table; then ``fuse``."""
    root = tmp_path_factory.mktemp("scene")
    cli = [sys.executable, "-m", "stableplace"]
    observed = subprocess.run([*cli, "observe", "t_nut", "--frames", str(root / "frames"),
                               "--beside", "square_nut:1", "--beside-offset", "0.1,0.02",
                               "--table-pose", "0.2,-0.1,0.75,2,-3,40", "--depth-noise",
                               "--pose-out", str(root / "pose.json")],
                              capture_output=True, text=True)
    assert observed.returncode == 0, observed.stderr
    fused = subprocess.run([*cli, "fuse", str(root / "frames"), "-o", str(root / "scene.ply")],
                           capture_output=True, text=True)
    assert fused.returncode == 0, fused.stderr
    pose = Pose.from_dict(json.loads((root / "pose.json").read_text()))
    return read_cloud(root / "scene.ply"), pose, root / "frames"


def test_noisy_simulated_frames_have_holes_at_edges_and_quantised_depth(scene):
    _, _, folder = scene
    for frame in read_frames(folder):
        units = frame.depth / 1e-4
        assert np.allclose(units, np.round(units), rtol=0, atol=1e-6)
        # The depth steps that remain between readings are noise, not edges.
        assert depth_edges(frame.depth, 0.02).mean() < 1e-4
        assert 0.01 < np.mean(frame.depth == 0) < 0.5


def test_observed_scene_holds_the_table_and_both_parts(scene):
    cloud, pose, _ = scene
    table = pose_from_xyz_rpy([0.2, -0.1, 0.75, 2, -3, 40])
    local = table.to_local(cloud.points)            # table frame: table z = 0
    part = make_part("t_nut", 0, "test")
    centre = table.to_local(pose.apply(part.com))
    assert np.mean(np.abs(local[:, 2]) < 2e-3) > 0.8         # mostly table
    # Around the parts (the noise of the far table, σ ≈ 2 mm at 1 m, lifts points too).
    around = np.linalg.norm(local[:, :2] - centre[:2], axis=1) < 0.2
    raised = local[around & (local[:, 2] > 2e-3)]
    offsets = raised[:, :2] - centre[:2]
    on_first = np.linalg.norm(offsets, axis=1) < part.extent
    on_second = np.linalg.norm(offsets - [0.1, 0.02], axis=1) < 0.04
    assert on_first.sum() > 300 and on_second.sum() > 300
    assert on_first.sum() + on_second.sum() > 0.98 * len(raised)   # nothing else floats
    # The main part's points lie on its mesh (noise: within a few mm, most far closer).
    distance = np.abs(trimesh.proximity.signed_distance(part.mesh, pose.to_local(
        cloud.points[around & (local[:, 2] > 2e-3)][on_first])))
    assert np.median(distance) < 5e-4 and np.percentile(distance, 95) < 2e-3
    # Normals face up on the table.
    flat = np.abs(local[:, 2]) < 1e-3
    assert np.mean(cloud.normals[flat] @ table.rotation[:, 2] > 0.9) > 0.9
