"""Placement types: stable poses grouped up to a yaw about world z and a shift in xy.

Two steps (paper Sec. IV-A, docs/concepts.md):

1. MeanShift over the object-frame gravity directions u = Rᵀ·(0, 0, −1) of the resting
   poses. u is exactly what a yaw and an xy shift leave unchanged.
2. Symmetry merge: clusters whose *placed shapes* coincide up to a yaw and an xy shift
   are one type. Without it a cylinder lying on its side, whose u sweeps a great circle,
   would split into a ring of clusters, and the six side faces of a hexagonal nut into six.
"""

from __future__ import annotations

import warnings

from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from sklearn.cluster import MeanShift, estimate_bandwidth

from stableplace.geometry.rotations import gravity_direction, rotation_about_z
from stableplace.objects.rigid import RigidObject

#: Default MeanShift bandwidth on unit vectors (chord length, about 8.6°).
DEFAULT_BANDWIDTH = 0.15
#: Two placed shapes are the same when the 90th percentile of their two-way surface
#: distances is below SPACING_FACTOR × the dense sample spacing + EXTENT_FACTOR × extent.
#: Measured on catalog parts: identical shapes sit at 0.85 × spacing, distinct faces of a
#: 10 mm T-nut at ≥ 2.5 × spacing, the 9.7 mm and 7.2 mm faces of a key at 4 × spacing.
#: (A mean distance, tried first, merged the key's faces: they differ in a thin band only.)
SPACING_FACTOR = 1.75
EXTENT_FACTOR = 0.002
#: An observed cloud's tolerance is this share of the mesh rule's: on 27 training parts
#: (predicted types, ``ShapeComparer.of_cloud``) it merged 41 % of the pairs of clusters of
#: one ground-truth type and none of two types; the full rule merged 3 % of those.
CLOUD_TOLERANCE_SHARE = 0.75
#: Quantile of the surface distances compared (robust to a few sampling outliers).
DISTANCE_QUANTILE = 0.9
#: A cluster with fewer members than this share of the drops (and at least 2) is noise.
MIN_CLUSTER_SHARE = 0.005


@dataclass
class PlacementType:
    """One placement type of an object.

    Attributes:
        id: 0 for the most frequent type, then by decreasing frequency.
        frequency: share of the settled drops that ended in this type.
        down: (K, 3) gravity directions (object frame) of the K clusters merged into it.
        rotation, position: a representative resting pose (a real drop's).
        contact_points: (3, 3) support points of that pose, object frame.
        members: indices of the drops of this type.
    """

    id: int
    frequency: float
    down: np.ndarray
    rotation: np.ndarray
    position: np.ndarray
    contact_points: np.ndarray
    members: np.ndarray = field(repr=False)


