"""A geometric model of the open Panda hand, in the TCP (grasp) frame, for fast pre-filters.

Palm and wrist are boxes that enclose pybullet_data's ``panda_hand`` collision mesh and the
flange behind it. Each finger is the convex hull of its collision mesh
(``meshes/collision/finger.obj``), which is also what PyBullet collides (it turns a link's
mesh into its convex hull). The finger tapers: 26 mm thick and 21 mm wide at its root,
14 mm thick and 11–17 mm wide (rounded corners) at the tip. An enclosing box of the whole
finger (the first model) made every tilted approach to a flat part look 2–10 mm lower than
it is, and rejected fingertip grasps of thin parts that PyBullet accepts. The TCP is
0.105 m in front of the hand frame; the fingers start 0.0584 m in front of it and are
0.0538 m long, so the tips reach 7.2 mm beyond the TCP. These models only prune candidates
cheaply: the real check is PyBullet's, with the whole arm
(:mod:`stableplace.grasping.feasibility`).
"""

from __future__ import annotations

import functools
import itertools
import os

import numpy as np

TCP_OFFSET = 0.105
FINGER_START = 0.0584
FINGER_LENGTH = 0.0538
#: m, half the pads' width across the closing direction (TCP x): the strip a finger touches.
PAD_HALF_WIDTH = 0.007
PALM_LOW, PALM_HIGH = np.array([-0.0316, -0.104, -0.0259]), np.array([0.0316, 0.1004, 0.066])
#: The flange and the last link behind the hand, as one generous box.
WRIST_LOW, WRIST_HIGH = np.array([-0.06, -0.06, -0.12]), np.array([0.06, 0.06, -0.0259])


