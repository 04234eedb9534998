"""Whether the open hand, sliding in along a grasp's approach, clears the part.

A grasp is taken by moving the TCP straight along its approach axis (TCP z) from the
approach pose, ``distance`` back, to the grasp; a place is left by backing out the same
way. The hand model at the grasp pose alone (:func:`~stableplace.grasping.hand.
points_inside_hand`) says nothing about the way there: on a T-nut the fingers can
straddle the narrow body at the grasp and still have come down through the flange above
it. PyBullet's check of the approach segment samples the arm every 0.1 rad, a few cm of
TCP travel, and steps over a 3 mm flange.

Here the sweep is exact for the hand model: the palm and wrist boxes and each finger's
convex hull, swept along z, are convex; a point lies in the swept shape when some shift
s in [0, distance] puts it inside, a one-variable linear feasibility problem per point
(each face plane bounds s from one side). The part is its cloud's convex pieces (what the
planner checks the arm against), sampled densely on their hulls' faces.

Frames: grasp poses are 4×4 TCP poses in the object frame (TCP z approach, y closing);
points are object-frame metres.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from stableplace.grasping.hand import _finger_transforms, finger_hull, hand_boxes


def _swept_planes_hit(local: np.ndarray, normals: np.ndarray, offsets: np.ndarray,
                      distance: float) -> np.ndarray:
    """(…,) mask of points ``local`` (…, 3) that some shift s in [0, distance] along +z
    puts inside the polytope {x : normals·x <= offsets} (offsets already grown by the
    margin): the hand moved back by s along its approach holds them."""
    along = normals[:, 2]                                   # (F,) d(normal·x)/ds
    room = offsets - local @ normals.T                      # (…, F): normal·(p+sz) <= b
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = room / along
    low = np.where(along < 0, bound, -np.inf).max(axis=-1, initial=0.0)
    high = np.where(along > 0, bound, np.inf).min(axis=-1, initial=distance)
    flat_ok = np.all(np.where(along == 0, room >= 0, True), axis=-1)
    return flat_ok & (low <= high)


def points_in_swept_hand(points_tcp: np.ndarray, opening: float, distance: float,
                         margin: float = 0.0) -> np.ndarray:
    """(…, N) mask of TCP-frame points (…, N, 3) that the open hand (palm, wrist, fingers
    open to ``opening``, every face grown by ``margin``) passes through while it moves
    from ``distance`` metres back along its approach (−z) to the grasp pose: points
    inside the hand at some TCP shift −s·z, s in [0, distance].

    Exact for the hand model; :func:`points_in_swept_hand_sampled` is its naive twin."""
    points_tcp = np.asarray(points_tcp, dtype=float)
    hit = np.zeros(points_tcp.shape[:-1], dtype=bool)
    # Boxes with z-aligned faces: the sweep is the box with its low z end moved back.
    for low, high in hand_boxes():
        low = low - margin - np.array([0.0, 0.0, distance])
        hit |= np.all((points_tcp >= low) & (points_tcp <= high + margin), axis=-1)
    vertices, normals, offsets = finger_hull()
    box_low = vertices.min(axis=0) - margin - np.array([0.0, 0.0, distance])
    box_high = vertices.max(axis=0) + margin
    for rotation, origin in _finger_transforms(opening):
        # Both finger frames keep the TCP's z axis (the right one is turned about z),
        # so the sweep is along +z in each finger's frame too.
        local = (points_tcp - origin) @ rotation
        near = np.all((local >= box_low) & (local <= box_high), axis=-1) & ~hit
        hit[near] = _swept_planes_hit(local[near], normals, offsets + margin, distance)
    return hit


def points_in_swept_hand_sampled(points_tcp: np.ndarray, opening: float, distance: float,
                                 margin: float = 0.0, samples: int = 400) -> np.ndarray:
    """Naive twin of :func:`points_in_swept_hand`: the hand model at ``samples`` evenly
    spaced shifts along the approach (a point counts when any of them holds it)."""
    from stableplace.grasping.hand import points_inside_hand
    points_tcp = np.asarray(points_tcp, dtype=float)
    hit = np.zeros(points_tcp.shape[:-1], dtype=bool)
    for shift in np.linspace(0.0, distance, samples):
        hit |= points_inside_hand(points_tcp + np.array([0.0, 0.0, shift]), opening, margin)
    return hit


def piece_surface_points(pieces, spacing: float = 0.004) -> np.ndarray:
    """(M, 3) points on the faces of the convex hulls of ``pieces`` (a list of (N_i, 3)
    object-frame point sets, or one array), no two neighbours on a face farther apart
    than about ``spacing``: the hull vertices and a barycentric grid on every triangle,
    thinned to one point per ``spacing``-sized cube cell.
    The planner's obstacle is these hulls; the cloud alone can leave gaps in them, on
    the faces no camera saw."""
    pieces = [pieces] if isinstance(pieces, np.ndarray) else list(pieces)
    out = []
    for piece in pieces:
        piece = np.asarray(piece, dtype=float)
        try:
            hull = ConvexHull(piece)
        except (QhullError, ValueError):
            out.append(piece)
            continue
        out.append(piece[hull.vertices])
        for triangle in piece[hull.simplices]:
            edge = max(np.linalg.norm(triangle[1] - triangle[0]),
                       np.linalg.norm(triangle[2] - triangle[1]),
                       np.linalg.norm(triangle[0] - triangle[2]))
            count = int(np.ceil(edge / spacing))
            if count < 2:
                continue
            i, j = np.meshgrid(np.arange(count + 1), np.arange(count + 1), indexing="ij")
            keep = i + j <= count
            a, b = i[keep] / count, j[keep] / count
            out.append(triangle[0] + a[:, None] * (triangle[1] - triangle[0])
                       + b[:, None] * (triangle[2] - triangle[0]))
    if not out:
        return np.zeros((0, 3))
    # One point per spacing-sized cell: many small triangles would each bring a grid.
    points = np.vstack(out)
    _, first = np.unique(np.floor(points / spacing).astype(np.int64), axis=0,
                         return_index=True)
    return points[np.sort(first)]


def approach_clears_part(grasp_poses: np.ndarray, openings, part_points: np.ndarray,
                         distance: float, margin: float, chunk: int = 64) -> np.ndarray:
    """(G,) mask of grasps whose open hand clears ``part_points`` by ``margin`` all the way
    along the approach: from ``distance`` metres back along TCP z to the grasp pose, the
    fingers open to the grasp's opening (``openings``: a number or (G,)). The same
    straight line, shorter, is the retreat after a place, so a grasp that passes keeps
    its retreat clear too (for a retreat no longer than ``distance``).

    ``grasp_poses``: (G, 4, 4) TCP poses in the object frame; ``part_points``: (M, 3)
    object frame, e.g. :func:`piece_surface_points` of the planner's convex pieces."""
    grasp_poses = np.asarray(grasp_poses, dtype=float)
    openings = np.broadcast_to(np.asarray(openings, dtype=float), (len(grasp_poses),))
    part_points = np.asarray(part_points, dtype=float)
    clear = np.ones(len(grasp_poses), dtype=bool)
    if len(part_points) == 0:
        return clear
    for value in np.unique(openings):
        same = np.flatnonzero(openings == value)
        for index in np.array_split(same, max(1, int(np.ceil(len(same) / chunk)))):
            if len(index) == 0:
                continue
            rotations, origins = grasp_poses[index, :3, :3], grasp_poses[index, :3, 3]
            # p_local = Rᵀ (p − o), as row vectors: p R − o R.
            local = np.matmul(part_points[None], rotations) \
                - np.matmul(origins[:, None], rotations)
            clear[index] = ~points_in_swept_hand(local, float(value), distance,
                                                 margin).any(axis=1)
    return clear