@dataclass
class ShapeComparer:
    """Compares placed shapes of one object by surface samples (a sparse and a dense one).

    Built from the true mesh (:meth:`of_object`, the ground truth) or from an observed
    point cloud (:meth:`of_cloud`, the predictor). ``com`` is the point placed over the xy
    origin; ``tolerance`` the distance under which two placed shapes coincide.
    """

    sparse: np.ndarray
    dense: np.ndarray
    com: np.ndarray
    tolerance: float

    @classmethod
    def of_object(cls, obj: RigidObject, rng: np.random.Generator, sparse_count: int = 768,
                  dense_count: int = 6144) -> "ShapeComparer":
        sparse = obj.surface_points(sparse_count, rng)
        dense = obj.surface_points(dense_count, rng)
        spacing = np.sqrt(obj.mesh.area / dense_count)
        return cls(sparse, dense, np.asarray(obj.com, float),
                   SPACING_FACTOR * spacing + EXTENT_FACTOR * obj.extent)

    @classmethod
    def of_cloud(cls, points: np.ndarray, rng: np.random.Generator, sparse_count: int = 768,
                 dense_count: int = 6144) -> "ShapeComparer":
        """From an observed cloud: its centroid stands in for the centre of mass (any
        point fixed to the object does, the same for every placement), and the sample
        spacing is 2 × the median nearest-neighbour distance, the relation of
        ``sqrt(area / N)`` to it for points spread uniformly on a surface."""
        points = np.asarray(points, dtype=float)
        dense = points[rng.permutation(len(points))[:dense_count]]
        sparse = dense[:sparse_count]
        nearest = cKDTree(dense).query(dense, k=2)[0][:, 1]
        spacing = 2.0 * float(np.median(nearest))
        extent = float(np.max(np.ptp(points, axis=0)))
        return cls(sparse, dense, points.mean(axis=0), CLOUD_TOLERANCE_SHARE * (
            SPACING_FACTOR * spacing + EXTENT_FACTOR * extent))

    def signature(self, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray, cKDTree]:
        """Sparse and dense samples of the placed shape, centre of mass over the xy origin,
        lowest point on z = 0, plus a KD-tree of the dense one."""
        dense = self.dense @ rotation.T
        com = rotation @ self.com
        shift = np.array([com[0], com[1], dense[:, 2].min()])
        dense -= shift
        sparse = self.sparse @ rotation.T - shift
        return sparse, dense, cKDTree(dense)

    def same(self, a, b) -> bool:
        """Whether placed shapes ``a`` and ``b`` (signatures) coincide up to a yaw."""
        sparse_a, dense_a, tree_a = a
        sparse_b, dense_b, tree_b = b
        height = np.quantile(dense_a[:, 2], [0.25, 0.5, 0.75, 1.0])
        height_b = np.quantile(dense_b[:, 2], [0.25, 0.5, 0.75, 1.0])
        if np.max(np.abs(height - height_b)) > 1.5 * self.tolerance:
            return False
        return _best_yaw_distance(sparse_a, tree_a, sparse_b, tree_b) < self.tolerance


def _yaw_distances(sparse_a, tree_a, sparse_b, tree_b, yaws: np.ndarray) -> np.ndarray:
    """Two-way surface distance between shape a turned by each yaw and shape b: the larger
    ``DISTANCE_QUANTILE`` quantile of the two directions. All yaws go to the KD-trees in
    one query, which is what makes the search cheap."""
    turns = np.stack([rotation_about_z(y) for y in yaws])                    # (Y, 3, 3)
    a_turned = np.einsum("yij,nj->yni", turns, sparse_a)
    b_back = np.einsum("yji,nj->yni", turns, sparse_b)
    a_to_b = tree_b.query(a_turned.reshape(-1, 3))[0].reshape(len(yaws), -1)
    b_to_a = tree_a.query(b_back.reshape(-1, 3))[0].reshape(len(yaws), -1)
    return np.maximum(np.quantile(a_to_b, DISTANCE_QUANTILE, axis=1),
                      np.quantile(b_to_a, DISTANCE_QUANTILE, axis=1))


def _best_yaw_distance(sparse_a, tree_a, sparse_b, tree_b, coarse_points: int = 256) -> float:
    """Coarse-to-fine search of the yaw that best aligns two placed shapes: 5° steps on a
    subset of the points, then 1° steps around the three best coarse yaws on all of them."""
    coarse = np.deg2rad(np.arange(0.0, 360.0, 5.0))
    rough = _yaw_distances(sparse_a[:coarse_points], tree_a, sparse_b[:coarse_points],
                           tree_b, coarse)
    fine = (coarse[np.argsort(rough)[:3], None] + np.deg2rad(np.arange(-4.0, 4.5, 1.0))).ravel()
    return float(_yaw_distances(sparse_a, tree_a, sparse_b, tree_b, fine).min())