@functools.lru_cache(maxsize=1)
def finger_hull() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The left finger's convex hull in its own link frame (pad at y = 0, outward +y, tip
    at z = 0.0538): (vertices (V, 3), outward face normals (F, 3), face offsets (F,))."""
    import pybullet_data
    import trimesh
    path = os.path.join(pybullet_data.getDataPath(), "franka_panda", "meshes", "collision",
                        "finger.obj")
    hull = trimesh.load(path, force="mesh").convex_hull
    normals = np.asarray(hull.face_normals)
    offsets = np.einsum("fk,fk->f", normals, hull.vertices[hull.faces[:, 0]])
    return np.asarray(hull.vertices), normals, offsets


def _finger_transforms(opening: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """(rotation, origin) of the left and right finger frames in the TCP frame."""
    half = opening / 2.0
    z0 = FINGER_START - TCP_OFFSET
    # The right finger is the left one turned by 180° about z (panda.urdf).
    return [(np.eye(3), np.array([0.0, half, z0])),
            (np.diag([-1.0, -1.0, 1.0]), np.array([0.0, -half, z0]))]


def hand_boxes() -> list[tuple[np.ndarray, np.ndarray]]:
    """(low, high) corners of the palm and wrist boxes in the TCP frame."""
    shift = np.array([0.0, 0.0, -TCP_OFFSET])
    return [(PALM_LOW + shift, PALM_HIGH + shift), (WRIST_LOW + shift, WRIST_HIGH + shift)]


def hand_corners(opening: float) -> np.ndarray:
    """(C, 3) TCP-frame points whose convex hulls bound the open hand: the corners of
    :func:`hand_boxes` and both fingers' hull vertices. The lowest of them is the hand's
    lowest point in any orientation."""
    corners = [np.where(np.array(mask, dtype=bool), high, low)
               for low, high in hand_boxes()
               for mask in itertools.product((0, 1), repeat=3)]
    return np.vstack([np.array(corners), finger_points(opening)])


def finger_points(opening: float) -> np.ndarray:
    """(2V, 3) TCP-frame vertices of both fingers' convex hulls, the hand open to
    ``opening``."""
    vertices = finger_hull()[0]
    return np.vstack([vertices @ rotation.T + origin
                      for rotation, origin in _finger_transforms(opening)])


def points_in_frames(poses: np.ndarray, points: np.ndarray, axes=(0, 1, 2)) -> np.ndarray:
    """(A, B, N) coordinates along ``axes`` (A of x = 0, y = 1, z = 2) of the (N, 3)
    ``points`` in each of the (B, 4, 4) frames ``poses`` (both given in one frame, e.g. the
    object's): ``out[a, g, n]`` is component ``axes[a]`` of ``poses[g]⁻¹ · points[n]``.

    One matrix product of the points (homogeneous) with the frames' axes side by side:
    an ``einsum`` of the same (B, N, 3) result took most of the grasp sampling's time."""
    rotations, origins = poses[:, :3, :3], poses[:, :3, 3]
    axes = list(axes)
    chosen = rotations[:, :, axes].transpose(2, 0, 1)                 # (A, B, 3)
    offsets = -np.einsum("gj,agj->ag", origins, chosen)               # (A, B)
    rows = np.concatenate([chosen, offsets[..., None]], axis=-1).reshape(-1, 4)
    homogeneous = np.hstack([points, np.ones((len(points), 1))])
    return (rows @ homogeneous.T).reshape(len(axes), len(poses), len(points))


def points_inside_hand(points_tcp: np.ndarray, opening: float, margin: float = 0.0
                       ) -> np.ndarray:
    """(…, N) mask of TCP-frame points inside the open hand (palm, wrist, fingers) grown
    by ``margin``."""
    points_tcp = np.asarray(points_tcp, dtype=float)
    return _inside_hand(points_tcp[..., 0], points_tcp[..., 1], points_tcp[..., 2],
                        opening, margin)


def _inside_hand(x: np.ndarray, y: np.ndarray, z: np.ndarray, opening: float,
                 margin: float) -> np.ndarray:
    """:func:`points_inside_hand` of TCP-frame coordinates given as three arrays of one
    shape (comparisons per coordinate, no (…, 3) temporaries)."""
    inside = np.zeros(x.shape, dtype=bool)
    for low, high in hand_boxes():
        low, high = low - margin, high + margin
        inside |= (x >= low[0]) & (x <= high[0]) & (y >= low[1]) & (y <= high[1]) \
            & (z >= low[2]) & (z <= high[2])
    vertices, normals, offsets = finger_hull()
    low, high = vertices.min(axis=0) - margin, vertices.max(axis=0) + margin
    for rotation, origin in _finger_transforms(opening):
        # Into the finger's frame: its rotation is diag(±1, ±1, 1).
        sign = rotation[0, 0]
        fx, fy, fz = sign * (x - origin[0]), sign * (y - origin[1]), z - origin[2]
        # The hull's 32 planes only for the few points inside its bounding box.
        near = (fx >= low[0]) & (fx <= high[0]) & (fy >= low[1]) & (fy <= high[1]) \
            & (fz >= low[2]) & (fz <= high[2]) & ~inside
        local = np.stack([fx[near], fy[near], fz[near]], axis=-1)
        inside[near] = np.all(local @ normals.T <= offsets + margin, axis=-1)
    return inside


def hand_clear_of_cloud(grasp_poses: np.ndarray, points: np.ndarray, opening,
                        margin: float = 0.001, chunk: int = 1024) -> np.ndarray:
    """(G,) mask of grasps (object-frame TCP poses) whose hand, open to ``opening`` (a
    number or one per grasp), holds no cloud point."""
    clear = np.ones(len(grasp_poses), dtype=bool)
    for value, index in _chunks_by_value(opening, len(grasp_poses), chunk):
        x, y, z = points_in_frames(grasp_poses[index], points)
        clear[index] = ~_inside_hand(x, y, z, value, margin).any(axis=1)
    return clear


def _chunks_by_value(values, count: int, chunk: int):
    """(value, indices) of ``values`` (a number or ``count`` of them), each distinct value's
    indices in runs of at most ``chunk``: the hand model is built once per value, and a
    run's (chunk, N) coordinate arrays stay small."""
    values = np.broadcast_to(np.asarray(values, dtype=float), (count,))
    for value in np.unique(values):
        same = np.flatnonzero(values == value)
        for index in np.array_split(same, max(1, int(np.ceil(len(same) / chunk)))):
            if len(index):
                yield float(value), index


def pregrasp_opening(width, margin: float = 0.02, maximum: float = 0.08):
    """How far the hand opens before closing on a grasp ``width`` wide: a margin for
    pose errors, but no wider, so that fingers of a tilted closing axis stay high."""
    return np.minimum(np.asarray(width, dtype=float) + margin, maximum)


def hand_lowest_height(grasp_poses: np.ndarray, rotation: np.ndarray, position: np.ndarray,
                       opening) -> np.ndarray:
    """(G,) lowest world height of the hand model (:func:`hand_corners`) for grasps on an
    object at (R, t), the hand open to ``opening`` (a number or one per grasp).

    A TCP-frame point p lies at height w · p + o_z, w the world z axis in the TCP frame.
    The fingers only shift with the opening (± half of it along y), so the lowest vertex
    of each is found once for all openings: no corner set per opening."""
    openings = np.broadcast_to(np.asarray(opening, dtype=float), (len(grasp_poses),))
    # w = third row of R · R_grasp; o_z the TCP origin's height.
    up = rotation[2] @ grasp_poses[:, :3, :3]                               # (G, 3)
    origin_z = grasp_poses[:, :3, 3] @ rotation[2] + position[2]
    boxes = hand_corners(0.0)[:16]
    lowest = (up @ boxes.T).min(axis=1)
    vertices = finger_hull()[0]
    for rotation_finger, origin in _finger_transforms(1.0):     # origin y = ± 1/2
        fingertips = (up @ (vertices @ rotation_finger.T).T).min(axis=1)
        lowest = np.minimum(lowest, fingertips + up[:, 1] * origin[1] * openings
                            + up[:, 2] * origin[2])
    return lowest + origin_z


def fingers_clear_when_closed(grasp_poses: np.ndarray, points: np.ndarray, widths,
                              margin: float = 0.0005, behind: float = 0.001,
                              chunk: int = 1024) -> np.ndarray:
    """(G,) mask of grasps (object-frame TCP poses) whose hand, closed to the grasp's
    width (a number or one per grasp), touches the cloud with its pads only: no cloud
    point more than ``behind`` outside the slab between the pads (|y| > width/2 +
    ``behind``, TCP frame) lies within ``margin`` of the hand model.

    Meant for the whole cloud: the sampler's open-hand checks (:func:`hand_clear_of_cloud`
    on a 400-point probe of the cloud) missed the feature a fingertip closes onto on a
    10 mm T-nut lying on its side, gripped across its 6.9 mm stem near a corner: the
    flange's top corner, 1.5 mm wider than the stem, lay 0.7 mm in front of a fingertip,
    and the aim's errors on the table (the TCP went 1.8 mm off the plan) put the tip on it;
    the part was squeezed out (docs/experiments/2026-12-25-small-parts.md)."""
    clear = np.ones(len(grasp_poses), dtype=bool)
    for value, index in _chunks_by_value(widths, len(grasp_poses), chunk):
        x, y, z = points_in_frames(grasp_poses[index], points)
        outside = np.abs(y) > value / 2.0 + behind
        clear[index] = ~(_inside_hand(x, y, z, value, margin) & outside).any(axis=1)
    return clear
