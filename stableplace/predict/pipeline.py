"""The predictor: point cloud → stable placements, in named stages (paper Sec. III).

:meth:`Pipeline.predict` runs, in order:

1. ``normalise`` — choose the networks' points, centre them, scale to the unit ball;
2. ``generate`` — G's rotations from noise, without yaw-equivalent near-duplicates;
3. ``refine`` — R's plane turned onto the table (Eq. 4–6), resting on the lowest point;
4. ``score`` — s_D of each placed cloud, R's refinement or G's own orientation, the better;
5. ``hull proposals`` — the cloud hull's most probable stable poses, scored by D too;
6. ``filters`` — threshold, hull agreement, margin, rescue (:mod:`.filters`);
7. ``types`` — MeanShift and symmetry merging (:mod:`.grouping`).

The evaluation's baselines run this same pipeline with another stage injected (a random
generator, no refinement, another or no discriminator), so every rule here is evaluated
as it ships.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import torch

from stableplace.dataset.samples import choose_points, placed_inputs
from stableplace.geometry.planes import align_plane_to_table
from stableplace.geometry.pointcloud import PointCloud
from stableplace.geometry.stable_poses import HullPose, cloud_hull_poses
from stableplace.models.inference import for_inference, map_batches, one_torch_thread
from stableplace.models.losses import refined_plane_vector
from stableplace.predict.config import (
    REFINE_BATCH,
    RESCUE_SEPARATION_DEG,
    SCORE_BATCH,
    PredictConfig,
)
from stableplace.predict.filters import (
    agrees_with_cloud_hull,
    prefer_higher_score,
    rescue_uncovered_hull_rests,
    rests_with_margin,
)
from stableplace.predict.grouping import assign_types
from stableplace.predict.orientations import (
    limit_correction,
    lowest_point_plane,
    prune_orientations,
    rest_on_lowest_point,
)
from stableplace.predict.placement import Placement, Prediction
from stableplace.weights import LearnedStages, load_pipeline

#: normalised points (N, 3) → rotations (K, 3, 3): what G does.
Generate = Callable[[torch.Tensor], torch.Tensor]
#: placed normalised clouds (M, N, 3) → scores (M,) in [0, 1]: what D does.
Score = Callable[[torch.Tensor], torch.Tensor]


@dataclass
class NormalisedInput:
    """The cloud as the networks see it: ``points`` (N, 3) = (chosen − centroid) / radius."""

    points: torch.Tensor
    centroid: np.ndarray
    radius: float


@dataclass
class Candidates:
    """Everything D scored for one cloud, before the filters."""

    inputs: NormalisedInput
    raw: torch.Tensor                  # (K, 3, 3) the generator's outputs, all of them
    generated: list[Placement]         # its distinct outputs, placed and scored
    hull: list[Placement]              # the hull proposals, placed and scored
    poses: list[HullPose]              # the cloud hull's stable poses, most probable first
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def all(self) -> list[Placement]:
        return self.generated + self.hull


@contextmanager
def _timed(timings: dict[str, float], name: str):
    start = time.perf_counter()
    yield
    timings[name] = timings.get(name, 0.0) + time.perf_counter() - start


class Pipeline:
    """G → R → D → hull proposals → filters → types for one point cloud at a time.

    Args:
        stages: the trained networks (default: the bundled weights).
        refine: False skips R (the G + D ablation): G's orientation rests on its lowest point.
        generate: replaces G (e.g. random rotations); default G on ``config.noises`` noises.
        score: replaces D (e.g. a constant); default D.
    """

    def __init__(self, stages: LearnedStages | None = None, config: PredictConfig | None = None,
                 device: str = "cpu", refine: bool = True, generate: Generate | None = None,
                 score: Score | None = None):
        self.stages = stages or load_pipeline(device=device)
        self.config = config or PredictConfig()
        self.device = torch.device(device)
        self.refine = refine
        self._generate = generate
        self._score = score
        self._folded: dict[str, tuple[torch.nn.Module, torch.nn.Module]] = {}

    # -- the stages, in order ------------------------------------------------------------

    def normalised_input(self, cloud: PointCloud) -> NormalisedInput:
        rng = np.random.default_rng(self.config.seed)
        points = cloud.points[choose_points(self.stages.points, len(cloud), rng)]
        centroid = cloud.points.mean(axis=0)
        radius = float(np.linalg.norm(points - centroid, axis=1).max())
        tensor = torch.as_tensor((points - centroid) / radius, dtype=torch.float32)
        return NormalisedInput(tensor.to(self.device), centroid, radius)

    @torch.no_grad()
    def generate(self, points: torch.Tensor) -> torch.Tensor:
        """(K, 3, 3) rotations for normalised ``points``: G's outputs on ``config.noises``
        noises, or the injected generator's."""
        if self._generate is not None:
            return self._generate(points)
        generator = torch.Generator(device=self.device).manual_seed(self.config.seed)
        model = self.stages.generator
        noise = model.sample_noise(1, self.config.noises, generator, self.device)
        noise = noise * self.config.noise_scale
        with one_torch_thread():             # 30 ms; and the same rotations on any count
            return model(points[None], noise)[0]

    def distinct(self, rotations: torch.Tensor) -> torch.Tensor:
        """Generated rotations without yaw-equivalent near-duplicates
        (:func:`prune_orientations`)."""
        return rotations[prune_orientations(rotations, self.config.duplicate_deg,
                                            self.config.max_orientations)]

    def generate_distinct(self, points: torch.Tensor) -> torch.Tensor:
        return self.distinct(self.generate(points))

    @torch.no_grad()
    def place(self, points: torch.Tensor, rotations: torch.Tensor, refine: bool | None = None
              ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Refine and align (Eq. 4–6): (M, 3, 3) generated rotations → total rotations,
        translations and placed clouds, all in normalised units (``refine`` defaults to
        the pipeline's setting)."""
        turned = points[None] @ rotations.transpose(1, 2)                     # P_g
        if self.refine if refine is None else refine:
            plane = limit_correction(self.refined_planes(turned), turned,
                                     self.config.max_correction_deg)
        else:  # the turned cloud keeps its orientation
            plane = lowest_point_plane(turned)
        placed, align, translation = align_plane_to_table(turned, plane)
        placed, translation = rest_on_lowest_point(placed, translation)
        return align @ rotations, translation, placed

    @torch.no_grad()
    def refined_planes(self, turned: torch.Tensor) -> torch.Tensor:
        """R's plane vectors v_R (M, 3) of (M, N, 3) turned copies of one normalised cloud.

        The copies are rotations of one cloud, so R samples and groups them once
        (``rigid``, :meth:`stableplace.models.pointnet2.PointNet2PerPoint.forward`)."""
        refiner = self._network("refiner")
        return map_batches(lambda part: refined_plane_vector(part, refiner(part, rigid=True)),
                           turned, REFINE_BATCH)

    @torch.no_grad()
    def score(self, placed: torch.Tensor) -> torch.Tensor:
        """s_D (M,) of placed clouds (M, N, 3), or the injected scorer's."""
        if self._score is not None:
            return self._score(placed)
        inputs = torch.as_tensor(placed_inputs(placed.cpu().numpy(), self.stages.plane_side),
                                 dtype=torch.float32).to(self.device)
        model = self._network("discriminator")
        return map_batches(lambda part: model.score(model(part)), inputs, SCORE_BATCH)

    def _network(self, role: str) -> torch.nn.Module:
        """The prediction copy (:func:`stableplace.models.inference.for_inference`) of
        ``stages.<role>``, made on first use and again if the stage is replaced."""
        network = getattr(self.stages, role)
        source, folded = self._folded.get(role, (None, None))
        if source is not network:
            folded = for_inference(network)
            self._folded[role] = (network, folded)
        return folded

    def hull_poses(self, points: np.ndarray, centroid: np.ndarray) -> list[HullPose]:
        """The cloud hull's stable poses, if the agreement or the proposals use them."""
        if self.config.hull_agreement_deg <= 0 and self.config.hull_proposals <= 0:
            return []
        return cloud_hull_poses(points, centroid)

    @torch.no_grad()
    def hull_candidates(self, inputs: NormalisedInput, poses: list[HullPose]
                        ) -> list[Placement]:
        """The ``config.hull_proposals`` most probable hull poses as candidates: turned like
        one of G's outputs, resting on the sampled cloud's lowest point, scored.

        The hull's faces are the shape's candidate rests G may miss (it puts most outputs
        on the observed type); D still decides.
        """
        placed = self._hull_placed(inputs, poses)
        return [] if placed is None else self._hull_placements(*placed, self.score(placed[3]),
                                                               inputs)

    def _hull_placed(self, inputs: NormalisedInput, poses: list[HullPose]
                     ) -> tuple[torch.Tensor, ...] | None:
        """(rotations, total rotations, translations, placed clouds) of the hull proposals
        (:meth:`hull_candidates`), or None for none."""
        poses = poses[:max(self.config.hull_proposals, 0)]
        if not poses:
            return None
        rotations = torch.as_tensor(np.stack([pose.rotation for pose in poses]),
                                    dtype=torch.float32, device=inputs.points.device)
        return (rotations, *self.place(inputs.points, rotations, refine=False))

    def _hull_placements(self, rotations, total, translation, placed, scores,
                         inputs: NormalisedInput) -> list[Placement]:
        out = self.placements(rotations, total, translation, scores, inputs)
        for placement in out:
            placement.origin = "hull"
        return out

    def candidates(self, cloud: PointCloud) -> Candidates:
        """Stages 1–5: every placement D scores for ``cloud``, with the timings.

        D scores all of them in one pass: R's refinements, G's own orientations where
        they differ from those, and the hull proposals."""
        timings: dict[str, float] = {}
        with _timed(timings, "generate"):
            inputs = self.normalised_input(cloud)
            raw = self.generate(inputs.points)
            distinct = self.distinct(raw)
        with _timed(timings, "refine"):
            total, translation, placed = self.place(inputs.points, distinct)
            plain = None
            if self.refine and self.config.unrefined_when_preferred:
                # G's own orientation replaces R's refinement where D scores it higher.
                plain = self.place(inputs.points, distinct, refine=False)
        with _timed(timings, "hull"):
            poses = self.hull_poses(cloud.points, inputs.centroid)
            hull = self._hull_placed(inputs, poses)
        with _timed(timings, "discriminate"):
            clouds = [placed]
            if plain is not None:
                # Where R's tilt was refused (limit_correction) both are the same cloud.
                differs = (plain[2] != placed).flatten(1).any(dim=1)
                clouds.append(plain[2][differs])
            if hull is not None:
                clouds.append(hull[3])
            scores = self.score(torch.cat(clouds)).split([len(c) for c in clouds])
            refined_scores = scores[0]
            if plain is not None:
                plain_scores = refined_scores.clone()
                plain_scores[differs] = scores[1]
                total, translation, refined_scores = prefer_higher_score(
                    (total, translation, refined_scores),
                    (plain[0], plain[1], plain_scores))
            generated = self.placements(distinct, total, translation, refined_scores, inputs)
            hull = [] if hull is None else self._hull_placements(*hull, scores[-1], inputs)
        return Candidates(inputs, raw, generated, hull, poses, timings)

    def predict(self, cloud: PointCloud) -> Prediction:
        """Placements of the object a world-frame cloud shows (:mod:`stableplace.predict`)."""
        candidates = self.candidates(cloud)
        with _timed(candidates.timings, "types"):
            prediction = self.select(candidates.all, candidates.inputs.centroid, cloud.points,
                                     candidates.poses)
        prediction.timings = candidates.timings
        prediction.input_points = cloud.points
        return prediction

    # -- helpers -------------------------------------------------------------------------

    @staticmethod
    def placements(generated: torch.Tensor, total: torch.Tensor, translation: torch.Tensor,
                   scores: torch.Tensor, inputs: NormalisedInput) -> list[Placement]:
        """World-frame placements from the normalised outputs of :meth:`place`."""
        centroid = inputs.centroid
        heights = inputs.radius * translation[:, 2].cpu().numpy()
        return [Placement(rotation, np.array([centroid[0], centroid[1], height]), float(score),
                          -1, gen, centroid=centroid)
                for rotation, height, score, gen in zip(total.cpu().numpy(), heights,
                                                        scores.cpu().numpy(),
                                                        generated.cpu().numpy())]

    def select(self, placements: list[Placement], centroid: np.ndarray,
               points: np.ndarray | None = None, poses: list[HullPose] | None = None
               ) -> Prediction:
        """Stages 6–7: the filters, then types.

        Kept: placements scored above ``config.score_threshold`` that agree with the cloud's
        hull (its ``poses`` are computed from the world-frame cloud ``points`` when not
        given) and rest on it with a margin; each of these two is a veto that never drops
        every placement. Then hull proposals D doubts that nothing kept covers are rescued.
        Types group the kept placements (with ``points``, symmetric copies are one type).
        """
        config = self.config
        kept = [p for p in placements if p.score > config.score_threshold]
        judged = points is not None and config.hull_agreement_deg > 0
        if judged and poses is None:
            poses = cloud_hull_poses(points, centroid)
        # The margin is that of the hull pose a placement agrees with: judged only with
        # the agreement on.
        steady = rests_with_margin(placements, poses if judged else [],
                                   config.hull_agreement_deg, config.min_hull_tip_deg)
        steady_ids = {id(p) for p, ok in zip(placements, steady) if ok}
        if judged and kept:
            agree = agrees_with_cloud_hull(kept, poses, config.hull_agreement_deg)
            # The partial cloud's hull can lack the face a part rests on.
            if agree.any():
                kept = [p for p, ok in zip(kept, agree) if ok]
            if any(id(p) in steady_ids for p in kept):
                kept = [p for p in kept if id(p) in steady_ids]
        candidates = [p for p in placements if id(p) in steady_ids]
        kept += rescue_uncovered_hull_rests(kept, candidates, config.hull_rescue_threshold,
                                            config.score_threshold, RESCUE_SEPARATION_DEG)
        kept_ids = {id(p) for p in kept}
        kept.sort(key=lambda p: -p.score)
        rejected = sorted((p for p in placements if id(p) not in kept_ids),
                          key=lambda p: -p.score)
        axis = assign_types(kept, centroid, points, config.revolution_merge_deg, config.seed)
        return Prediction(kept, rejected, centroid, {}, axis=axis)
