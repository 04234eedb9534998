"""The predictor's settings (:class:`PredictConfig`) and the constants nothing varies."""

from __future__ import annotations

from dataclasses import dataclass

from stableplace.predict.placement import SCORE_THRESHOLD

#: Orientations per R / D forward pass: results do not depend on them, speed does (the
#: largest activations of a pass should stay in the CPU's caches; fewer, larger passes
#: cost less Python). Measured: docs/experiments/2026-12-25-prediction-speed.md.
REFINE_BATCH = 32
SCORE_BATCH = 32
#: A rescued hull proposal must lie this far from every kept placement
#: (:func:`stableplace.predict.filters.rescue_uncovered_hull_rests`): the paper's 15°
#: type-matching threshold.
RESCUE_SEPARATION_DEG = 15.0


@dataclass(frozen=True)
class PredictConfig:
    """What a user may choose. The networks' input sizes (points per cloud, D's feature
    planes) are the trained networks' own and come from their ``config.json``
    (:class:`stableplace.weights.LearnedStages`). Measurements behind each default:
    docs/prediction.md."""

    noises: int = 1024                 # G's outputs per cloud (paper: 1024)
    noise_scale: float = 1.0           # standard deviation of G's input noise (trained: 1)
    # G outputs whose gravity directions are closer than duplicate_deg are refined once; at
    # most max_orientations go to R and D.
    duplicate_deg: float = 10.0
    max_orientations: int = 64
    score_threshold: float = SCORE_THRESHOLD
    max_correction_deg: float = 30.0   # R may tilt G's output by at most this (else kept as is)
    # A cloud that is a body of revolution (geometry.revolution): clusters whose gravity
    # directions make angles with its axis this close are one type (0: off).
    revolution_merge_deg: float = 10.0
    # D also scores G's own orientation (resting on its lowest point) and keeps it where it
    # scores higher than R's refinement (filters.prefer_higher_score).
    unrefined_when_preferred: bool = True
    # A kept placement must lie within this angle of a quasi-static stable pose of the
    # observed cloud's convex hull (filters.agrees_with_cloud_hull; 0: off).
    hull_agreement_deg: float = 10.0
    # D also scores the most probable stable poses of the cloud's hull, each resting on the
    # cloud's lowest point, as candidates beside G's (Pipeline.hull_candidates; 0: none).
    hull_proposals: int = 32
    # A hull proposal D doubts (score in (hull_rescue_threshold, score_threshold]) is kept
    # when no kept placement covers it (filters.rescue_uncovered_hull_rests; a threshold
    # ≥ score_threshold: never).
    hull_rescue_threshold: float = 0.5
    # A kept or rescued placement whose nearest stable pose of the cloud's hull tips over at
    # under this angle is dropped (filters.rests_with_margin; 0: off).
    min_hull_tip_deg: float = 2.0
    seed: int = 0
