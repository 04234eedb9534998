"""Depth frames fused into one world-frame cloud with normals.

Point fusion on a voxel grid, not a TSDF (the reasons are those of
:mod:`stableplace.sim.observe`: parts of 5–120 mm need sub-millimetre TSDF voxels over a
whole table). Per frame, every pixel with a reading is kept unless it is beyond
``max_depth`` or next to a depth discontinuity (where real sensors put flying pixels
between the near and the far surface); its depth is averaged with the neighbours that
continue its surface (:func:`smooth_depth`: voxel averaging alone cannot average noise
larger than a voxel) and its normal comes from its neighbours in the image, oriented
towards the camera. All frames' points and normals are then averaged per voxel. Last, a
free-space check drops a fused point that another camera sees through: one lying clearly
in front of the surface that camera measured around the point's pixel. The accuracy is
measured in docs/experiments/2026-12-22-fusion.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.ndimage import minimum_filter

from stableplace.errors import StableplaceError
from stableplace.geometry.pointcloud import PointCloud, voxel_downsample
from stableplace.perception.frames import DepthFrame, depth_edges, pixel_rays, read_frames

#: Default voxel side (m): a fifth of the smallest parts (5 mm); the object's cloud is
#: re-sampled by the predictor anyway.
VOXEL_SIZE = 1e-3
#: Default depth limit (m): the table around the parts, not the far side of the room.
MAX_DEPTH = 1.0
#: A step between 4-neighbours above this share of the depth is a discontinuity.
EDGE_JUMP = 0.03
#: Image step (pixels) of the tangents that give a pixel's normal.
NORMAL_STEP = 2
#: Depth smoothing: window half-width (pixels), and the largest second difference of a
#: pair of opposite neighbours (share of the depth) for the pair to be averaged in.
SMOOTH_RADIUS = 1
SMOOTH_JUMP = 0.01
#: Free-space check: a point is seen through when it lies this share of the depth (at
#: least ``FREE_SPACE_VOXELS`` voxels) in front of what another camera measured.
FREE_SPACE_RATIO = 0.02
FREE_SPACE_VOXELS = 3
#: Half-width (pixels) of the window whose nearest reading the free-space check uses, so
#: that a point on a silhouette is not judged by the background beside it.
FREE_SPACE_WINDOW = 2


def fuse(frames: list[DepthFrame] | str | Path, voxel_size: float = VOXEL_SIZE,
         max_depth: float = MAX_DEPTH) -> PointCloud:
    """Fuse depth frames (or the camera folder holding them) into a world-frame cloud.

    Args:
        frames: :class:`DepthFrame` s, or a folder that :func:`read_frames` reads.
        voxel_size: side (m) of the averaging voxels, aligned with the world origin.
        max_depth: readings farther than this (m, along the optical axis) are dropped.

    Returns:
        The (N, 3) world-frame cloud, one point per occupied voxel, with unit normals that
        face the cameras which saw the surface. Nothing is cropped but ``max_depth``: the
        table and everything else in view stay.

    Raises:
        StableplaceError: a bad folder (see :func:`read_frames`), a non-positive
            ``voxel_size`` or ``max_depth``, or too few valid readings for a cloud.
    """
    if isinstance(frames, (str, Path)):
        frames = read_frames(frames)
    for name, value in (("voxel_size", voxel_size), ("max_depth", max_depth)):
        if not (np.isfinite(value) and value > 0):
            raise StableplaceError(f"{name} must be a positive number of metres, got {value}")
    points, normals = [], []
    for frame in frames:
        frame_points, frame_normals = frame_surface(frame, max_depth)
        points.append(frame_points)
        normals.append(frame_normals)
    points, normals = np.concatenate(points), np.concatenate(normals)
    if len(points) == 0:
        raise StableplaceError(f"no valid depth readings within {max_depth} m in "
                               f"{len(frames)} frames")
    fused, fused_normals = voxel_downsample(points, voxel_size, normals=normals)
    keep = ~seen_through(fused, frames, voxel_size)
    return PointCloud(fused[keep], fused_normals[keep])


def frame_surface(frame: DepthFrame, max_depth: float) -> tuple[np.ndarray, np.ndarray]:
    """World points (M, 3) and unit normals (M, 3) of one frame's kept pixels.

    A pixel is kept when it has a reading up to ``max_depth``, is not next to a
    discontinuity (:func:`depth_edges`, ``EDGE_JUMP``), and its neighbours
    ``NORMAL_STEP`` pixels left, right, up and down are kept too. Its depth is smoothed
    (:func:`smooth_depth`); its normal is the cross product of the two tangents those
    neighbours span, turned to face the camera.
    """
    depth = np.where(np.isfinite(frame.depth), frame.depth, 0.0)
    valid = (depth > 0) & (depth <= max_depth) & ~depth_edges(depth, EDGE_JUMP)
    depth = smooth_depth(np.where(valid, depth, 0.0))
    image = pixel_rays(frame.intrinsics) * depth[:, :, None]
    image[~valid] = np.nan
    s = NORMAL_STEP
    centre = image[s:-s, s:-s]
    du = image[s:-s, 2 * s:] - image[s:-s, :-2 * s]
    dv = image[2 * s:, s:-s] - image[:-2 * s, s:-s]
    normals = np.cross(dv, du)     # v down × u right: towards the camera, up to sign
    length = np.linalg.norm(normals, axis=2)
    kept = np.isfinite(length) & (length > 0) & valid[s:-s, s:-s]
    points, normals = centre[kept], normals[kept] / length[kept][:, None]
    # The camera sits at the origin of its frame: a normal faces it when n · (0 − p) > 0.
    flip = np.einsum("ij,ij->i", normals, points) > 0
    normals[flip] *= -1.0
    pose = frame.camera_to_world
    return pose.apply(points), normals @ pose.rotation.T


def smooth_depth(depth: np.ndarray) -> np.ndarray:
    """(H, W) depth averaged, in inverse depth, over each pixel and the pairs of opposite
    neighbours in its ``SMOOTH_RADIUS`` window that continue its surface.

    Inverse depth is affine in (u, v) on a plane, so the average of a pixel and of pairs
    symmetric about it is exact on any plane, whatever its slope. A pair is used when both
    have a reading and its second difference in inverse depth is under ``SMOOTH_JUMP`` /
    depth (a straight continuation, not a step or a crease). Pixels without a reading (0)
    stay 0.
    """
    r = SMOOTH_RADIUS
    height, width = depth.shape
    inverse = np.zeros_like(depth)
    seen = depth > 0
    inverse[seen] = 1.0 / depth[seen]
    padded = np.pad(inverse, r)
    total, count = inverse.copy(), seen.astype(np.float64)
    tolerance = SMOOTH_JUMP * inverse        # in inverse depth: jump / d relative to 1 / d
    # Half of the window's offsets; each stands for the pair (offset, −offset).
    offsets = [(dv, du) for dv in range(0, r + 1) for du in range(-r, r + 1)
               if (dv, du) > (0, 0)]
    for dv, du in offsets:
        ahead = padded[r + dv:r + dv + height, r + du:r + du + width]
        behind = padded[r - dv:r - dv + height, r - du:r - du + width]
        pair = ahead + behind
        used = seen & (ahead > 0) & (behind > 0) & (np.abs(pair - 2 * inverse) <= tolerance)
        total += np.where(used, pair, 0.0)
        count += 2.0 * used
    out = np.zeros_like(depth)
    out[seen] = count[seen] / total[seen]
    return out


def _smooth_depth_naive(depth: np.ndarray) -> np.ndarray:
    """Slow reference for :func:`smooth_depth`: one pixel and one pair at a time."""
    r = SMOOTH_RADIUS
    height, width = depth.shape

    def inverse_at(v, u):
        inside = 0 <= v < height and 0 <= u < width
        return 1.0 / depth[v, u] if inside and depth[v, u] > 0 else None

    out = np.zeros_like(depth)
    for v in range(height):
        for u in range(width):
            centre = inverse_at(v, u)
            if centre is None:
                continue
            values = [centre]
            for dv in range(-r, r + 1):
                for du in range(-r, r + 1):
                    if (dv, du) <= (0, 0):
                        continue                    # each pair once
                    ahead, behind = inverse_at(v + dv, u + du), inverse_at(v - dv, u - du)
                    if (ahead is not None and behind is not None
                            and abs(ahead + behind - 2 * centre) <= SMOOTH_JUMP * centre):
                        values += [ahead, behind]
            out[v, u] = 1.0 / np.mean(values)
    return out


def seen_through(points: np.ndarray, frames: list[DepthFrame], voxel_size: float
                 ) -> np.ndarray:
    """(N,) bool: world points that some frame's camera sees through.

    A point is seen through by a camera when it projects into that camera's image, in
    front of it, and lies more than ``max(FREE_SPACE_RATIO · d, FREE_SPACE_VOXELS ·
    voxel_size)`` in front of d, the nearest reading within ``FREE_SPACE_WINDOW`` pixels of
    its pixel: that camera looked past the point and saw something farther.
    """
    through = np.zeros(len(points), dtype=bool)
    for frame in frames:
        k = frame.intrinsics
        nearest = np.where(frame.depth > 0, frame.depth, np.inf)
        nearest = minimum_filter(nearest, size=2 * FREE_SPACE_WINDOW + 1, mode="nearest")
        local = frame.camera_to_world.to_local(points)
        z = local[:, 2]
        ahead = z > 1e-9
        safe_z = np.where(ahead, z, 1.0)
        u = np.rint(local[:, 0] / safe_z * k.fx + k.cx)
        v = np.rint(local[:, 1] / safe_z * k.fy + k.cy)
        inside = ahead & (u >= 0) & (u < k.width) & (v >= 0) & (v < k.height)
        measured = np.full(len(points), np.inf)
        measured[inside] = nearest[v[inside].astype(int), u[inside].astype(int)]
        seen = np.isfinite(measured)
        margin = np.maximum(FREE_SPACE_RATIO * measured[seen], FREE_SPACE_VOXELS * voxel_size)
        through[seen] |= z[seen] < measured[seen] - margin
    return through


def _seen_through_naive(points: np.ndarray, frames: list[DepthFrame], voxel_size: float
                        ) -> np.ndarray:
    """Slow reference for :func:`seen_through`: one point and one frame at a time."""
    through = np.zeros(len(points), dtype=bool)
    w = FREE_SPACE_WINDOW
    for index, point in enumerate(points):
        for frame in frames:
            k = frame.intrinsics
            x, y, z = frame.camera_to_world.to_local(point)
            if z <= 1e-9:
                continue
            u, v = int(np.rint(x / z * k.fx + k.cx)), int(np.rint(y / z * k.fy + k.cy))
            if not (0 <= u < k.width and 0 <= v < k.height):
                continue
            # mode="nearest" of the fast version: the window is clipped to the image.
            window = frame.depth[max(v - w, 0):v + w + 1, max(u - w, 0):u + w + 1]
            readings = window[window > 0]
            if len(readings) == 0:
                continue
            nearest = readings.min()
            margin = max(FREE_SPACE_RATIO * nearest, FREE_SPACE_VOXELS * voxel_size)
            through[index] |= z < nearest - margin
    return through
