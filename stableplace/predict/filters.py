"""The filters between D's scores and the kept placements, one rule each.

:meth:`stableplace.predict.Pipeline.select` applies them in this order: score threshold,
agreement with the cloud's hull, margin, rescue of doubted hull rests. Why each exists and
what it changed on the validation sets: docs/prediction.md.
"""

from __future__ import annotations

import numpy as np
import torch

from stableplace.geometry.stable_poses import HullPose
from stableplace.predict.placement import Placement


def prefer_higher_score(refined: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
                        unrefined: tuple[torch.Tensor, torch.Tensor, torch.Tensor]
                        ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per orientation, the (rotation, translation, score) of whichever of R's refinement
    and G's own orientation D scores higher (ties: R's).

    D judges the placed cloud as it is, so it can tell which of the two rests where R's
    correction tilted a good orientation of G off its face.
    """
    better = unrefined[2] > refined[2]
    return tuple(torch.where(better.view(-1, *([1] * (a.dim() - 1))), b, a)
                 for a, b in zip(refined, unrefined))


def agrees_with_cloud_hull(placements: list[Placement], poses: list[HullPose],
                           max_deg: float) -> np.ndarray:
    """(P,) mask of placements whose gravity direction lies within ``max_deg`` of one of
    ``poses``, the quasi-static stable poses of the observed cloud's convex hull
    (:func:`stableplace.geometry.stable_poses.cloud_hull_poses`). Without poses (a flat
    cloud has no hull volume) every placement passes.

    Resting depends only on the hull and the centre of mass, so a placement no hull pose
    is near is propped on an edge whatever D says. Round sides pass: the facets of a
    cloud's hull lie densely around them.
    """
    if not poses:
        return np.ones(len(placements), dtype=bool)
    downs = np.stack([pose.down for pose in poses])
    cosine = np.stack([p.down for p in placements]) @ downs.T
    return cosine.max(axis=1) >= np.cos(np.deg2rad(max_deg))


def rests_with_margin(placements: list[Placement], poses: list[HullPose], max_deg: float,
                      min_tip_deg: float) -> np.ndarray:
    """(P,) mask of placements whose nearest hull pose within ``max_deg`` tips over at
    ``min_tip_deg`` or more (:attr:`HullPose.tip_angle`: the tilt about the nearest edge of
    its face that takes the estimated centre of mass over it). Placements with no pose
    that near, and every placement when there are no poses or ``min_tip_deg`` ≤ 0, pass:
    this judges margins, not agreement (:func:`agrees_with_cloud_hull`).

    A few degrees of R's error or of the release turn a marginal rest into a fall, and the
    hull's centroid is only an estimate of the centre of mass.
    """
    if not poses or not placements or min_tip_deg <= 0:
        return np.ones(len(placements), dtype=bool)
    downs = np.stack([pose.down for pose in poses])
    tips = np.array([pose.tip_angle for pose in poses])
    cosine = np.stack([p.down for p in placements]) @ downs.T
    nearest = cosine.argmax(axis=1)
    near = cosine.max(axis=1) >= np.cos(np.deg2rad(max_deg))
    # nan (a face of no area) compares False: such a pose gives no margin to judge by.
    marginal = tips[nearest] < np.deg2rad(min_tip_deg)
    return ~(near & marginal)


def rescue_uncovered_hull_rests(kept: list[Placement], placements: list[Placement],
                                low: float, high: float, separation_deg: float
                                ) -> list[Placement]:
    """Hull proposals (``origin == "hull"``) scored in (low, high] whose gravity direction
    is farther than ``separation_deg`` from every kept placement and every one rescued
    before it, best first: the rests only the hull saw, which D doubts but does not reject.

    D is under-confident on shapes unlike its training parts; a face no kept placement
    covers is worth a doubtful score, one beside a kept placement adds only risk.
    """
    cosine = np.cos(np.deg2rad(separation_deg))
    chosen: list[Placement] = []
    downs = [p.down for p in kept]
    for placement in sorted((p for p in placements
                             if p.origin == "hull" and low < p.score <= high),
                            key=lambda p: -p.score):
        if all(placement.down @ down < cosine for down in downs):
            chosen.append(placement)
            downs.append(placement.down)
    return chosen
