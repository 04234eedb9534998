"""Convex pieces of a point cloud: a collision model of an observed part for planning.

The planner checks the arm against the part it does not know the mesh of. One convex hull
of the cloud is safe but fills every concavity: the inside corner of an L, the gap between
two arms of a clump, where the fingers of many real grasps go. Splitting the cloud until
each piece's hull lies close to the cloud (a top-down approximate convex decomposition)
frees those regions and keeps the hulls that already fit.

A hull fits when every vertex and face centre of it lies within ``tolerance`` of a cloud
point. A piece that does not fit is cut across one of its principal axes where the two
halves' hulls are smallest; points within ``overlap`` of the plane go to both halves, so
that the halves' hulls meet and leave no slit a finger could be thought to pass through.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError, cKDTree


def hull_misfit(points: np.ndarray, tree: cKDTree, cuts=(), band: float = 0.003) -> float:
    """Largest distance from a vertex or face centre of the convex hull of ``points`` to
    the nearest cloud point in ``tree`` (0 for fewer than four points or a flat set).

    Probes within ``band`` of a plane in ``cuts`` ((unit normal, offset) pairs: the cuts
    that made this piece) do not count: a cut face lies inside the part, where a surface
    cloud has no points."""
    try:
        hull = ConvexHull(points)
    except (QhullError, ValueError):
        return 0.0
    probes = np.vstack([points[hull.vertices], points[hull.simplices].mean(axis=1)])
    for normal, offset in cuts:
        probes = probes[np.abs(probes @ normal - offset) > band]
    return float(tree.query(probes)[0].max()) if len(probes) else 0.0


def _hull_volume(points: np.ndarray) -> float:
    try:
        return float(ConvexHull(points).volume)
    except (QhullError, ValueError):
        return 0.0


def best_cut(points: np.ndarray, overlap: float, min_points: int,
             fractions=(0.25, 0.375, 0.5, 0.625, 0.75)):
    """The cut across a principal axis of ``points``, at one of the ``fractions`` of
    their extent along it, whose two halves' hulls have the least total volume (the cut
    that frees most of the space the one hull filled): ((low half, high half), (unit
    normal, offset) of the plane), or None when every cut leaves a half of fewer than
    ``min_points`` points."""
    best, best_volume = None, np.inf
    for axis in np.linalg.svd(points - points.mean(axis=0), full_matrices=False)[2]:
        offset = points @ axis
        low, high = offset.min(), offset.max()
        for fraction in fractions:
            plane = low + fraction * (high - low)
            halves = (points[offset <= plane + overlap], points[offset >= plane - overlap])
            if min(len(h) for h in halves) < min_points:
                continue
            volume = sum(_hull_volume(h) for h in halves)
            if volume < best_volume:
                best, best_volume = (halves, (axis, plane)), volume
    return best


def convex_pieces(points: np.ndarray, tolerance: float = 0.008, max_depth: int = 4,
                  min_points: int = 40, overlap: float = 0.002) -> list[np.ndarray]:
    """Point sets (each (N_i, 3)) whose convex hulls together cover ``points`` and each
    lie within ``tolerance`` of them, or are as close as ``max_depth`` cuts get (at most
    2^max_depth pieces, :func:`best_cut`). Pieces of fewer than ``2 · min_points`` points
    are not cut."""
    points = np.asarray(points, dtype=float)
    tree = cKDTree(points)
    pieces: list[np.ndarray] = []
    todo = [(points, ())]
    while todo:
        piece, cuts = todo.pop()
        if len(cuts) >= max_depth or len(piece) < 2 * min_points \
                or hull_misfit(piece, tree, cuts, overlap + 0.001) <= tolerance:
            pieces.append(piece)
            continue
        cut = best_cut(piece, overlap, min_points)
        if cut is None:
            pieces.append(piece)
            continue
        halves, plane = cut
        todo += [(half, cuts + (plane,)) for half in halves]
    return pieces


def mesh_pieces(mesh, min_fill: float = 0.9, max_depth: int = 4,
                fractions=(0.25, 0.375, 0.5, 0.625, 0.75),
                min_thickness: float = 0.003) -> list[np.ndarray]:
    """Vertices of convex-enough pieces of a watertight mesh (each (N_i, 3)): the mesh
    cut exactly by planes (manifold3d) until each piece fills at least ``min_fill`` of
    its convex hull, or ``max_depth`` cuts. Each cut is the one, across a principal axis
    or a frame axis of the piece at one of the ``fractions`` of its extent, whose two
    halves' hulls have the least total volume. The pieces' hulls are a collision model
    of a concave part that a simulator of convex shapes can use (the one hull fills the
    part's concavities).

    No cut leaves a half thinner than ``min_thickness`` (m) across its plane: a finger
    pressed on a slab of 1 mm (the cuts had made four of a square nut) goes through it in
    Bullet, and the part then hangs on that finger when the hand opens."""
    import manifold3d
    root = manifold3d.Manifold(mesh=manifold3d.Mesh(
        vert_properties=np.asarray(mesh.vertices, dtype=np.float32),
        tri_verts=np.asarray(mesh.faces, dtype=np.uint32)))
    pieces: list[np.ndarray] = []
    todo = [(root, 0)]
    while todo:
        piece, depth = todo.pop()
        vertices = np.asarray(piece.to_mesh().vert_properties, dtype=float)[:, :3]
        hull_volume = _hull_volume(vertices)
        if depth >= max_depth or hull_volume <= 0 or piece.volume() >= min_fill * hull_volume:
            pieces.append(vertices)
            continue
        axes = np.vstack([np.linalg.svd(vertices - vertices.mean(axis=0),
                                        full_matrices=False)[2], np.eye(3)])
        best, best_volume = None, np.inf
        for axis in axes:
            offset = vertices @ axis
            for fraction in fractions:
                plane = offset.min() + fraction * (offset.max() - offset.min())
                if min(plane - offset.min(), offset.max() - plane) < min_thickness:
                    continue
                halves = piece.split_by_plane(tuple(map(float, axis)), float(plane))
                if any(h.is_empty() or h.volume() <= 0 for h in halves):
                    continue
                volume = sum(_hull_volume(np.asarray(h.to_mesh().vert_properties)[:, :3])
                             for h in halves)
                if volume < best_volume:
                    best, best_volume = halves, volume
        if best is None:
            pieces.append(vertices)
            continue
        todo += [(half, depth + 1) for half in best]
    return pieces
