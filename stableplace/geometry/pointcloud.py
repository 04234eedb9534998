"""A validated point cloud in metres, plus the few hand-written operations later stages need.

Every cloud that enters the pipeline passes :func:`validate_points`, so that a cloud in the
wrong unit, a flat single-view scan or a file full of NaNs is reported to the user in one
line instead of failing somewhere deep inside a fit. The fast operations
(:func:`voxel_downsample`, :func:`estimate_normals`) each have a slow, obviously correct
twin that the tests compare them against.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from stableplace.errors import StableplaceError

#: Fewer points than this cannot support a meaningful shape estimate.
MIN_POINTS = 32
#: A part whose largest extent exceeds this is almost surely in millimetres.
MAX_EXTENT_M = 2.0
#: Below this the cloud is degenerate (or in kilometres).
MIN_EXTENT_M = 1e-3
#: No coordinate of a part on a table is this far (m) from the origin; larger ones are a
#: wrong unit or garbage, and squaring them (the spread check) would overflow.
MAX_COORDINATE_M = 1e6
#: Singular-value ratio below which a direction counts as collapsed (line or plane).
DEGENERATE_RATIO = 1e-3
#: Normals shorter than this cannot be normalised meaningfully.
_MIN_NORMAL_LENGTH = 1e-12
#: Points per block in :func:`estimate_normals`; bounds the (block, k, 3) neighbour array.
_NORMALS_BLOCK = 65536


class PointCloudError(StableplaceError):
    """A point cloud that cannot be used: unreadable, empty, degenerate or in the wrong unit."""


@dataclass(frozen=True, eq=False)
class PointCloud:
    """An (N, 3) cloud in metres, world frame unless said otherwise; immutable.

    Attributes:
        points: (N, 3) float64 coordinates, read-only.
        normals: (N, 3) float64 unit normals, read-only, or None.
        min_points: the smallest size accepted by validation; kept so that
            :meth:`subset` and :meth:`transformed` apply the same rule.
    """

    points: np.ndarray
    normals: np.ndarray | None = None
    min_points: int = field(default=MIN_POINTS, repr=False)

    def __post_init__(self) -> None:
        points, normals = validate_points(self.points, self.normals, min_points=self.min_points)
        # Frozen dataclass: the validated copies replace the caller's arrays, so a later
        # change to the caller's array cannot invalidate this cloud.
        object.__setattr__(self, "points", _read_only(points))
        object.__setattr__(self, "normals", None if normals is None else _read_only(normals))

    def __len__(self) -> int:
        return len(self.points)

    def __repr__(self) -> str:
        # The default repr would print the arrays, which is useless for 100k points.
        with_normals = "with normals" if self.normals is not None else "no normals"
        return f"PointCloud({len(self)} points, {with_normals})"

    @property
    def centroid(self) -> np.ndarray:
        """Mean of the points, shape (3,)."""
        return self.points.mean(axis=0)

    def transformed(self, rotation: np.ndarray, translation: np.ndarray) -> PointCloud:
        """The cloud mapped by ``p -> rotation @ p + translation``; normals are rotated only."""
        rotation = _check_rotation(rotation)
        translation = np.asarray(translation, dtype=np.float64)
        if translation.shape != (3,):
            raise ValueError(f"translation must have shape (3,), got {translation.shape}")
        points = self.points @ rotation.T + translation
        normals = None if self.normals is None else self.normals @ rotation.T
        return PointCloud(points, normals, min_points=self.min_points)

    def subset(self, index) -> PointCloud:
        """The points (and normals) selected by an index array, boolean mask or slice."""
        normals = None if self.normals is None else self.normals[index]
        return PointCloud(self.points[index], normals, min_points=self.min_points)


def as_point_cloud(cloud, label: str = "point cloud") -> PointCloud:
    """Any cloud-like value as a validated :class:`PointCloud`: the one place that coerces.

    Accepted: a :class:`PointCloud` (returned as is); an (N, 3) array-like of points, or
    (N, 6) with unit normals in columns 4-6 (as NPY files hold them); an object with a
    ``points`` attribute and optionally ``normals`` of the same shape (an Open3D
    ``PointCloud``, whose empty ``normals`` mean none).

    Raises:
        PointCloudError: one line starting with ``label`` for anything else, or for what
            :func:`validate_points` rejects.
    """
    if isinstance(cloud, PointCloud):
        return cloud
    if hasattr(cloud, "points"):
        points = _as_float_array(cloud.points, label, "points")
        normals = getattr(cloud, "normals", None)
        if normals is not None:
            normals = _as_float_array(normals, label, "normals")
            # Open3D keeps an empty normals array on a cloud without normals.
            normals = normals if normals.size else None
        return PointCloud(*validate_points(points, normals, label))
    table = _as_float_array(cloud, label, "points")
    if table.ndim == 2 and table.shape[1] == 6:
        return PointCloud(*validate_points(table[:, :3], table[:, 3:], label))
    return PointCloud(*validate_points(table, None, label))


def validate_points(
    points,
    normals=None,
    label: str = "point cloud",
    min_points: int = MIN_POINTS,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Check a cloud and return float64 copies of points and unit normals.

    Raises:
        PointCloudError: one line starting with ``label`` for a non-(N, 3) array, an empty
            cloud, NaN/inf, a coordinate beyond ``MAX_COORDINATE_M``, too few points, a
            cloud on a line or a plane, an absurd extent, or normals of the wrong shape,
            non-finite or of zero length.
    """
    points = _as_float_array(points, label, "points")
    _check_shape(points, label)
    _check_finite(points, label)
    _check_magnitude(points, label)
    if len(points) < min_points:
        raise PointCloudError(f"{label}: only {len(points)} points, need at least {min_points}")
    _check_spread(points, label)
    if normals is None:
        return points, None
    return points, _validated_normals(normals, points.shape, label)


