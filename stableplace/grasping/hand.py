"""A box model of the open Panda hand, in the TCP (grasp) frame, for fast pre-filters.

The boxes enclose the collision meshes of pybullet_data's ``panda_hand`` and fingers (the
TCP is 0.105 m in front of the hand frame; the fingers start 0.0584 m in front of it and
are 0.0538 m long, 0.0264 m thick and 0.021 m wide, 0.0176 m at the pads, the width used
here because the pads are what comes near the table). They only prune candidates cheaply: the
real check is PyBullet's, with the whole arm (:mod:`stableplace.grasping.feasibility`).
"""

from __future__ import annotations

import itertools

import numpy as np

TCP_OFFSET = 0.105
FINGER_START, FINGER_LENGTH = 0.0584, 0.0538
FINGER_HALF_WIDTH, FINGER_THICKNESS = 0.0088, 0.0264
PALM_LOW, PALM_HIGH = np.array([-0.0316, -0.104, -0.0259]), np.array([0.0316, 0.1004, 0.066])
#: The flange and the last link behind the hand, as one generous box.
WRIST_LOW, WRIST_HIGH = np.array([-0.06, -0.06, -0.12]), np.array([0.06, 0.06, -0.0259])


def hand_boxes(opening: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """(low, high) corners of the palm, wrist and both fingers in the TCP frame."""
    shift = np.array([0.0, 0.0, -TCP_OFFSET])
    z0 = FINGER_START - TCP_OFFSET
    half = opening / 2.0
    fingers = [(np.array([-FINGER_HALF_WIDTH, half, z0]),
                np.array([FINGER_HALF_WIDTH, half + FINGER_THICKNESS, z0 + FINGER_LENGTH])),
               (np.array([-FINGER_HALF_WIDTH, -half - FINGER_THICKNESS, z0]),
                np.array([FINGER_HALF_WIDTH, -half, z0 + FINGER_LENGTH]))]
    return [(PALM_LOW + shift, PALM_HIGH + shift), (WRIST_LOW + shift, WRIST_HIGH + shift),
            *fingers]


def hand_corners(opening: float) -> np.ndarray:
    """(32, 3) corners of :func:`hand_boxes`, TCP frame."""
    corners = [np.where(np.array(mask, dtype=bool), high, low)
               for low, high in hand_boxes(opening)
               for mask in itertools.product((0, 1), repeat=3)]
    return np.array(corners)


def points_inside_hand(points_tcp: np.ndarray, opening: float, margin: float = 0.0
                       ) -> np.ndarray:
    """(…, N) mask of TCP-frame points inside a box of the open hand grown by ``margin``."""
    inside = np.zeros(points_tcp.shape[:-1], dtype=bool)
    for low, high in hand_boxes(opening):
        inside |= np.all((points_tcp >= low - margin) & (points_tcp <= high + margin), axis=-1)
    return inside


def hand_clear_of_cloud(grasp_poses: np.ndarray, points: np.ndarray, opening,
                        margin: float = 0.001, chunk: int = 1024) -> np.ndarray:
    """(G,) mask of grasps (object-frame TCP poses) whose hand, open to ``opening`` (a
    number or one per grasp), holds no cloud point."""
    openings = np.broadcast_to(np.asarray(opening, dtype=float), (len(grasp_poses),))
    clear = np.ones(len(grasp_poses), dtype=bool)
    for value in np.unique(openings):
        for index in np.array_split(np.flatnonzero(openings == value),
                                    max(1, int(np.ceil(np.sum(openings == value) / chunk)))):
            if len(index) == 0:
                continue
            rotations, origins = grasp_poses[index, :3, :3], grasp_poses[index, :3, 3]
            local = np.einsum("gji,gnj->gni", rotations, points[None] - origins[:, None])
            clear[index] = ~points_inside_hand(local, float(value), margin).any(axis=1)
    return clear


def pregrasp_opening(width, margin: float = 0.02, maximum: float = 0.08):
    """How far the hand opens before closing on a grasp ``width`` wide: a margin for
    pose errors, but no wider, so that fingers of a tilted closing axis stay high."""
    return np.minimum(np.asarray(width, dtype=float) + margin, maximum)


def hand_lowest_height(grasp_poses: np.ndarray, rotation: np.ndarray, position: np.ndarray,
                       opening) -> np.ndarray:
    """(G,) lowest world height of the hand boxes for grasps on an object at (R, t), the
    hand open to ``opening`` (a number or one per grasp)."""
    openings = np.broadcast_to(np.asarray(opening, dtype=float), (len(grasp_poses),))
    corners = np.stack([hand_corners(float(o)) for o in np.unique(openings)])
    which = np.searchsorted(np.unique(openings), openings)
    world_rotations = rotation[None] @ grasp_poses[:, :3, :3]
    world_origins = grasp_poses[:, :3, 3] @ rotation.T + position
    heights = np.einsum("gj,gcj->gc", world_rotations[:, 2, :], corners[which]) \
        + world_origins[:, 2:3]
    return heights.min(axis=1)
