"""Cut one object out of a scene cloud: the support plane, the table frame, the object.

A scene cloud (table and objects, in the robot's world frame or any other) becomes what the
predictor expects: the object's points alone, in a **table frame** with z up and the table
at z = 0 (docs/concepts.md). The steps:

1. **Support plane** (:mod:`.plane_fit`). RANSAC on the points: random triples of points propose planes, all
   scored at once on a random subset of the cloud (inliers within 2 point spacings; the
   spacing is the median distance from a point to its nearest neighbour), and the best
   one is refined by least squares on its inliers. The sensor noise σ is then measured as
   the robust spread (1.4826 × median absolute residual) of the inliers, and the plane is
   refitted on the points within ``INLIER_SIGMAS`` σ of it (at least a quarter, at most
   two spacings; the coarse distance doubles, up to three times, while 3 σ fills it).
2. **Orientation.** The plane's normal is turned toward the cameras: the side the inliers'
   normals face when the cloud has normals (a fused cloud's normals face the cameras),
   else the side where most of the off-plane points (the objects) lie.
3. **Crop and cluster.** Points more than the margin ``MARGIN_SIGMAS`` σ (at least half a
   spacing) above the plane are the objects; DBSCAN (eps ``CLUSTER_EPS_SPACINGS`` times
   their own point spacing) splits them into clusters; clusters under ``MIN_POINTS`` points
   or ``NOISE_CLUSTER_SHARE`` of the largest are noise.
4. **Choice.** The cluster with a point nearest to ``near``, or else the largest; when
   the second largest has at least ``AMBIGUOUS_RATIO`` of its points, the choice is refused.
   The chosen cluster's stray points are dropped
   (:func:`~stableplace.geometry.pointcloud.statistical_inliers`: mean distance to 8
   neighbours beyond the cloud's mean plus 3 standard deviations).
5. **Table frame.** z = the oriented plane normal; origin = the chosen object's centroid
   projected onto the plane (so the object stands near x = y = 0, as in the simulator);
   x = the input frame's x axis projected onto the plane (its y axis when x is within
   about 6° of the normal); y = z × x.

The object loses its points within the margin of the table (its lowest millimetre or so);
its cloud in the table frame still reaches down to about z = margin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stableplace.errors import StableplaceError
from stableplace.geometry.pointcloud import (MIN_POINTS, PointCloud, as_point_cloud,
                                             statistical_inliers)
from stableplace.geometry.pose import Pose
from stableplace.perception.plane_fit import (DEFAULT_SEED, fit_plane, oriented,
                                              point_spacing, projected_axis)
from stableplace.perception.table import (CLUSTER_EPS_SPACINGS, CLUSTER_MIN_SAMPLES,
                                          MIN_PLANE_SHARE, SURROUND_SHARE, dense_points,
                                          outside_footprint_share)

#: Clusters smaller than this share of the largest one are noise.
NOISE_CLUSTER_SHARE = 0.05
#: Without ``near``, a second cluster with at least this share of the largest one's points
#: makes the choice ambiguous.
AMBIGUOUS_RATIO = 0.8
#: x is degenerate when the normal is within about 6° of it (|projection| below this).
_DEGENERATE_AXIS = 0.1


class SegmentationError(StableplaceError):
    """A scene that cannot be segmented: no support plane, nothing on it, or no clear object."""


@dataclass(frozen=True)
class Cluster:
    """One group of points standing on the table.

    Attributes:
        size: number of points.
        centroid: (3,) mean of the points, input frame.
        height: the highest point's height above the table, metres.
        chosen: whether this is the object :func:`segment` cut out.
    """

    size: int
    centroid: tuple[float, float, float]
    height: float
    chosen: bool

    def to_dict(self) -> dict:
        return {"size": self.size, "centroid": [round(v, 6) for v in self.centroid],
                "height": round(self.height, 6), "chosen": self.chosen}


@dataclass(frozen=True, eq=False)
class Segmentation:
    """What :func:`segment` found.

    Attributes:
        object_cloud: the chosen object's points (and normals) in the table frame: z up,
            the table at z = 0, the object's centroid above x = y = 0.
        table_from_input: maps input-frame points to table-frame points
            (``table_from_input.matrix`` is the 4×4).
        plane: (4,) a, b, c, d of the table in the input frame, (a, b, c) the unit normal
            toward the cameras' side: a point's height above the table is ``(a, b, c)·p + d``.
        clusters: every cluster found above the table, largest first.
        object_index: (M,) indices of the object's points in the input cloud.
        noise: the sensor noise σ measured on the table, metres.
        margin: points lower than this above the table were cropped, metres.
    """

    object_cloud: PointCloud
    table_from_input: Pose
    plane: np.ndarray
    clusters: tuple[Cluster, ...]
    object_index: np.ndarray
    noise: float
    margin: float

    def to_dict(self) -> dict:
        """JSON-able: ``table_from_input`` as a row-major 4×4, the plane, the clusters."""
        return {"table_from_input": np.round(self.table_from_input.matrix, 9).tolist(),
                "plane": np.round(self.plane, 9).tolist(),
                "noise_m": round(self.noise, 7), "margin_m": round(self.margin, 7),
                "object_points": len(self.object_cloud),
                "clusters": [c.to_dict() for c in self.clusters]}


def segment(cloud, near=None, rng: np.random.Generator | None = None) -> Segmentation:
    """Find the support plane of a scene cloud and cut out the object standing on it.

    Args:
        cloud: the scene, (N, 3) points in any frame (a robot's world frame), as anything
            :func:`~stableplace.geometry.pointcloud.as_point_cloud` takes: a
            :class:`PointCloud`, an (N, 3) or (N, 6) array, an Open3D cloud.
        near: (3,) a point in the input frame; the object is the cluster with a point
            nearest to it. Without it, the largest cluster.
        rng: the RANSAC's random choices; default a generator seeded with ``DEFAULT_SEED``,
            so the result is reproducible.

    Returns:
        A :class:`Segmentation`; the steps and the table frame are described in the
        module's docstring.

    Raises:
        SegmentationError: no support plane (none holds ``MIN_PLANE_SHARE`` of the points,
            or the largest one does not extend beyond what stands on it: an object-only
            cloud); nothing above the plane; two clusters of similar size and no ``near``.
    """
    cloud = as_point_cloud(cloud, "scene cloud")
    near = _check_near(near)
    rng = rng if rng is not None else np.random.default_rng(DEFAULT_SEED)
    points = cloud.points
    spacing = point_spacing(points, rng)
    plane = fit_plane(points, spacing, rng)
    held = 0 if plane is None else int(plane.inliers.sum())
    if plane is None or held < MIN_PLANE_SHARE * len(points):
        raise SegmentationError(
            f"no support plane found: the largest plane holds {held} of {len(points)} points "
            f"(need {MIN_PLANE_SHARE:.0%}); is this a scene with a table?")
    plane = oriented(plane, cloud)
    heights = plane.heights(points)
    above = np.flatnonzero(heights > plane.margin)
    below = np.flatnonzero(heights < -plane.margin)
    # With nothing above and much below, the plane may be an object's top face (its
    # normals face up, the object lies under it): test the footprint of what lies below.
    standing = above if len(above) >= MIN_POINTS or len(below) < MIN_POINTS else below
    standing = dense_points(points, standing, plane.spacing)
    if outside_footprint_share(plane, points, standing) < SURROUND_SHARE:
        raise SegmentationError(
            f"no support plane found: the largest plane ({held} points) does not extend "
            "beyond the points off it, so it is an object's face, not a table; an "
            "object-only cloud needs no segmentation")
    if len(above) < MIN_POINTS:
        raise SegmentationError(
            f"nothing stands on the support plane: {len(above)} points lie more than "
            f"{plane.margin * 1000:.1f} mm above it (need {MIN_POINTS})")
    members = _clusters(points[above], rng)
    if not members:
        raise SegmentationError(
            f"nothing stands on the support plane: the {len(above)} points above it form "
            f"no cluster of {MIN_POINTS} points or more")
    chosen = _choose(members, points[above], near)
    object_index = above[members[chosen]]
    # The object's stray points (a few mm off its surface) would make hull faces it
    # cannot rest on: on a fused T-nut scene, 27 of its 34 points over 1 mm off go, and 7
    # of its 1831 good ones.
    object_index = object_index[statistical_inliers(points[object_index])]
    table_from_input = table_frame(plane.equation, points[object_index].mean(axis=0))
    object_cloud = cloud.subset(object_index).transformed(table_from_input.rotation,
                                                          table_from_input.translation)
    clusters = tuple(Cluster(len(m), tuple(float(v) for v in points[above[m]].mean(axis=0)),
                             float(heights[above[m]].max()), k == chosen)
                     for k, m in enumerate(members))
    return Segmentation(object_cloud, table_from_input, plane.equation.copy(), clusters,
                        object_index, plane.noise, plane.margin)


def table_frame(plane, centre) -> Pose:
    """The table frame of a plane, as ``table_from_input`` (input-frame points → table frame).

    z is the plane's unit normal (a, b, c); the origin is ``centre`` (3,) projected onto the
    plane; x is the input frame's x axis projected onto the plane, or its y axis when x is
    within about 6° of the normal; y = z × x.
    """
    plane = np.asarray(plane, dtype=np.float64)
    z = plane[:3] / np.linalg.norm(plane[:3])
    centre = np.asarray(centre, dtype=np.float64)
    origin = centre - (centre @ z + plane[3] / np.linalg.norm(plane[:3])) * z
    x = projected_axis(np.eye(3)[0], z)
    if np.linalg.norm(x) < _DEGENERATE_AXIS:
        x = projected_axis(np.eye(3)[1], z)
    x /= np.linalg.norm(x)
    rotation = np.stack([x, np.cross(z, x), z])    # rows: the table axes in the input frame
    return Pose(rotation, -rotation @ origin)


def _clusters(points: np.ndarray, rng: np.random.Generator) -> list[np.ndarray]:
    """Index arrays into ``points`` of its clusters (largest first), noise dropped."""
    from sklearn.cluster import DBSCAN   # scikit-learn is slow to import; only here
    eps = CLUSTER_EPS_SPACINGS * point_spacing(points, rng)
    if eps <= 0:
        return []
    labels = DBSCAN(eps=eps, min_samples=CLUSTER_MIN_SAMPLES).fit(points).labels_
    members = [np.flatnonzero(labels == label) for label in np.unique(labels[labels >= 0])]
    members.sort(key=len, reverse=True)
    if not members:
        return []
    smallest = max(MIN_POINTS, NOISE_CLUSTER_SHARE * len(members[0]))
    return [m for m in members if len(m) >= smallest]


def _choose(members: list[np.ndarray], points: np.ndarray, near: np.ndarray | None) -> int:
    """Index in ``members`` of the object: nearest to ``near``, else the clear largest."""
    if near is not None:
        gaps = [float(np.min(np.linalg.norm(points[m] - near, axis=1))) for m in members]
        return int(np.argmin(gaps))
    if len(members) > 1 and len(members[1]) >= AMBIGUOUS_RATIO * len(members[0]):
        centres = " and ".join(_format_point(points[m].mean(axis=0)) for m in members[:2])
        raise SegmentationError(
            f"{len(members)} objects stand on the table and the two largest are of similar "
            f"size ({len(members[0])} and {len(members[1])} points, at {centres} in the "
            "input frame); choose one with --near X,Y,Z (near= in Python)")
    return 0


def _check_near(near) -> np.ndarray | None:
    if near is None:
        return None
    try:
        near = np.asarray(near, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise SegmentationError(f"near must be a point X,Y,Z (three numbers, metres), "
                                f"got {near!r}") from None
    if near.shape != (3,) or not np.isfinite(near).all():
        raise SegmentationError(f"near must be a point X,Y,Z (three finite numbers, metres), "
                                f"got {near.tolist()}")
    return near


def _format_point(point: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in point) + ")"