def _as_float_array(values, label: str, what: str) -> np.ndarray:
    try:
        array = np.asarray(values)
    except ValueError:  # ragged nested lists
        raise PointCloudError(f"{label}: {what} are not a regular (N, 3) array") from None
    # Object arrays come from ragged lists, strings from bad parsing; neither is a cloud.
    if array.dtype.kind not in "iuf":
        raise PointCloudError(f"{label}: {what} are not a numeric array (dtype {array.dtype})")
    return np.array(array, dtype=np.float64, copy=True)


def _check_shape(points: np.ndarray, label: str) -> None:
    if points.size == 0:
        raise PointCloudError(f"{label}: is empty (no points)")
    if points.ndim != 2 or points.shape[1] != 3:
        raise PointCloudError(
            f"{label}: expected an (N, 3) array of points, got shape {points.shape}"
        )


def _check_finite(points: np.ndarray, label: str) -> None:
    bad_rows = int(np.count_nonzero(~np.isfinite(points).all(axis=1)))
    if bad_rows:
        raise PointCloudError(
            f"{label}: {bad_rows} of {len(points)} points have NaN or infinite coordinates"
        )


def _check_magnitude(points: np.ndarray, label: str) -> None:
    largest = float(np.abs(points).max())
    if largest > MAX_COORDINATE_M:
        raise PointCloudError(
            f"{label}: a coordinate is {largest:.3g} m from the origin, more than "
            f"{MAX_COORDINATE_M:g} m; the cloud is in a wrong unit or corrupt"
        )


