"""Point cloud → stable placements: G → R → D → hull proposals → filters → types.

The predictor only sees the cloud. Every placement is a rigid motion of the *observed*
configuration (:class:`Placement`): a world point p of the input goes to
``rotation @ (p − c) + position`` with c the input cloud's centroid, so the cloud (and
the object it shows) rests on the table z = 0 and keeps its centroid's xy.

Types: placements whose gravity directions in the input cloud's frame,
u = rotationᵀ·(0, 0, −1), agree are one type up to a yaw (docs/concepts.md); they are grouped
with MeanShift like the ground truth (:mod:`stableplace.dataset.types`).

Modules: :mod:`.placement` (the results), :mod:`.config`, :mod:`.orientations` (tensor
operations on G's and R's outputs), :mod:`.filters`, :mod:`.grouping`, :mod:`.pipeline`
(the stages in order), :mod:`.verify` (simulation of a known object).
"""

import sys
import types

from stableplace.predict.config import PredictConfig
from stableplace.predict.filters import (
                                         agrees_with_cloud_hull,
                                         prefer_higher_score,
                                         rescue_uncovered_hull_rests,
                                         rests_with_margin,
)
from stableplace.predict.orientations import (
                                         gravity_directions,
                                         limit_correction,
                                         lowest_point_plane,
                                         prune_orientations,
                                         rest_on_lowest_point,
)
from stableplace.predict.pipeline import Candidates, NormalisedInput, Pipeline
from stableplace.predict.placement import SCORE_THRESHOLD, Placement, Prediction
from stableplace.predict.poses import PlacementPose, PlacementResult
from stableplace.predict.verify import verify

__all__ = ["SCORE_THRESHOLD", "Candidates", "NormalisedInput", "Pipeline", "Placement",
           "PlacementPose", "PlacementResult", "PredictConfig", "Prediction", "agrees_with_cloud_hull", "gravity_directions",
           "limit_correction", "lowest_point_plane", "prefer_higher_score",
           "prune_orientations", "rescue_uncovered_hull_rests", "rest_on_lowest_point",
           "rests_with_margin", "verify"]


class _CallableModule(types.ModuleType):
    """``stableplace.predict`` is this package and also the function a user calls first,
    ``stableplace.predict(points)`` (:func:`stableplace.predict.api.predict_placements`):
    a package cannot share its name with a function, so the package is callable."""

    def __call__(self, points, **options):
        from stableplace.predict.api import predict_placements
        return predict_placements(points, **options)


sys.modules[__name__].__class__ = _CallableModule
