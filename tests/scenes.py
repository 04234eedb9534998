"""Synthetic scene clouds for the segmentation tests: objects on a sampled table patch,
all moved into a "world" frame by a rigid transform, with the ground truth kept."""

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from stableplace.geometry.pointcloud import PointCloud, voxel_downsample
from stableplace.geometry.pose import Pose


@dataclass
class Scene:
    """A scene in the world frame and its truth.

    ``labels`` (N,): 0 for table points, k ≥ 1 for the points of object k − 1;
    ``world_from_table`` maps the table frame (z up, table z = 0) to the world frame.
    """

    cloud: PointCloud
    labels: np.ndarray
    world_from_table: Pose
    objects_in_table: list          # (M_k, 3) each object's points in the table frame


def coarsened(cloud: PointCloud, voxel: float) -> PointCloud:
    """An observed cloud on a coarser voxel grid (fewer points, faster tests)."""
    points, normals = voxel_downsample(cloud.points, voxel, cloud.normals)
    return PointCloud(points, normals)


def table_patch(objects, spacing, half_size, rng, noise=3e-4, shape="square",
                inner=0.0):
    """Table points (M, 3) and normals (M, 3) at z = 0 in the table frame, on a jittered
    grid of ``spacing``, with Gaussian height noise and a hole under the objects.

    shape "square": |x|, |y| ≤ half_size; "ring": within ``half_size`` of the objects'
    footprint (a band around them, ``inner`` of a gap before it).
    """
    footprint = np.concatenate([o[:, :2] for o in objects])
    low, high = footprint.min(axis=0) - half_size, footprint.max(axis=0) + half_size
    if shape == "square":
        low, high = np.full(2, -half_size), np.full(2, half_size)
    axes = [np.arange(lo, hi, spacing) for lo, hi in zip(low, high)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 2)
    grid += rng.uniform(-0.3, 0.3, grid.shape) * spacing
    gaps, _ = cKDTree(footprint).query(grid)
    keep = gaps > max(inner, 1.5 * spacing)
    if shape == "ring":
        keep &= gaps < half_size
    xy = grid[keep]
    points = np.column_stack([xy, rng.normal(0.0, noise, len(xy))])
    normals = np.column_stack([rng.normal(0.0, 0.05, (len(xy), 2)), np.ones(len(xy))])
    return points, normals / np.linalg.norm(normals, axis=1, keepdims=True)


def random_world(rng, height=0.75) -> Pose:
    """A random rigid transform: any rotation, the table's centre about ``height`` up."""
    rotation = Rotation.random(random_state=int(rng.integers(2**31))).as_matrix()
    translation = rng.uniform(-0.3, 0.3, 3) + [0.0, 0.0, height]
    return Pose(rotation, translation)


def make_scene(objects, offsets, rng, world=None, spacing=None, half_size=0.1,
               shape="square", noise=3e-4) -> Scene:
    """Object clouds (table frame, resting on z = 0, e.g. from ``stableplace.observe``)
    shifted by ``offsets`` (xy, metres) on a table patch, mapped by ``world``."""
    placed = [PointCloud(o.points + [dx, dy, 0.0], o.normals)
              for o, (dx, dy) in zip(objects, offsets)]
    if spacing is None:
        distances, _ = cKDTree(placed[0].points).query(placed[0].points, k=2)
        spacing = float(np.median(distances[:, 1]))
    table, table_normals = table_patch([o.points for o in placed], spacing, half_size,
                                       rng, noise, shape)
    points = np.concatenate([table, *(o.points for o in placed)])
    normals = np.concatenate([table_normals, *(o.normals for o in placed)])
    labels = np.concatenate([np.zeros(len(table), int),
                             *(np.full(len(o), k + 1) for k, o in enumerate(placed))])
    world = world if world is not None else Pose.identity()
    cloud = PointCloud(points, normals).transformed(world.rotation, world.translation)
    return Scene(cloud, labels, world, [o.points for o in placed])