def _check_spread(points: np.ndarray, label: str) -> None:
    """Reject clouds collapsed onto a point, line or plane, and clouds in the wrong unit."""
    centred = points - points.mean(axis=0)
    # Eigen-decomposition of the 3x3 scatter matrix gives the squared singular values of the
    # centred points in O(N) without an (N, 3) SVD; round-off can make tiny ones negative.
    eigenvalues, axes = np.linalg.eigh(centred.T @ centred)
    singular = np.sqrt(np.clip(eigenvalues[::-1], 0.0, None))
    if singular[0] == 0.0:
        raise PointCloudError(f"{label}: all {len(points)} points coincide")
    if singular[1] / singular[0] < DEGENERATE_RATIO:
        raise PointCloudError(f"{label}: all points lie on a line (degenerate cloud)")
    # Extents along the principal axes, not the world axes, so that rotating a valid cloud
    # (PointCloud.transformed) can never make it invalid.
    projected = centred @ axes
    extents = projected.max(axis=0) - projected.min(axis=0)      # ascending variance
    largest = float(extents.max())
    # Planar by thickness, not by the smallest singular value: that one is a root mean
    # square, and a scene of a wide table with a 4 mm pin on it is 500 k table points and
    # a few hundred pin points, flat on average but not a plane.
    if extents[0] < DEGENERATE_RATIO * largest:
        raise PointCloudError(f"{label}: all points lie on a plane (degenerate cloud)")
    if largest > MAX_EXTENT_M:
        raise PointCloudError(
            f"{label}: largest extent is {largest:.4g} m, more than {MAX_EXTENT_M:g} m; "
            "the coordinates look like millimetres (divide by 1000)"
        )
    if largest < MIN_EXTENT_M:
        raise PointCloudError(
            f"{label}: largest extent is {largest:.3g} m, less than 1 mm; "
            "the coordinates look like kilometres or the cloud is degenerate"
        )


def _validated_normals(normals, points_shape: tuple[int, ...], label: str) -> np.ndarray:
    normals = _as_float_array(normals, label, "normals")
    if normals.shape != points_shape:
        raise PointCloudError(
            f"{label}: normals have shape {normals.shape}, points have shape {points_shape}"
        )
    bad_rows = int(np.count_nonzero(~np.isfinite(normals).all(axis=1)))
    if bad_rows:
        raise PointCloudError(f"{label}: {bad_rows} normals have NaN or infinite components")
    lengths = np.linalg.norm(normals, axis=1)
    zero_rows = int(np.count_nonzero(lengths < _MIN_NORMAL_LENGTH))
    if zero_rows:
        raise PointCloudError(f"{label}: {zero_rows} normals have zero length")
    return normals / lengths[:, None]


def _read_only(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


def _check_rotation(rotation) -> np.ndarray:
    rotation = np.asarray(rotation, dtype=np.float64)
    if rotation.shape != (3, 3):
        raise ValueError(f"rotation must have shape (3, 3), got {rotation.shape}")
    if not np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-6) or np.linalg.det(rotation) < 0:
        raise ValueError("rotation must be a proper rotation matrix (orthonormal, det +1)")
    return rotation


