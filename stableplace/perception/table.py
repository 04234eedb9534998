"""Does a cloud still hold its table? The tests that tell a table from an object's face.

A table surrounds what stands on it and lies under it; an object's own flat face never
reaches past the object's outline all around, and the rest of the object lies behind its
faces (:func:`find_table`). :func:`stableplace.predict` refuses clouds where it finds one,
and :func:`~stableplace.perception.segment.segment` refuses object-only clouds by the same
footprint test.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial import ConvexHull, QhullError, cKDTree

from stableplace.geometry.pointcloud import (MIN_POINTS, PointCloud, as_point_cloud,
                                             estimate_normals)
from stableplace.perception.plane_fit import (DEFAULT_SEED, Plane, fit_plane, oriented,
                                              point_spacing, projected_axis)

#: The support plane must hold at least this share of the scene's points.
MIN_PLANE_SHARE = 0.1
#: DBSCAN's neighbourhood radius, in point spacings of the points above the table.
CLUSTER_EPS_SPACINGS = 4.0
#: DBSCAN's core-point count.
CLUSTER_MIN_SAMPLES = 5
#: A support plane reaches beyond what stands on it: at least this share of its inliers
#: lie outside the footprint (projected convex hull) of the off-plane points.
SURROUND_SHARE = 0.2
#: find_table: the inliers outside the footprint reach this far beyond it (90th percentile),
#: metres: a table, not the rim of a screw's head around its shank.
SURROUND_REACH = 0.005
#: find_table: each of this many sectors around the footprint holds inliers outside it: a
#: table surrounds its objects, an overhanging face sticks out on some sides only.
SURROUND_SECTORS = 8
#: How far outside the footprint (in spacings) an inlier must be to count as outside.
FOOTPRINT_MARGIN_SPACINGS = 3.0
#: With normals, a table's inliers have normals along the plane's: median |n_i · n| above this.
NORMAL_AGREEMENT = 0.8
#: find_table: the off-plane points on the plane's camera side, at least this share.
ONE_SIDE_SHARE = 0.95
#: find_table tries the largest plane, then the largest of the rest, this many times.
FIND_TABLE_ATTEMPTS = 3
#: Inliers whose normals find_table estimates when the cloud has none.
_NORMAL_SAMPLES = 300


def find_table(cloud, rng: np.random.Generator | None = None) -> Plane | None:
    """The support plane a cloud still holds, or None for an object-only cloud.

    A plane counts as a table when

    (i) it holds ``MIN_PLANE_SHARE`` of the points;
    (ii) its inliers' normals (the cloud's, or estimated on a sample of them) lie along its
    own: median |n_i·n| ≥ ``NORMAL_AGREEMENT``;
    (iii) at least ``ONE_SIDE_SHARE`` of the points off it lie on one side, the side its
    inliers' normals face when the cloud has normals;
    (iv) at least ``SURROUND_SHARE`` of its inliers lie outside the footprint (projected
    convex hull) of the points off it, by more than ``FOOTPRINT_MARGIN_SPACINGS`` spacings,
    reaching ``SURROUND_REACH`` beyond it, in all ``SURROUND_SECTORS`` directions.

    A table surrounds what stands on it; an object's own flat face never reaches past the
    object's outline all around, and the rest of an object lies behind its faces. The
    largest plane is tried, then the largest of the points left, ``FIND_TABLE_ATTEMPTS``
    times in all. An object thinner than the margin (a 1 mm washer) cannot be told from
    the table it lies on.

    Returns:
        The table's :class:`Plane` (inliers over the whole cloud), its normal toward the
        objects' side, or None.
    """
    cloud = as_point_cloud(cloud)
    rng = rng if rng is not None else np.random.default_rng(DEFAULT_SEED)
    points = cloud.points
    spacing = point_spacing(points, rng)
    left = np.arange(len(points))
    for _ in range(FIND_TABLE_ATTEMPTS):
        if len(left) < MIN_PLANE_SHARE * len(points):
            return None
        plane = fit_plane(points[left], spacing, rng)
        if plane is None or plane.inliers.sum() < MIN_PLANE_SHARE * len(points):
            return None
        inliers = np.zeros(len(points), dtype=bool)
        inliers[left[plane.inliers]] = True
        plane = replace(plane, inliers=inliers)
        table = _as_table(plane, cloud, rng)
        if table is not None:
            return table
        left = left[~plane.inliers[left]]
    return None


def outside_footprint_share(plane: Plane, points: np.ndarray, off: np.ndarray) -> float:
    """Share of the plane's inliers lying outside the footprint of the points ``off``
    (an index array): the convex hull of their projections onto the plane, grown by
    ``FOOTPRINT_MARGIN_SPACINGS`` spacings. 1 when the footprint has no area."""
    distances, _ = _footprint_distances(plane, points, off)
    if distances is None:
        return 1.0
    if len(distances) == 0:
        return 0.0
    return float(np.mean(distances > FOOTPRINT_MARGIN_SPACINGS * plane.spacing))


def _footprint_distances(plane: Plane, points: np.ndarray, off: np.ndarray
                         ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """How far (M,) each inlier lies outside the footprint of ``off`` (negative: inside),
    and the inliers' directions (M, 2) from the footprint's centre, in the plane;
    (None, None) when the footprint has no area."""
    u = projected_axis(np.eye(3)[int(np.argmin(np.abs(plane.normal)))], plane.normal)
    u /= np.linalg.norm(u)
    basis = np.stack([u, np.cross(plane.normal, u)], axis=1)            # (3, 2)
    try:
        hull = ConvexHull(points[off] @ basis)
    except (QhullError, ValueError):     # fewer than 3 points, or all on a line
        return None, None
    flat = points[plane.inliers] @ basis
    # Qhull's facet equations have unit outward normals: a·x + b·y + c > 0 is outside.
    distances = (flat @ hull.equations[:, :2].T + hull.equations[:, 2]).max(axis=1)
    return distances, flat - hull.points[hull.vertices].mean(axis=0)


def _surrounds(plane: Plane, points: np.ndarray, off: np.ndarray) -> bool:
    """find_table's test (iv): the inliers reach beyond the footprint of ``off`` all around
    it and by more than ``SURROUND_REACH``."""
    distances, directions = _footprint_distances(plane, points, off)
    if distances is None:
        return True
    outside = distances > FOOTPRINT_MARGIN_SPACINGS * plane.spacing
    if len(distances) == 0 or np.mean(outside) < SURROUND_SHARE:
        return False
    if np.percentile(distances[outside], 90) < SURROUND_REACH:
        return False
    angles = np.arctan2(directions[outside, 1], directions[outside, 0])
    sectors = np.bincount(((angles + np.pi) / (2 * np.pi) * SURROUND_SECTORS).astype(int)
                          % SURROUND_SECTORS, minlength=SURROUND_SECTORS)
    return bool(np.all(sectors >= CLUSTER_MIN_SAMPLES))


def _inlier_normals(plane: Plane, cloud: PointCloud, rng: np.random.Generator) -> np.ndarray:
    """Normals (M, 3) of the plane's inliers: the cloud's own, or else estimated (PCA) on a
    random subset of ``_NORMAL_SAMPLES`` of them. A slab cut through walls that happens to
    hold many points then shows the walls' normals, not the slab's."""
    inliers = np.flatnonzero(plane.inliers)
    if cloud.normals is not None:
        return cloud.normals[inliers]
    sample = cloud.points[rng.choice(inliers, min(len(inliers), _NORMAL_SAMPLES), replace=False)]
    return estimate_normals(sample, k=16)


def _as_table(plane: Plane, cloud: PointCloud, rng: np.random.Generator) -> Plane | None:
    """``plane`` oriented toward the objects if it passes find_table's tests, else None."""
    if np.median(np.abs(_inlier_normals(plane, cloud, rng) @ plane.normal)) < NORMAL_AGREEMENT:
        return None
    plane = oriented(plane, cloud)
    heights = plane.heights(cloud.points)
    off = dense_points(cloud.points, np.flatnonzero(np.abs(heights) > plane.margin),
                       plane.spacing)
    if len(off) < MIN_POINTS:
        return None
    if np.mean(heights[off] > 0) < ONE_SIDE_SHARE:
        return None
    if not _surrounds(plane, cloud.points, off):
        return None
    return plane


def dense_points(points: np.ndarray, index: np.ndarray, spacing: float) -> np.ndarray:
    """The entries of ``index`` (into ``points``) with at least ``CLUSTER_MIN_SAMPLES``
    others of ``index`` within ``CLUSTER_EPS_SPACINGS`` spacings: DBSCAN's core points.

    What stands on a table is dense; what a sensor scatters off the plane is not: a
    table's far points are noisier than its near ones (depth noise grows with the square
    of the depth), and some of them fall beyond the margin measured near the objects, all
    over the table, above and below it. Footprints and sides are judged without them.
    """
    if len(index) == 0:
        return index
    near = points[index]
    counts = cKDTree(near).query_ball_point(near, r=CLUSTER_EPS_SPACINGS * spacing,
                                            return_length=True)
    return index[counts > CLUSTER_MIN_SAMPLES]        # the count includes the point itself
