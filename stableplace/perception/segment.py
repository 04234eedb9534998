"""Cut one object out of a scene cloud: the support plane, the table frame, the object.

A scene cloud (table and objects, in the robot's world frame or any other) becomes what the
predictor expects: the object's points alone, in a **table frame** with z up and the table
at z = 0 (docs/concepts.md). The steps:

1. **Support plane.** RANSAC on the points: random triples of points propose planes, all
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
5. **Table frame.** z = the oriented plane normal; origin = the chosen object's centroid
   projected onto the plane (so the object stands near x = y = 0, as in the simulator);
   x = the input frame's x axis projected onto the plane (its y axis when x is within
   about 6° of the normal); y = z × x.

The object loses its points within the margin of the table (its lowest millimetre or so);
its cloud in the table frame still reaches down to about z = margin.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import ConvexHull, QhullError, cKDTree

from stableplace.errors import StableplaceError
from stableplace.geometry.pointcloud import (MIN_POINTS, PointCloud, as_point_cloud,
                                             estimate_normals)
from stableplace.geometry.pose import Pose

#: Seed of the default generator, so that a plain call gives the same result every time.
DEFAULT_SEED = 0
#: Planes proposed per RANSAC run; with a third of the points on the plane, the chance
#: that no proposal is made of three of them is (1 − 1/27)^512 ≈ 4e-9.
RANSAC_HYPOTHESES = 512
#: Points the proposals are scored on: a random subset, so the cost does not grow with N.
RANSAC_SCORED_POINTS = 4000
#: Inlier distance while scoring proposals, in point spacings (the noise is not known yet).
COARSE_THRESHOLD_SPACINGS = 2.0
#: Times the coarse distance may double when the noise fills it (noise ≫ spacing).
_WIDENINGS = 3
#: ...as long as the widened slab stays flat: its thickness (see _thickness) below this.
_MAX_THICKNESS = 0.1
#: Inlier distance of the refined plane, in noise sigmas.
INLIER_SIGMAS = 3.0
#: Points higher than this many noise sigmas above the plane are off it.
MARGIN_SIGMAS = 4.0
#: The support plane must hold at least this share of the scene's points.
MIN_PLANE_SHARE = 0.1
#: DBSCAN's neighbourhood radius, in point spacings of the points above the table.
CLUSTER_EPS_SPACINGS = 4.0
#: DBSCAN's core-point count.
CLUSTER_MIN_SAMPLES = 5
#: Clusters smaller than this share of the largest one are noise.
NOISE_CLUSTER_SHARE = 0.05
#: Without ``near``, a second cluster with at least this share of the largest one's points
#: makes the choice ambiguous.
AMBIGUOUS_RATIO = 0.8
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
#: Points the spacing is measured at (a random subset).
_SPACING_SAMPLES = 2000
#: Rows of the (hypotheses, points) distance matrix computed at once.
_COUNT_BLOCK = 64
#: x is degenerate when the normal is within about 6° of it (|projection| below this).
_DEGENERATE_AXIS = 0.1


class SegmentationError(StableplaceError):
    """A scene that cannot be segmented: no support plane, nothing on it, or no clear object."""


@dataclass(frozen=True, eq=False)
class Plane:
    """A plane fitted to a cloud: ``a·x + b·y + c·z + d = 0``, (a, b, c) unit.

    Attributes:
        equation: (4,) a, b, c, d in the cloud's frame.
        inliers: (N,) bool, the cloud's points within ``threshold`` of the plane.
        noise: σ of the inliers' distances to the plane (robust), metres.
        spacing: median nearest-neighbour distance of the cloud, metres.
        threshold: the inlier distance, metres.
    """

    equation: np.ndarray
    inliers: np.ndarray
    noise: float
    spacing: float
    threshold: float

    @property
    def normal(self) -> np.ndarray:
        return self.equation[:3]

    @property
    def margin(self) -> float:
        """Height above the plane from which a point is off it, metres."""
        return max(MARGIN_SIGMAS * self.noise, 0.5 * self.spacing)

    def heights(self, points) -> np.ndarray:
        """Signed distances (N,) of points (N, 3) to the plane, positive on the normal's side."""
        return np.asarray(points, dtype=np.float64) @ self.normal + self.equation[3]

    def flipped(self) -> Plane:
        return replace(self, equation=-self.equation)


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