def _as_points(points) -> np.ndarray:
    """An (N, 3) float64 view for the operations below; misuse is a bug, not user input."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {points.shape}")
    return points


# --------------------------------------------------------------------------- outliers


def statistical_inliers(points, k: int = 8, ratio: float = 3.0) -> np.ndarray:
    """Mask (N,) of the points whose mean distance to their ``k`` nearest neighbours is
    at most the mean of those distances over the cloud plus ``ratio`` standard deviations.

    A sensor's stray points (a mixed pixel at an edge that survived fusion) sit a few
    millimetres off the surface with few neighbours; the convex hull the predictor rests
    a part on is made of exactly such extreme points.
    """
    points = _as_points(points)
    if len(points) <= k:
        return np.ones(len(points), dtype=bool)
    distances, _ = cKDTree(points).query(points, k=k + 1)
    spread = distances[:, 1:].mean(axis=1)              # column 0 is the point itself
    return spread <= spread.mean() + ratio * spread.std()


def _statistical_inliers_naive(points, k: int = 8, ratio: float = 3.0) -> np.ndarray:
    """Slow reference for :func:`statistical_inliers`: all pairwise distances, sorted."""
    points = _as_points(points)
    if len(points) <= k:
        return np.ones(len(points), dtype=bool)
    spread = np.empty(len(points))
    for index, point in enumerate(points):
        distances = np.sort(np.linalg.norm(points - point, axis=1))
        spread[index] = distances[1:k + 1].mean()
    return spread <= spread.mean() + ratio * spread.std()


# --------------------------------------------------------------------------- voxel grid


def voxel_downsample(
    points, voxel_size: float, normals=None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Replace the points of each occupied voxel by their mean.

    Voxels are cubes of side ``voxel_size`` aligned with the origin. The output is ordered
    by voxel key (integer voxel coordinates, lexicographically), so it does not depend on
    the order of the input. Normals, if given, are averaged and renormalised; where they
    cancel out, the voxel's first normal in input order is kept.

    Returns:
        ``(points, normals)``: (M, 3) arrays, M = number of occupied voxels; normals None
        when none were given.
    """
    points = _as_points(points)
    first, inverse, counts = _voxel_index(points, voxel_size)
    out_points = _sum_per_voxel(points, inverse, len(counts)) / counts[:, None]
    if normals is None:
        return out_points, None
    normals = _as_points(normals)
    mean_normals = _sum_per_voxel(normals, inverse, len(counts)) / counts[:, None]
    return out_points, _unit_or_fallback(mean_normals, normals[first])


