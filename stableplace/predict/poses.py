"""Placements as a robot uses them: standard poses in the input cloud's frame.

The predictor works in a *table frame* (z up, the table at z = 0). A robot's cloud comes
in its own world frame; segmentation (:mod:`stableplace.perception.segment`) gives the
4×4 ``table_from_input`` that maps input points into the table frame, and the predictor
runs on the table-frame cloud. For a cloud already in a table frame ``table_from_input``
is the identity.

For each placement, with M its motion in the table frame (:attr:`Placement.motion`) and
T = ``table_from_input``:

- ``transform`` = T⁻¹ · M · T, the 4×4 that moves the object *as the input cloud shows
  it*, in input coordinates, to the placement on the same table: ``transform`` applied to
  the input cloud's points gives the placed cloud, in the input frame;
- ``object_in_table`` = M · T · O, the placed object's pose in the table frame, with O the
  object's pose at observation in the input frame: for a cloud, the object frame *is* the
  input frame (O = I); for a mesh observed in simulation, O is the observation pose, so
  that the placements map into the mesh's own frame.

:func:`placements_record` is the one writer of ``placements.json``
(docs/placements.md holds its schema).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stableplace.geometry.pointcloud import PointCloud
from stableplace.geometry.pose import Pose
from stableplace.predict.placement import Placement, Prediction

#: Version of the ``placements.json`` layout; 2 added the standard poses.
PLACEMENTS_FORMAT = "stableplace-placements/2"

#: What the frames named in ``placements.json`` are.
FRAMES = {
    "input": "the frame of the input cloud (the robot's world frame for a scene)",
    "table": "z up along the table's normal, the table at z = 0 (docs/concepts.md); "
             "table_from_input maps input points into it",
    "object": "the input frame for a cloud; the mesh's own frame for a mesh observed "
              "in simulation (observation_pose places it)",
}


@dataclass(frozen=True)
class PlacementPose:
    """One predicted placement as standard poses.

    Attributes:
        type: placement type id (docs/concepts.md).
        score: D's score s_D in [0, 1].
        transform: (4, 4) input frame: object as the cloud shows it → placed on the table.
        object_in_table: (4, 4) the placed object's pose (object frame → table frame).
        down: (3,) gravity direction of the placement in the input frame, unit.
        origin: ``"generator"`` or ``"hull"`` (a stable pose of the cloud's hull).
    """

    type: int
    score: float
    transform: np.ndarray
    object_in_table: np.ndarray
    down: np.ndarray
    origin: str = "generator"

    @property
    def quaternion_xyzw(self) -> np.ndarray:
        """(4,) rotation of :attr:`transform` (x, y, z, w; w ≥ 0)."""
        return Pose.from_matrix(self.transform).quaternion_xyzw

    @property
    def translation(self) -> np.ndarray:
        """(3,) translation of :attr:`transform`, metres."""
        return self.transform[:3, 3].copy()


def placement_pose(placement: Placement, table_from_input: Pose,
                   object_in_input: Pose) -> PlacementPose:
    """The placement's poses (module docstring): ``transform`` = T⁻¹·M·T and
    ``object_in_table`` = M·T·O, with T = ``table_from_input`` and O = ``object_in_input``."""
    motion = placement.motion
    transform = table_from_input.inverse() @ motion @ table_from_input
    down = table_from_input.rotation.T @ placement.down
    return PlacementPose(type=int(placement.type), score=float(placement.score),
                         transform=transform.matrix,
                         object_in_table=(motion @ table_from_input @ object_in_input).matrix,
                         down=down / np.linalg.norm(down), origin=placement.origin)


@dataclass(frozen=True)
class PlacementResult:
    """What :func:`stableplace.predict` returns.

    Attributes:
        placements: the kept placements, best score first.
        types: per type id, count, best score and gravity direction in the *input* frame.
        table_from_input: (4, 4) input frame → table frame (identity for a table-frame cloud).
        object_points: (N, 3) the object's points the predictor saw, in the table frame.
        prediction: the predictor's own result (table frame; :class:`Prediction`).
        observation_pose: (4, 4) the object's pose at observation in the input frame
            (object frame → input frame), for a mesh observed in simulation; else None.
    """

    placements: list[PlacementPose]
    types: list[dict]
    table_from_input: np.ndarray
    object_points: np.ndarray
    prediction: Prediction
    observation_pose: np.ndarray | None = None

    def to_dict(self, source: str | None = None) -> dict:
        """The ``placements.json`` record (:func:`placements_record`)."""
        return placements_record(self, source)


def placement_result(prediction: Prediction, cloud: PointCloud,
                     table_from_input: Pose | None = None,
                     observation_pose: Pose | None = None) -> PlacementResult:
    """Standard poses of a prediction made on ``cloud`` (table frame).

    ``observation_pose`` is the object's pose at observation in the input frame (object →
    input), known only for a mesh observed in simulation; without it the object frame is
    the input frame.
    """
    table_from_input = table_from_input or Pose.identity()
    object_in_input = observation_pose or Pose.identity()
    poses = [placement_pose(p, table_from_input, object_in_input)
             for p in prediction.placements]
    types = []
    for entry in prediction.types():
        downs = [(table_from_input.rotation.T @ np.asarray(d)).round(6).tolist()
                 for d in entry["downs"]]
        types.append({**entry, "down": downs[0], "downs": downs})
    return PlacementResult(poses, types, table_from_input.matrix, np.array(cloud.points),
                           prediction,
                           None if observation_pose is None else observation_pose.matrix)


def _pose_dict(matrix: np.ndarray) -> dict:
    return Pose.from_matrix(matrix).to_dict()


def placements_record(result: PlacementResult, source: str | None = None) -> dict:
    """The JSON of ``placements.json``, format :data:`PLACEMENTS_FORMAT`.

    Per placement: ``transform`` (4×4, input frame), ``quaternion_xyzw`` + ``translation``
    of the same motion, ``object_in_table`` (pose fields), ``down``; and, deprecated (kept
    for one release), ``rotation`` + ``position`` about the table-frame cloud's
    ``centroid``. Top level: ``format``, ``units``, ``frames``, ``table_from_input``,
    ``observation_pose`` (mesh input) and today's ``centroid``, ``types``,
    ``revolution_axis``, ``timings``.
    """
    prediction = result.prediction
    placements = []
    for pose, placement in zip(result.placements, prediction.placements):
        placements.append({
            "type": pose.type, "score": round(pose.score, 6), "origin": pose.origin,
            "transform": np.round(pose.transform, 9).tolist(),
            "quaternion_xyzw": np.round(pose.quaternion_xyzw, 9).tolist(),
            "translation": np.round(pose.translation, 9).tolist(),
            "object_in_table": _pose_dict(pose.object_in_table),
            "down": np.round(pose.down, 6).tolist(),
            # Deprecated: the table-frame form of the same motion.
            "rotation": np.round(placement.rotation, 8).tolist(),
            "position": np.round(placement.position, 8).tolist()})
    axis = prediction.axis
    record = {"format": PLACEMENTS_FORMAT, "units": "m", "frames": FRAMES}
    if source is not None:
        record["input"] = source
    record.update({
        "table_from_input": _pose_dict(result.table_from_input),
        "observation_pose": None if result.observation_pose is None
        else _pose_dict(result.observation_pose),
        "placements": placements, "types": result.types,
        "centroid": np.round(prediction.centroid, 8).tolist(),
        # Types at the same angle to this axis are one type (docs/prediction.md); table frame.
        "revolution_axis": None if axis is None else axis.to_dict(),
        "timings": {k: round(v, 4) for k, v in prediction.timings.items()}})
    return record
