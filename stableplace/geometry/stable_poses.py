"""Quasi-static stable poses of a convex hull on a plane (docs/concepts.md).

Resting on a plane depends only on the convex hull and the centre of mass: a face of the
hull is a stable pose when the centre of mass projects inside it. trimesh finds those faces
and the share of orientations that end on each. The predictor uses this analysis of the
observed cloud to check and to complete what D keeps; the evaluation's ``hull_cloud`` and
``hull_mesh`` baselines are this analysis alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

from stableplace.errors import StableplaceError

#: m: hull vertices this close to the lowest one form the face a hull pose rests on (the
#: face is flat by construction; the band only absorbs rounding).
HULL_FACE_BAND = 5e-4


@dataclass(frozen=True)
class HullPose:
    """A stable face as a rigid motion p ↦ rotation·(p − c) + position of the observation
    (c: the observed cloud's centroid), with its quasi-static probability."""

    rotation: np.ndarray
    position: np.ndarray
    probability: float
    hull_rotation: np.ndarray    # trimesh's rotation of the hull itself
    #: radians the pose can tilt about the nearest edge of its face before the centre of
    #: mass passes over it (:func:`resting_support`); small: a marginal rest
    tip_angle: float = float("nan")

    @property
    def down(self) -> np.ndarray:
        """Gravity direction in the observation's frame."""
        return self.rotation.T @ np.array([0.0, 0.0, -1.0])


def resting_support(points: np.ndarray, com: np.ndarray, band: float
                    ) -> tuple[ConvexHull | None, np.ndarray, float]:
    """The support polygon of world-frame ``points`` resting on their lowest level.

    Returns the 2-D convex hull of the points within ``band`` of the lowest one (None when
    they span no area), the signed distances from the centre of mass's projection to each
    of its edges (positive inside; empty without a hull) and the height of the centre of
    mass above that level. The tipping angle about an edge is atan(distance / height).
    """
    points = np.asarray(points, dtype=float)
    lowest = points[:, 2].min()
    low = points[points[:, 2] <= lowest + band]
    height = max(1e-4, float(com[2] - lowest))
    try:
        hull = ConvexHull(low[:, :2])
    except (QhullError, ValueError):
        return None, np.zeros(0), height
    # Each hull equation: n·p + d ≤ 0 inside, n the outward unit normal.
    distances = -(hull.equations[:, :2] @ np.asarray(com)[:2] + hull.equations[:, 2])
    return hull, distances, height


def cloud_hull_and_com(points: np.ndarray) -> tuple[trimesh.Trimesh, np.ndarray]:
    """Convex hull of an observed cloud and the estimate of its centre of mass.

    Estimate: the centroid of the hull taken as a uniform solid. The cloud reaches down to
    the table around the object, so its hull closes the hidden underside with a plane,
    which is right for flat-bottomed parts; hollows and unseen overhangs bias it.
    """
    hull = trimesh.convex.convex_hull(np.asarray(points, dtype=float))
    with np.errstate(invalid="ignore", divide="ignore"):   # trimesh divides by a 0 volume
        volume = hull.volume
    if not volume > 0:
        raise StableplaceError("the observed cloud is flat: its convex hull has no volume")
    return hull, np.asarray(hull.center_mass)


def hull_poses(hull: trimesh.Trimesh, com: np.ndarray, centroid: np.ndarray,
               to_hull: tuple[np.ndarray, np.ndarray] | None = None) -> list[HullPose]:
    """The hull's stable poses, most probable first.

    Args:
        hull, com: the hull and centre of mass, in the hull's frame.
        centroid: the observed cloud's centroid c.
        to_hull: (A, b) with hull-frame q = A·p + b for world points p of the observation;
            None when the hull is already in the world frame.
    """
    with np.errstate(invalid="ignore"):   # trimesh's sqrt of a rounding −0 on flat facets
        transforms, probabilities = trimesh.poses.compute_stable_poses(hull, center_mass=com,
                                                                      n_samples=1)
    a, b = to_hull if to_hull is not None else (np.eye(3), np.zeros(3))
    out = []
    for transform, probability in zip(transforms, probabilities):
        if probability <= 0:
            continue
        # World p → hull q = A p + b → placed R_T q + t_T; as R (p − c) + position:
        rotation = transform[:3, :3] @ a
        position = rotation @ centroid + transform[:3, :3] @ b + transform[:3, 3]
        placed = hull.vertices @ transform[:3, :3].T + transform[:3, 3]
        face, distances, height = resting_support(
            placed, transform[:3, :3] @ np.asarray(com) + transform[:3, 3], HULL_FACE_BAND)
        tip = float(np.arctan2(distances.min(), height)) if face is not None else float("nan")
        out.append(HullPose(rotation, position, float(probability),
                            np.asarray(transform[:3, :3]), tip))
    out.sort(key=lambda pose: -pose.probability)
    return out


def cloud_hull_poses(points: np.ndarray, centroid: np.ndarray) -> list[HullPose]:
    """Stable poses of an observed cloud's hull; none for a flat cloud (no hull volume)."""
    try:
        hull, com = cloud_hull_and_com(points)
    except StableplaceError:
        return []
    return hull_poses(hull, com, centroid)