def _voxel_index(points, voxel_size: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The occupied voxels of the grid, ordered by voxel key.

    Returns:
        ``(first, inverse, counts)``: per voxel the index of its first point (V,), per
        point its voxel (N,), per voxel its number of points (V,).
    """
    keys = _voxel_keys(_as_points(points), voxel_size)
    linear = _linear_keys(keys)
    # np.unique sorts the keys lexicographically; `inverse` maps point -> voxel.
    _, first, inverse, counts = np.unique(
        keys if linear is None else linear, axis=0 if linear is None else None,
        return_index=True, return_inverse=True, return_counts=True
    )
    return first, inverse.reshape(-1), counts  # inverse's shape differs between numpy versions


def _voxel_keys(points: np.ndarray, voxel_size: float) -> np.ndarray:
    if not np.isfinite(voxel_size) or voxel_size <= 0:
        raise ValueError(f"voxel_size must be a positive number, got {voxel_size}")
    return np.floor(points / voxel_size).astype(np.int64)


def _linear_keys(keys: np.ndarray) -> np.ndarray | None:
    """One int64 per (N, 3) voxel key, ordered as the keys are lexicographically (a 1-D
    unique sorts several times faster than a unique over rows); None when the grid is too
    large for one int64 (or there are no keys)."""
    if len(keys) == 0:
        return None
    shifted = keys - keys.min(axis=0)
    sizes = [int(size) + 1 for size in shifted.max(axis=0)]     # Python ints: no overflow
    if sizes[0] * sizes[1] * sizes[2] >= 2**62:
        return None
    return (shifted[:, 0] * sizes[1] + shifted[:, 1]) * sizes[2] + shifted[:, 2]


def _sum_per_voxel(values: np.ndarray, inverse: np.ndarray, n_voxels: int) -> np.ndarray:
    return np.stack(
        [np.bincount(inverse, weights=values[:, axis], minlength=n_voxels) for axis in range(3)],
        axis=1,
    )


def _unit_or_fallback(vectors: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    lengths = np.linalg.norm(vectors, axis=1)
    cancelled = lengths < 1e-9
    safe_lengths = np.where(cancelled, 1.0, lengths)
    unit = vectors / safe_lengths[:, None]
    unit[cancelled] = fallback[cancelled] / np.linalg.norm(fallback[cancelled], axis=1)[:, None]
    return unit


def _voxel_downsample_naive(
    points, voxel_size: float, normals=None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Slow reference for :func:`voxel_downsample`: a dict of voxel key -> point indices."""
    points = _as_points(points)
    members: dict[tuple[int, ...], list[int]] = {}
    for index, key in enumerate(_voxel_keys(points, voxel_size)):
        members.setdefault(tuple(int(k) for k in key), []).append(index)
    ordered = [members[key] for key in sorted(members)]
    out_points = np.array([points[indices].mean(axis=0) for indices in ordered])
    if normals is None:
        return out_points, None
    normals = _as_points(normals)
    out_normals = []
    for indices in ordered:
        mean = normals[indices].mean(axis=0)
        length = np.linalg.norm(mean)
        first = normals[indices[0]]
        out_normals.append(mean / length if length >= 1e-9 else first / np.linalg.norm(first))
    return out_points, np.array(out_normals)


# --------------------------------------------------------------------------- normals


def estimate_normals(points, k: int = 16, viewpoint=None) -> np.ndarray:
    """Unit normals by PCA over each point's k nearest neighbours (the point included).

    The normal is the direction of least variance of the neighbourhood. Its sign is free, so
    it is oriented towards ``viewpoint`` (shape (3,), e.g. the camera) when given, else away
    from the cloud's centroid, which is right for the outside of a closed, roughly convex
    object.

    Returns:
        (N, 3) float64 unit normals.
    """
    points = _as_points(points)
    k = _neighbour_count(k, len(points))
    tree = cKDTree(points)
    normals = np.empty_like(points)
    for start in range(0, len(points), _NORMALS_BLOCK):
        block = points[start : start + _NORMALS_BLOCK]
        # workers=-1 only parallelises the query; the neighbours found are the same.
        _, neighbour_index = tree.query(block, k=k, workers=-1)
        normals[start : start + len(block)] = _least_variance_directions(points[neighbour_index])
    return _orient(normals, points, viewpoint)


def _neighbour_count(k: int, n_points: int) -> int:
    if k < 3:
        raise ValueError(f"k must be at least 3 to span a plane, got {k}")
    if n_points < 3:
        raise ValueError(f"need at least 3 points to estimate normals, got {n_points}")
    return min(int(k), n_points)


def _least_variance_directions(neighbourhoods: np.ndarray) -> np.ndarray:
    """For (M, k, 3) neighbourhoods, the (M, 3) eigenvector of least covariance eigenvalue."""
    centred = neighbourhoods - neighbourhoods.mean(axis=1, keepdims=True)
    scatter = np.matmul(centred.transpose(0, 2, 1), centred)  # batched BLAS, far faster than einsum
    _, eigenvectors = np.linalg.eigh(scatter)  # ascending eigenvalues
    return eigenvectors[:, :, 0]


def _orient(normals: np.ndarray, points: np.ndarray, viewpoint) -> np.ndarray:
    if viewpoint is None:
        outward = points - points.mean(axis=0)
    else:
        viewpoint = np.asarray(viewpoint, dtype=np.float64)
        if viewpoint.shape != (3,):
            raise ValueError(f"viewpoint must have shape (3,), got {viewpoint.shape}")
        outward = viewpoint - points
    flip = np.einsum("ij,ij->i", normals, outward) < 0
    normals[flip] *= -1.0
    return normals


def _estimate_normals_naive(points, k: int = 16, viewpoint=None) -> np.ndarray:
    """Slow reference for :func:`estimate_normals`: brute-force neighbours, one point at a time."""
    points = _as_points(points)
    k = _neighbour_count(k, len(points))
    normals = np.empty_like(points)
    for index, point in enumerate(points):
        distances = np.linalg.norm(points - point, axis=1)
        neighbours = points[np.argsort(distances, kind="stable")[:k]]
        centred = neighbours - neighbours.mean(axis=0)
        _, eigenvectors = np.linalg.eigh(centred.T @ centred)
        normals[index] = eigenvectors[:, 0]
    return _orient(normals, points, viewpoint)

