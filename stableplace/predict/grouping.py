"""Kept placements → placement types, as the ground truth defines them (docs/concepts.md)."""

from __future__ import annotations

import numpy as np

from stableplace.dataset.types import (
    DEFAULT_BANDWIDTH,
    ShapeComparer,
    cluster_directions,
    merge_symmetric,
)
from stableplace.geometry.revolution import RevolutionAxis, revolution_axis
from stableplace.predict.placement import Placement


def assign_types(placements: list[Placement], centroid: np.ndarray, points: np.ndarray | None,
                 revolution_merge_deg: float, seed: int) -> RevolutionAxis | None:
    """Set each placement's ``cluster`` and ``type`` in place; return the cloud's axis of
    revolution (None when it has none, or without ``points``).

    MeanShift over the gravity directions (:func:`stableplace.dataset.types.cluster_directions`)
    gives clusters, numbered by their best placement (``placements`` come best first);
    clusters whose placed clouds coincide up to a yaw are one type (a square nut's four
    sides). The partial cloud hides the underside of a part lying on the table, so the rolls
    of a pin do not coincide as clouds: when the cloud is a body of revolution, clusters
    within ``revolution_merge_deg`` of the same angle to its axis are one type too (0: off).
    """
    if not placements:
        return None
    labels = cluster_directions(np.stack([p.down for p in placements]), DEFAULT_BANDWIDTH)
    clusters = {label: rank for rank, label in enumerate(dict.fromkeys(labels))}
    groups = list(range(len(clusters)))
    # The axis also matters with a single cluster: regrasping asks whether the part lies in
    # that type at another roll.
    axis = revolution_axis(points, np.random.default_rng(seed)) \
        if points is not None and revolution_merge_deg > 0 else None
    if points is not None and len(clusters) > 1:
        best = {}
        for placement, label in zip(placements, labels):
            best.setdefault(clusters[label], placement)
        comparer = ShapeComparer.of_cloud(np.asarray(points) - centroid,
                                          np.random.default_rng(seed))
        same_angle = None
        if axis is not None:
            angles = [axis.angle_to(best[c].down) for c in range(len(best))]
            tolerance = np.deg2rad(revolution_merge_deg)

            def same_angle(i: int, j: int) -> bool:
                return abs(angles[i] - angles[j]) <= tolerance

        groups = merge_symmetric(comparer, [best[c].rotation for c in range(len(best))],
                                 also_same=same_angle)
    for placement, label in zip(placements, labels):
        placement.cluster = clusters[label]
        placement.type = groups[clusters[label]]
    return axis
