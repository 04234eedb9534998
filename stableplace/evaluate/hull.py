"""Analytic baselines: quasi-static stable faces of a convex hull (not in the paper).

``hull_mesh`` uses the true mesh and its centre of mass (an oracle); ``hull_cloud`` only has
the observed cloud, whose underside the table hides (:mod:`stableplace.geometry.stable_poses`
does the analysis).
"""

from __future__ import annotations

import numpy as np
import trimesh

from stableplace.geometry.stable_poses import cloud_hull_and_com, hull_poses
from stableplace.predict import Placement

__all__ = ["cloud_hull_and_com", "hull_placements"]


def hull_placements(hull: trimesh.Trimesh, com: np.ndarray, centroid: np.ndarray,
                    to_hull: tuple[np.ndarray, np.ndarray] | None = None) -> list[Placement]:
    """One placement per stable face, scored by its quasi-static probability and numbered
    as its own type (arguments: :func:`stableplace.geometry.stable_poses.hull_poses`)."""
    return [Placement(pose.rotation, pose.position, pose.probability, index,
                      pose.hull_rotation, centroid=np.asarray(centroid, dtype=float))
            for index, pose in enumerate(hull_poses(hull, com, centroid, to_hull))]
