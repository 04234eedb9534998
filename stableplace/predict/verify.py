"""Predicted placements of a known object, checked in simulation (docs/concepts.md)."""

from __future__ import annotations

from stableplace.geometry.pose import Pose
from stableplace.predict.placement import Placement, Prediction


def verify(obj, prediction: Prediction, pose_in: Pose,
           placements: list[Placement] | None = None) -> list[bool]:
    """Whether each placement (default: the kept ones) of ``obj``, observed at ``pose_in``,
    rests by the 10° / 2 cm criterion (:func:`stableplace.sim.stability.check_placements`)."""
    from stableplace.sim.stability import check_placements
    chosen = prediction.placements if placements is None else placements
    return [result.stable for result in
            check_placements(obj, [p.object_pose(pose_in) for p in chosen])]
