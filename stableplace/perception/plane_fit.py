"""The support plane of a cloud: RANSAC, its least-squares refinement and the noise on it.

Random triples of points propose planes, all scored at once on a random subset of the
cloud (inliers within ``COARSE_THRESHOLD_SPACINGS`` point spacings; the spacing is the
median distance from a point to its nearest neighbour), and the best one is refined by
least squares on its inliers. The sensor noise σ is then measured as the robust spread
(1.4826 × median absolute residual) of the inliers, and the plane is refitted on the
points within ``INLIER_SIGMAS`` σ of it (at least a quarter, at most two spacings; the
coarse distance doubles, up to ``_WIDENINGS`` times, while 3 σ fills it). Used by
:mod:`.table` (is there a table?) and :mod:`.segment` (cut the object from it).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from stableplace.geometry.pointcloud import PointCloud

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
#: Points the spacing is measured at (a random subset).
_SPACING_SAMPLES = 2000
#: Rows of the (hypotheses, points) distance matrix computed at once.
_COUNT_BLOCK = 64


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


def oriented(plane: Plane, cloud: PointCloud) -> Plane:
    """The plane with its normal toward the cameras (see the module's docstring)."""
    if cloud.normals is not None:
        facing = float(np.sum(cloud.normals[plane.inliers] @ plane.normal))
        return plane if facing >= 0 else plane.flipped()
    heights = plane.heights(cloud.points)
    above = np.count_nonzero(heights > plane.margin)
    below = np.count_nonzero(heights < -plane.margin)
    return plane if above >= below else plane.flipped()


def projected_axis(axis: np.ndarray, normal: np.ndarray) -> np.ndarray:
    return axis - (axis @ normal) * normal
