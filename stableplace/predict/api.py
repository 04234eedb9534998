"""``stableplace.predict(points)``: from a cloud in a robot's frame to placements as poses.

One function for the path a lab takes: the cloud (numpy, Open3D or :class:`PointCloud`),
optionally a whole scene cut down to its object (``segment=True``), the learned pipeline,
and the placements as standard poses in the input frame (:mod:`.poses`). A cloud that
still holds a table plane is refused rather than predicted on: the predictor would take
the table for part of the object.
"""

from __future__ import annotations

import numpy as np

from stableplace.errors import StableplaceError
from stableplace.geometry.pointcloud import PointCloud, as_point_cloud
from stableplace.geometry.pose import Pose
from stableplace.predict.config import PredictConfig
from stableplace.predict.poses import PlacementResult, placement_result


class TablePlaneError(StableplaceError):
    """An object cloud that still holds the table it stands on."""


def object_cloud(points, segment: bool = False, near=None,
                 hint: str = "segment=True") -> tuple[PointCloud, Pose]:
    """The object's cloud in a table frame and ``table_from_input``.

    With ``segment``, ``points`` is a scene (table and objects, any frame) and
    :func:`stableplace.perception.segment.segment` cuts the object out (``near``: a point
    (3,) in the input frame that picks the object). Without it, ``points`` must be an
    object-only cloud in a table frame; one that holds a table plane raises
    :class:`TablePlaneError`, whose message names ``hint`` (the CLI's ``--segment``).
    """
    from stableplace.perception.segment import segment as segment_scene
    from stableplace.perception.table import find_table
    cloud = as_point_cloud(points)
    if segment:
        result = segment_scene(cloud, near=None if near is None else np.asarray(near, float))
        return result.object_cloud, result.table_from_input
    if near is not None:
        raise StableplaceError("near picks an object of a scene; it needs segmentation "
                               f"({hint})")
    table = find_table(cloud)
    if table is not None:
        raise TablePlaneError(f"the cloud still holds a table plane ({int(table.inliers.sum())} of "
                              f"{len(cloud)} points); cut the object out with {hint}")
    return cloud, Pose.identity()


def predict_placements(points, segment: bool = False, near=None, stages=None,
                       config: PredictConfig | None = None,
                       observation_pose: Pose | None = None,
                       hint: str = "segment=True") -> PlacementResult:
    """Predict the stable placements of the object a cloud shows, as poses.

    Args:
        points: (N, 3) array, an object with ``.points`` (e.g. an Open3D cloud) or a
            :class:`PointCloud`; metres. Without ``segment``: the object alone, in a frame
            whose z is up and whose table is at z = 0 (``stableplace observe`` writes such
            clouds). With ``segment``: a scene in any frame, table included.
        near: with ``segment``, a point (3,) near the object to pick, input frame.
        stages: learned networks (default: the bundled weights,
            :func:`stableplace.weights.load_pipeline`).
        config: the pipeline's settings (default :class:`PredictConfig`).
        observation_pose: the object's pose at observation (object → input frame) when it
            is known, e.g. a mesh observed in simulation; it maps ``object_in_table`` into
            the object's own frame.
        hint: how the refusal of a cloud with a table names segmentation (the CLI:
            ``--segment``).

    Returns:
        :class:`~stableplace.predict.poses.PlacementResult`.
    """
    from stableplace.predict.pipeline import Pipeline
    cloud, table_from_input = object_cloud(points, segment, near, hint)
    prediction = Pipeline(stages, config).predict(cloud)
    return placement_result(prediction, cloud, table_from_input, observation_pose)