# --------------------------------------------------------------------------- public API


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
    plane = _oriented(plane, cloud)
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
    table_from_input = table_frame(plane.equation, points[object_index].mean(axis=0))
    object_cloud = cloud.subset(object_index).transformed(table_from_input.rotation,
                                                          table_from_input.translation)
    clusters = tuple(Cluster(len(m), tuple(float(v) for v in points[above[m]].mean(axis=0)),
                             float(heights[above[m]].max()), k == chosen)
                     for k, m in enumerate(members))
    return Segmentation(object_cloud, table_from_input, plane.equation.copy(), clusters,
                        object_index, plane.noise, plane.margin)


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
    x = _projected_axis(np.eye(3)[0], z)
    if np.linalg.norm(x) < _DEGENERATE_AXIS:
        x = _projected_axis(np.eye(3)[1], z)
    x /= np.linalg.norm(x)
    rotation = np.stack([x, np.cross(z, x), z])    # rows: the table axes in the input frame
    return Pose(rotation, -rotation @ origin)


# --------------------------------------------------------------------------- the plane


def point_spacing(points, rng: np.random.Generator) -> float:
    """Median distance (m) from a point to its nearest other point, over a random subset.

    Coincident points are skipped; a cloud of coincident points has spacing 0.
    """
    points = np.asarray(points, dtype=np.float64)
    sample = points[rng.choice(len(points), min(len(points), _SPACING_SAMPLES), replace=False)]
    distances, _ = cKDTree(points).query(sample, k=2)
    # k=2 queries from points of the cloud: the first neighbour is the point itself.
    positive = distances[:, 1][distances[:, 1] > 0]
    return float(np.median(positive)) if len(positive) else 0.0


def fit_plane(points, spacing: float, rng: np.random.Generator) -> Plane | None:
    """The plane holding the most points (RANSAC, then least squares); None if degenerate.

    Args:
        points: (N, 3) cloud.
        spacing: its :func:`point_spacing`, metres; sets the coarse inlier distance.
        rng: the random triples and the scored subset.

    Returns:
        The refined :class:`Plane`, its normal's sign arbitrary; None when every proposal
        was degenerate (collinear triples) or no point was within reach.
    """
    points = np.asarray(points, dtype=np.float64)
    if len(points) < 3 or spacing <= 0:
        return None
    coarse = COARSE_THRESHOLD_SPACINGS * spacing
    scored = points[rng.choice(len(points), min(len(points), RANSAC_SCORED_POINTS),
                               replace=False)]
    triples = rng.integers(0, len(scored), (RANSAC_HYPOTHESES, 3))
    normals, offsets = plane_hypotheses(scored, triples)
    valid = np.isfinite(offsets)
    if not valid.any():
        return None
    counts = count_inliers(scored, normals[valid], offsets[valid], coarse)
    best = int(np.argmax(counts))
    equation = np.append(normals[valid][best], offsets[valid][best])
    inliers = np.abs(points @ equation[:3] + equation[3]) < coarse
    if inliers.sum() < 3:
        return None
    equation = _least_squares_plane(points[inliers])
    noise = _robust_sigma(points[inliers] @ equation[:3] + equation[3])
    for _ in range(_WIDENINGS):
        # Noise of the order of the coarse distance is cut short by it and so measured
        # too small: widen the distance until it holds INLIER_SIGMAS σ.
        if INLIER_SIGMAS * noise < 0.8 * coarse:
            break
        wider = np.abs(points @ equation[:3] + equation[3]) < 2.0 * coarse
        if _thickness(points[wider]) > _MAX_THICKNESS:
            break             # a blob, not a noisy plane: keep the narrower slab
        coarse, inliers = 2.0 * coarse, wider
        equation = _least_squares_plane(points[inliers])
        noise = _robust_sigma(points[inliers] @ equation[:3] + equation[3])
    threshold = float(np.clip(INLIER_SIGMAS * noise, 0.25 * spacing, coarse))
    inliers = np.abs(points @ equation[:3] + equation[3]) < threshold
    if inliers.sum() < 3:
        return None
    equation = _least_squares_plane(points[inliers])
    residuals = points @ equation[:3] + equation[3]
    inliers = np.abs(residuals) < threshold
    return Plane(equation, inliers, _robust_sigma(residuals[inliers]), spacing, threshold)