def merge_symmetric(comparer: ShapeComparer, rotations: list[np.ndarray],
                    also_same=None) -> list[int]:
    """Group representative rotations whose placed shapes coincide; returns a group per
    item, numbered in order of first item. ``also_same(i, j)``, if given, is another
    (cheaper) reason for items i and j to be one group, asked first."""
    signatures = [comparer.signature(r) for r in rotations]
    parent = list(range(len(rotations)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(len(rotations)):
        for j in range(i):
            if root(i) != root(j) and ((also_same is not None and also_same(i, j))
                                       or comparer.same(signatures[i], signatures[j])):
                parent[root(i)] = root(j)
    roots = [root(i) for i in range(len(rotations))]
    order = {r: k for k, r in enumerate(dict.fromkeys(roots))}
    return [order[r] for r in roots]


def cluster_directions(down: np.ndarray, bandwidth: float | str = DEFAULT_BANDWIDTH
                       ) -> np.ndarray:
    """MeanShift labels of unit vectors; ``bandwidth="auto"`` lets sklearn estimate it."""
    if len(down) == 1:
        return np.zeros(1, dtype=int)
    if bandwidth == "auto":
        bandwidth = float(np.clip(estimate_bandwidth(down, quantile=0.1, random_state=0),
                                  0.05, 0.5))
    with warnings.catch_warnings():
        # With few, spread directions no bin holds enough of them; sklearn then seeds from
        # the points themselves, which is the right fallback, and says so at every call.
        warnings.filterwarnings("ignore", message="Binning data failed")
        return MeanShift(bandwidth=float(bandwidth), bin_seeding=True).fit(down).labels_


def placement_types(obj: RigidObject, rotations: np.ndarray, positions: np.ndarray,
                    contact_points: np.ndarray, valid: np.ndarray,
                    rng: np.random.Generator,
                    bandwidth: float | str = DEFAULT_BANDWIDTH
                    ) -> tuple[list[PlacementType], np.ndarray]:
    """Placement types of an object's resting poses.

    Args:
        rotations, positions, contact_points: per drop, as in ``DropRecords``.
        valid: per drop, whether it settled (others get type −1).

    Returns:
        The types by decreasing frequency, and the type of each drop (−1 for drops that
        did not settle or fell into a cluster too rare to count, see ``MIN_CLUSTER_SHARE``).
    """
    count = len(rotations)
    drop_type = np.full(count, -1, dtype=int)
    index = np.flatnonzero(valid)
    if len(index) == 0:
        return [], drop_type
    down = gravity_direction(rotations[index])
    labels = cluster_directions(down, bandwidth)
    min_members = max(2, int(np.ceil(MIN_CLUSTER_SHARE * len(index))))
    clusters = [c for c in np.unique(labels) if np.sum(labels == c) >= min_members]
    if not clusters:
        clusters = list(np.unique(labels))
    centres, medoids = [], []
    for c in clusters:
        members = index[labels == c]
        centre = down[labels == c].mean(axis=0)
        centre /= np.linalg.norm(centre)
        centres.append(centre)
        medoids.append(members[np.argmax(down[labels == c] @ centre)])
    groups = merge_symmetric(ShapeComparer.of_object(obj, rng), [rotations[m] for m in medoids])
    types = []
    for g in range(max(groups) + 1):
        in_group = [k for k, grp in enumerate(groups) if grp == g]
        members = np.concatenate([index[labels == clusters[k]] for k in in_group])
        biggest = max(in_group, key=lambda k: np.sum(labels == clusters[k]))
        rep = medoids[biggest]
        types.append(PlacementType(
            id=-1, frequency=len(members) / len(index),
            down=np.stack([centres[k] for k in in_group]),
            rotation=rotations[rep], position=positions[rep],
            contact_points=contact_points[rep], members=np.sort(members)))
    types.sort(key=lambda t: (-t.frequency, t.members[0]))
    for new_id, placement_type in enumerate(types):
        placement_type.id = new_id
        drop_type[placement_type.members] = new_id
    return types, drop_type


def quasi_static_types(obj: RigidObject, rng: np.random.Generator,
                       min_probability: float = 0.01) -> list[tuple[np.ndarray, float]]:
    """Independent cross-check: trimesh's quasi-static stable poses, merged like drop types.

    Returns:
        (down directions (K, 3), total probability) per type, most probable first.
    """
    transforms, probabilities = trimesh.poses.compute_stable_poses(
        obj.mesh, center_mass=obj.com, n_samples=1)
    keep = probabilities >= min_probability
    transforms, probabilities = transforms[keep], probabilities[keep]
    rotations = [t[:3, :3] for t in transforms]
    groups = merge_symmetric(ShapeComparer.of_object(obj, rng), rotations)
    result = []
    for g in range(max(groups) + 1 if groups else 0):
        members = [k for k, grp in enumerate(groups) if grp == g]
        down = gravity_direction(np.stack([rotations[k] for k in members]))
        result.append((down, float(probabilities[members].sum())))
    result.sort(key=lambda item: -item[1])
    return result
