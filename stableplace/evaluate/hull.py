"""Analytic baselines: quasi-static stable faces of a convex hull (not in the paper).

Resting on a plane depends only on the convex hull and the centre of mass (DESIGN §2), so
a face of the hull is a stable placement when the centre of mass projects inside it;
trimesh computes those faces and the share of orientations that end on each. ``hull_mesh``
uses the true mesh and its centre of mass (an oracle); ``hull_cloud`` only has the observed
cloud, whose underside the table hides.
"""

from __future__ import annotations

import numpy as np
import trimesh

from stableplace.errors import StableplaceError
from stableplace.predict import Placement


def cloud_hull_and_com(points: np.ndarray) -> tuple[trimesh.Trimesh, np.ndarray]:
    """Convex hull of an observed cloud and the estimate of its centre of mass.

    Estimate: the centroid of the hull taken as a uniform solid. The cloud reaches down to
    the table around the object, so its hull closes the hidden underside with a plane,
    which is right for flat-bottomed parts; hollows and unseen overhangs bias it.
    """
    hull = trimesh.convex.convex_hull(np.asarray(points, dtype=float))
    if hull.volume <= 0:
        raise StableplaceError("the observed cloud is flat: its convex hull has no volume")
    return hull, np.asarray(hull.center_mass)


def hull_placements(hull: trimesh.Trimesh, com: np.ndarray, centroid: np.ndarray,
                    to_hull: tuple[np.ndarray, np.ndarray] | None = None) -> list[Placement]:
    """One placement per stable face, scored by its quasi-static probability.

    Args:
        hull, com: the hull and centre of mass, in the hull's frame.
        centroid: the observed cloud's centroid c (placements map p ↦ R(p − c) + position).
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
        out.append(Placement(rotation, position, float(probability), -1,
                             np.asarray(transform[:3, :3])))
    out.sort(key=lambda p: -p.score)
    for index, placement in enumerate(out):
        placement.type = index
    return out