def plane_hypotheses(points: np.ndarray, triples: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Planes through triples of points: unit normals (H, 3) and offsets d (H,).

    A point p is on plane h when ``normals[h] · p + offsets[h] = 0``. Collinear or repeated
    triples give NaN normals and offsets.
    """
    a, b, c = (points[triples[:, k]] for k in range(3))
    normals = np.cross(b - a, c - a)
    lengths = np.linalg.norm(normals, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        # A triangle of area ~0 has no plane; 1e-12 m² is far below any real triple's area.
        normals = np.where(lengths[:, None] > 1e-12, normals / lengths[:, None], np.nan)
    return normals, -np.einsum("ij,ij->i", normals, a)


def count_inliers(points: np.ndarray, normals: np.ndarray, offsets: np.ndarray,
                  threshold: float) -> np.ndarray:
    """For each plane (H,), the number of points (N, 3) closer to it than ``threshold``.

    Blocks of planes at a time bound the (block, N) distance matrix.
    """
    counts = np.empty(len(normals), dtype=np.int64)
    for start in range(0, len(normals), _COUNT_BLOCK):
        block = slice(start, start + _COUNT_BLOCK)
        distances = np.abs(points @ normals[block].T + offsets[block])   # (N, block)
        counts[block] = np.count_nonzero(distances < threshold, axis=0)
    return counts


def _count_inliers_naive(points, normals, offsets, threshold: float) -> np.ndarray:
    """Slow reference for :func:`count_inliers`: one plane and one point at a time."""
    counts = []
    for normal, offset in zip(normals, offsets):
        inside = 0
        for point in points:
            distance = abs(sum(float(n) * float(p) for n, p in zip(normal, point)) + offset)
            inside += distance < threshold
        counts.append(inside)
    return np.array(counts, dtype=np.int64)


def _least_squares_plane(points: np.ndarray) -> np.ndarray:
    """(4,) plane minimising the squared distances of points (M, 3): through their mean,
    normal along the least-variance direction."""
    centre = points.mean(axis=0)
    centred = points - centre
    _, eigenvectors = np.linalg.eigh(centred.T @ centred)
    normal = eigenvectors[:, 0]
    return np.append(normal, -normal @ centre)


def _thickness(points: np.ndarray) -> float:
    """Spread of points (M, 3) across their best plane relative to their spread along it
    (least over middle singular value): 0 for a plane, about 1 for a ball."""
    centred = points - points.mean(axis=0)
    eigenvalues = np.linalg.eigvalsh(centred.T @ centred)
    return float(np.sqrt(max(eigenvalues[0], 0.0) / max(eigenvalues[1], 1e-300)))


def _robust_sigma(residuals: np.ndarray) -> float:
    """σ of Gaussian residuals from their median absolute value (insensitive to outliers)."""
    return float(1.4826 * np.median(np.abs(residuals))) if len(residuals) else 0.0


def _oriented(plane: Plane, cloud: PointCloud) -> Plane:
    """The plane with its normal toward the cameras (see the module's docstring)."""
    if cloud.normals is not None:
        facing = float(np.sum(cloud.normals[plane.inliers] @ plane.normal))
        return plane if facing >= 0 else plane.flipped()
    heights = plane.heights(cloud.points)
    above = np.count_nonzero(heights > plane.margin)
    below = np.count_nonzero(heights < -plane.margin)
    return plane if above >= below else plane.flipped()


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
    u = _projected_axis(np.eye(3)[int(np.argmin(np.abs(plane.normal)))], plane.normal)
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
    plane = _oriented(plane, cloud)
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


def _projected_axis(axis: np.ndarray, normal: np.ndarray) -> np.ndarray:
    return axis - (axis @ normal) * normal


# --------------------------------------------------------------------------- the objects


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
