"""Point cloud → stable placements: G → R → D → placement types (paper Sec. III).

The predictor only sees the cloud. Every placement is a rigid motion of the *observed*
configuration: a world point p of the input goes to ``rotation @ (p − c) + position``
with c the input cloud's centroid, so the cloud (and the object it shows) rests on the
table z = 0 and keeps its centroid's xy. If the object's pose at observation (R_in, t_in)
is known, the placed object pose is (rotation·R_in, rotation·(t_in − c) + position).

Types: placements whose gravity directions in the input cloud's frame,
u = rotationᵀ·(0, 0, −1), agree are one type up to a yaw (DESIGN §1); they are grouped
with MeanShift like the ground truth (:mod:`stableplace.dataset.types`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from stableplace.dataset.samples import choose_points, placed_input
from stableplace.dataset.types import (DEFAULT_BANDWIDTH, ShapeComparer, cluster_directions,
                                       merge_symmetric)
from stableplace.geometry.planes import align_plane_to_table
from stableplace.geometry.pointcloud import PointCloud
from stableplace.geometry.revolution import RevolutionAxis, revolution_axis
from stableplace.geometry.stable_poses import HullPose, cloud_hull_poses
from stableplace.models.losses import refined_plane_vector
from stableplace.weights import LearnedStages, load_pipeline

#: Paper Sec. III-C: placements scored above this by D are kept.
SCORE_THRESHOLD = 0.92


@dataclass(frozen=True)
class PredictConfig:
    noises: int = 1024                 # G's outputs per cloud (paper: 1024)
    # Standard deviation of G's input noise (trained with 1). Wider draws reach G's rarer
    # outputs; 1.5 and 2 did not help on the validation sets (docs/results.md attempt 21).
    noise_scale: float = 1.0
    points: int = 1024                 # points fed to the networks
    # G outputs whose gravity directions are closer than duplicate_deg are refined once; at
    # most max_orientations go to R and D. 10° rather than 3°: on the 22 validation parts
    # of the training split, diversity 64.4 → 75.6 %, accuracy 90.3 → 87.6 % (G puts most
    # outputs on the observed type; finer de-duplication fills the 64 with them).
    duplicate_deg: float = 10.0
    max_orientations: int = 64
    score_threshold: float = SCORE_THRESHOLD
    batch_size: int = 64               # orientations per R / D batch
    bandwidth: float = DEFAULT_BANDWIDTH
    plane_side: int = 16
    max_correction_deg: float = 30.0   # R may tilt G's output by at most this (else kept as is)
    # A cloud that is a body of revolution (geometry.revolution): clusters whose gravity
    # directions make angles with its axis this close are one type (0: off).
    revolution_merge_deg: float = 10.0
    # D also scores G's own orientation (resting on its lowest point) and keeps it where it
    # scores higher than R's refinement (:func:`prefer_higher_score`).
    unrefined_when_preferred: bool = True
    # A kept placement must lie within this angle of a quasi-static stable pose of the
    # observed cloud's convex hull (:func:`agrees_with_cloud_hull`; 0: off).
    hull_agreement_deg: float = 10.0
    # D also scores the most probable stable poses of the cloud's hull, each resting on the
    # cloud's lowest point, as candidates beside G's (:meth:`Pipeline.hull_candidates`;
    # 0: none).
    hull_proposals: int = 32
    # A hull proposal D doubts (score in (hull_rescue_threshold, score_threshold]) is kept
    # when no kept placement lies within hull_rescue_separation_deg of it
    # (:func:`rescue_uncovered_hull_rests`; a threshold ≥ score_threshold: never).
    hull_rescue_threshold: float = 0.5
    hull_rescue_separation_deg: float = 15.0
    # A kept or rescued placement whose nearest stable pose of the cloud's hull (within
    # hull_agreement_deg) tips over at under this angle is dropped
    # (:func:`rests_with_margin`; 0: off). 2° chosen on 36 random objects and 36 catalog
    # parts (docs/prediction.md): accuracy 86.6 → 91.8 % on the former, one rare type
    # lost on the latter.
    min_hull_tip_deg: float = 2.0
    seed: int = 0


@dataclass
class Placement:
    rotation: np.ndarray     # (3, 3) about the input cloud's centroid
    position: np.ndarray     # (3,)
    score: float             # s_D
    type: int                # −1 for placements below the threshold
    generated: np.ndarray = field(repr=False)  # G's rotation before refinement
    cluster: int = -1        # gravity-direction cluster; a type holds one or more
    origin: str = "generator"   # or "hull": a stable pose of the cloud's hull D scored

    @property
    def down(self) -> np.ndarray:
        """Gravity direction in the input cloud's frame."""
        return self.rotation.T @ np.array([0.0, 0.0, -1.0])

    def to_dict(self) -> dict:
        return {"rotation": np.round(self.rotation, 8).tolist(),
                "position": np.round(self.position, 8).tolist(),
                "score": round(float(self.score), 6), "type": int(self.type),
                "origin": self.origin}


@dataclass
class Prediction:
    placements: list[Placement]          # kept placements, by decreasing score
    rejected: list[Placement]            # below the threshold or off the hull; best first
    centroid: np.ndarray
    timings: dict[str, float]
    input_points: np.ndarray | None = field(default=None, repr=False)  # the world-frame cloud
    #: The cloud's axis of revolution (input frame) when it is a body of revolution.
    axis: RevolutionAxis | None = None

    def types(self) -> list[dict]:
        """Per type: id, count, best score, gravity direction (input frame) of its best
        cluster, and ``downs``: one per gravity-direction cluster it holds (several when
        the cloud shows the placements are one shape turned, e.g. the rolls of a pin)."""
        out = []
        for type_id in sorted({p.type for p in self.placements}):
            members = [p for p in self.placements if p.type == type_id]
            downs = []
            for cluster in dict.fromkeys(p.cluster for p in members):   # best first
                down = np.mean([p.down for p in members if p.cluster == cluster], axis=0)
                downs.append(np.round(down / np.linalg.norm(down), 6).tolist())
            out.append({"id": type_id, "count": len(members),
                        "score": round(max(p.score for p in members), 6),
                        "down": downs[0], "downs": downs})
        return out


def placed_object_pose(placement: Placement, centroid: np.ndarray, rotation_in: np.ndarray,
                       position_in: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Object pose of a placement, given the pose (R_in, t_in) the input cloud showed."""
    rotation = placement.rotation @ rotation_in
    position = placement.rotation @ (np.asarray(position_in) - centroid) + placement.position
    return rotation, position


def verify(obj, prediction: Prediction, rotation_in: np.ndarray, position_in: np.ndarray,
           placements: list[Placement] | None = None) -> list[bool]:
    """Simulate each placement of a known object and apply the 10° / 2 cm criterion."""
    from stableplace.sim.stability import check_placement
    from stableplace.sim.world import World
    results = []
    with World() as world:
        body = world.add_object(obj)
        for placement in prediction.placements if placements is None else placements:
            rotation, position = placed_object_pose(placement, prediction.centroid,
                                                    rotation_in, position_in)
            results.append(check_placement(world, body, rotation, position).stable)
    return results


def limit_correction(plane: torch.Tensor, turned: torch.Tensor, max_deg: float
                     ) -> torch.Tensor:
    """Replace R's plane by the lowest-point plane where it tilts G's output by > max_deg.

    R is trained to correct tilts of up to 15° (like G's errors). On thin parts (washers)
    the plane passes near the centroid, |v_R| is small and its direction unreliable: R's
    tilts then reach 40–60°, and those placements are almost never stable, so G's own
    orientation is kept for them.
    """
    cosine = -plane[:, 2] / torch.linalg.vector_norm(plane, dim=-1).clamp_min(1e-9)
    wild = cosine < np.cos(np.deg2rad(max_deg))
    if wild.any():
        plane = plane.clone()
        plane[wild] = lowest_point_plane(turned[wild])
    return plane


def lowest_point_plane(turned: torch.Tensor) -> torch.Tensor:
    """v of the horizontal plane through each cloud's lowest point: no tilt at all."""
    plane = torch.zeros(len(turned), 3, dtype=turned.dtype, device=turned.device)
    plane[:, 2] = turned[..., 2].min(dim=-1).values
    return plane


def rest_on_lowest_point(placed: torch.Tensor, translation: torch.Tensor
                         ) -> tuple[torch.Tensor, torch.Tensor]:
    """Shift aligned clouds (M, N, 3) vertically so their lowest point is on z = 0.

    Eq. (6) puts R's auxiliary plane on the table, but the plane's offset |v_R| is the
    least precise part of R's output (about 0.13 radius units on validation objects), so
    the aligned cloud may sink into the table or float above it. A rigid object can do
    neither: R decides the orientation, the lowest point decides the height. D is trained
    on clouds that rest on their lowest point, so this also keeps its input in distribution.
    """
    lift = -placed[..., 2].min(dim=-1).values
    placed = placed.clone()
    placed[..., 2] += lift[:, None]
    translation = translation.clone()
    translation[:, 2] += lift
    return placed, translation


def gravity_directions(rotations: torch.Tensor) -> torch.Tensor:
    """u = Rᵀ·(0, 0, −1) of (M, 3, 3) rotations: what decides a placement's type."""
    return -rotations[..., 2, :]


def prune_orientations(rotations: torch.Tensor, min_deg: float, max_count: int) -> torch.Tensor:
    """Indices of at most ``max_count`` generated rotations without near-duplicates.

    A placement's type and stability do not change with a yaw (DESIGN §1), and R and D see
    the same cloud up to a yaw, so two outputs with close gravity directions are refined and
    scored alike. Going through G's outputs in their order (they come from i.i.d. noises,
    so the order is random), an output is kept unless a kept one lies within ``min_deg``;
    the pass stops at ``max_count``. Unlike farthest point sampling this keeps G's density:
    its dense clusters at the object's types stay well represented and its sparse outliers
    do not crowd them out.
    """
    down = gravity_directions(rotations)
    close = (down @ down.T) > np.cos(np.deg2rad(min_deg))
    keep: list[int] = []
    taken = torch.zeros(len(down), dtype=torch.bool, device=down.device)
    for index in range(len(down)):
        if len(keep) == max_count:
            break
        if not taken[index]:
            keep.append(index)
            taken |= close[index]
    return torch.tensor(keep, dtype=torch.long, device=down.device)


def agrees_with_cloud_hull(placements: list[Placement], poses: list[HullPose],
                           max_deg: float) -> np.ndarray:
    """(P,) mask of placements whose gravity direction lies within ``max_deg`` of one of
    ``poses``, the quasi-static stable poses of the observed cloud's convex hull
    (:func:`stableplace.geometry.stable_poses.cloud_hull_poses`).

    Resting depends only on the hull and the centre of mass; D judges the placed cloud
    and, on shapes unlike its training parts, gave ≥ 0.92 to placements the hull says
    cannot rest (a part propped on an edge). Measured on the 22 validation parts: of the
    kept placements farther than 10° from every hull pose, 11 of 14 were unstable. Round
    sides pass: the facets of a cloud's hull lie densely around them. Without poses (a
    flat cloud has no hull volume) everything passes. (:meth:`Pipeline.select` keeps D's
    placements when none agrees.)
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
    that near, and every placement when there are no poses, pass: this judges margins,
    not agreement (:func:`agrees_with_cloud_hull`).

    A marginal rest is where the cloud's estimate and D are least to be trusted: a few
    degrees of R's error or of the release turn it into a fall, and the hull's centroid
    is only an estimate of the centre of mass.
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
    """Hull proposals scored in (low, high] whose gravity direction is farther than
    ``separation_deg`` from every kept placement (and every one rescued before it), best
    first: the rests only the hull saw, which D doubts but does not reject.

    D is under-confident on shapes unlike its training parts: on 36 new parts in the test
    split's ranges (the held-out categories among them), 71 % of the stable faces the hull
    proposed for flanged block bearings scored 0.5–0.92 by D, 5 % above; over all 36
    parts, 83 % of the faces scored 0.5–0.92 were stable. A face no kept placement covers
    is worth a doubtful score; one beside a kept placement adds nothing but risk.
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


def prefer_higher_score(refined: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
                        unrefined: tuple[torch.Tensor, torch.Tensor, torch.Tensor]
                        ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per orientation, the (rotation, translation, score) of whichever of R's refinement
    and G's own orientation D scores higher.

    R was trained on the training categories' parts; on a part unlike them (the held-out
    categories) its correction can tilt a good orientation of G off its face. D judges the
    placed cloud as it is, so it can tell which of the two rests.
    """
    better = unrefined[2] > refined[2]
    return tuple(torch.where(better.view(-1, *([1] * (a.dim() - 1))), b, a)
                 for a, b in zip(refined, unrefined))


class Pipeline:
    """G → R → D → types for one point cloud at a time (batched inside)."""

    def __init__(self, stages: LearnedStages | None = None, config: PredictConfig | None = None,
                 device: str = "cpu", refine: bool = True):
        self.stages = stages or load_pipeline(device=device)
        self.config = config or PredictConfig()
        self.device = torch.device(device)
        self.refine = refine

    def normalised_input(self, cloud: PointCloud) -> tuple[torch.Tensor, np.ndarray, float]:
        rng = np.random.default_rng(self.config.seed)
        points = cloud.points[choose_points(self.config.points, len(cloud), rng)]
        centroid = cloud.points.mean(axis=0)
        radius = float(np.linalg.norm(points - centroid, axis=1).max())
        tensor = torch.as_tensor((points - centroid) / radius, dtype=torch.float32)
        return tensor.to(self.device), centroid, radius

    @torch.no_grad()
    def generate(self, points: torch.Tensor) -> torch.Tensor:
        generator = torch.Generator(device=self.device).manual_seed(self.config.seed)
        model = self.stages.generator
        noise = model.sample_noise(1, self.config.noises, generator, self.device)
        noise = noise * self.config.noise_scale
        return model(points[None], noise)[0]

    def generate_distinct(self, points: torch.Tensor) -> torch.Tensor:
        """G's outputs without yaw-equivalent near-duplicates (:func:`prune_orientations`)."""
        generated = self.generate(points)
        return generated[prune_orientations(generated, self.config.duplicate_deg,
                                            self.config.max_orientations)]

    @torch.no_grad()
    def place(self, points: torch.Tensor, rotations: torch.Tensor, refine: bool | None = None
              ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Refine and align (Eq. 4–6): (M, 3, 3) generated rotations → total rotations,
        translations and placed clouds, all in normalised units (``refine`` defaults to
        the pipeline's setting)."""
        turned = points[None] @ rotations.transpose(1, 2)                     # P_g
        if self.refine if refine is None else refine:
            plane = torch.cat([refined_plane_vector(chunk, self.stages.refiner(chunk))
                               for chunk in turned.split(self.config.batch_size)])
            plane = limit_correction(plane, turned, self.config.max_correction_deg)
        else:  # G + D ablation: the turned cloud keeps its orientation
            plane = lowest_point_plane(turned)
        placed, align, translation = align_plane_to_table(turned, plane)
        placed, translation = rest_on_lowest_point(placed, translation)
        return align @ rotations, translation, placed

    @torch.no_grad()
    def score(self, placed: torch.Tensor, discriminator: torch.nn.Module | None = None
              ) -> torch.Tensor:
        """s_D of placed clouds (M, N, 3); ``discriminator`` defaults to the pipeline's D."""
        inputs = torch.stack([torch.as_tensor(placed_input(cloud, self.config.plane_side),
                                              dtype=torch.float32)
                              for cloud in placed.cpu().numpy()]).to(self.device)
        model = discriminator or self.stages.discriminator
        return torch.cat([model.score(model(chunk))
                          for chunk in inputs.split(self.config.batch_size)])

    def predict(self, cloud: PointCloud) -> Prediction:
        """Placements of the object a world-frame cloud shows (see the module docstring)."""
        timings = {}
        start = time.perf_counter()
        points, centroid, radius = self.normalised_input(cloud)
        generated = self.generate_distinct(points)
        timings["generate"] = time.perf_counter() - start
        start = time.perf_counter()
        total, translation, placed = self.place(points, generated)
        timings["refine"] = time.perf_counter() - start
        start = time.perf_counter()
        scores = self.score(placed)
        if self.refine and self.config.unrefined_when_preferred:
            plain_total, plain_translation, plain_placed = self.place(points, generated, False)
            total, translation, scores = prefer_higher_score(
                (total, translation, scores),
                (plain_total, plain_translation, self.score(plain_placed)))
        timings["discriminate"] = time.perf_counter() - start
        start = time.perf_counter()
        placements = self.placements(generated, total, translation, scores, centroid, radius)
        poses = self.hull_poses(cloud.points, centroid)
        placements += self.hull_candidates(points, poses, centroid, radius)
        timings["hull"] = time.perf_counter() - start
        start = time.perf_counter()
        prediction = self.select(placements, centroid, cloud.points, poses)
        timings["types"] = time.perf_counter() - start
        prediction.timings = timings
        prediction.input_points = cloud.points
        return prediction

    @staticmethod
    def placements(generated: torch.Tensor, total: torch.Tensor, translation: torch.Tensor,
                   scores: torch.Tensor, centroid: np.ndarray, radius: float
                   ) -> list[Placement]:
        """World-frame placements from the normalised outputs of :meth:`place`."""
        heights = radius * translation[:, 2].cpu().numpy()
        return [Placement(rotation, np.array([centroid[0], centroid[1], height]), float(score),
                          -1, gen)
                for rotation, height, score, gen in zip(total.cpu().numpy(), heights,
                                                        scores.cpu().numpy(),
                                                        generated.cpu().numpy())]

    def hull_poses(self, points: np.ndarray, centroid: np.ndarray) -> list[HullPose]:
        """The cloud hull's stable poses, if the agreement or the proposals use them."""
        if self.config.hull_agreement_deg <= 0 and self.config.hull_proposals <= 0:
            return []
        return cloud_hull_poses(points, centroid)

    @torch.no_grad()
    def hull_candidates(self, points: torch.Tensor, poses: list[HullPose],
                        centroid: np.ndarray, radius: float,
                        discriminator: torch.nn.Module | None = None) -> list[Placement]:
        """The ``config.hull_proposals`` most probable hull poses as candidates: turned like
        one of G's outputs, resting on the sampled cloud's lowest point, scored by D
        (``discriminator``, default the pipeline's). ``points``: the normalised input.

        G puts most of its outputs on the observed type (a square nut: 769 of 1024 on one
        side, 5 on the other) and D's threshold keeps few of the rest on unfamiliar shapes;
        the hull's faces are the shape's other candidate rests, and D still decides.
        """
        poses = poses[:max(self.config.hull_proposals, 0)]
        if not poses:
            return []
        rotations = torch.as_tensor(np.stack([pose.rotation for pose in poses]),
                                    dtype=torch.float32, device=points.device)
        total, translation, placed = self.place(points, rotations, refine=False)
        scores = self.score(placed, discriminator)
        out = self.placements(rotations, total, translation, scores, centroid, radius)
        for placement in out:
            placement.origin = "hull"
        return out

    def select(self, placements: list[Placement], centroid: np.ndarray,
               points: np.ndarray | None = None, poses: list[HullPose] | None = None
               ) -> Prediction:
        """Keep the placements above the score threshold that agree with the cloud's hull
        (:func:`agrees_with_cloud_hull`; its ``poses`` are computed from ``points`` when
        not given) and group them into types (with the input cloud ``points``, symmetric
        copies become one type)."""
        kept = [p for p in placements if p.score > self.config.score_threshold]
        judged = points is not None and self.config.hull_agreement_deg > 0
        if judged and poses is None:
            poses = cloud_hull_poses(points, centroid)
        # The margin is that of the hull pose a placement agrees with: judged only with
        # the agreement on.
        steady = rests_with_margin(placements, poses if judged else [],
                                   self.config.hull_agreement_deg, self.config.min_hull_tip_deg)
        steady_ids = {id(p) for p, ok in zip(placements, steady) if ok}
        if judged and kept:
            agree = agrees_with_cloud_hull(kept, poses, self.config.hull_agreement_deg)
            # A veto, never the last word: with none agreeing, D's placements stay (the
            # partial cloud's hull can lack the face a part rests on).
            if agree.any():
                kept = [p for p, ok in zip(kept, agree) if ok]
            if any(id(p) in steady_ids for p in kept):     # a veto again, likewise
                kept = [p for p in kept if id(p) in steady_ids]
        candidates = [p for p in placements if id(p) in steady_ids]
        kept += rescue_uncovered_hull_rests(kept, candidates, self.config.hull_rescue_threshold,
                                            self.config.score_threshold,
                                            self.config.hull_rescue_separation_deg)
        kept_ids = {id(p) for p in kept}
        kept.sort(key=lambda p: -p.score)
        rejected = sorted((p for p in placements if id(p) not in kept_ids),
                          key=lambda p: -p.score)
        axis = self._assign_types(kept, centroid, points)
        return Prediction(kept, rejected, centroid, {}, axis=axis)

    def _assign_types(self, placements: list[Placement], centroid: np.ndarray,
                      points: np.ndarray | None) -> RevolutionAxis | None:
        """Types as the ground truth defines them (``dataset.types``): MeanShift over the
        gravity directions, then clusters whose placed clouds coincide up to a yaw are one
        type (a square nut's four sides). The partial cloud hides half of a part lying
        on the table, so the rolls of a pin do not coincide as clouds: when the cloud is a
        body of revolution, clusters at the same angle to its axis are one type too.
        Returns that axis (None when there is none or no cloud)."""
        if not placements:
            return None
        labels = cluster_directions(np.stack([p.down for p in placements]),
                                    self.config.bandwidth)
        # Clusters and types are numbered by their best score, like the placements.
        clusters = {label: rank for rank, label in enumerate(dict.fromkeys(labels))}
        groups = list(range(len(clusters)))
        # The axis also matters with a single cluster: regrasping asks whether the part
        # lies in that type at another roll.
        axis = revolution_axis(points, np.random.default_rng(self.config.seed)) \
            if points is not None and self.config.revolution_merge_deg > 0 else None
        if points is not None and len(clusters) > 1:
            best = {}
            for placement, label in zip(placements, labels):
                best.setdefault(clusters[label], placement)
            comparer = ShapeComparer.of_cloud(np.asarray(points) - centroid,
                                              np.random.default_rng(self.config.seed))
            same_angle = None
            if axis is not None:
                angles = [axis.angle_to(best[c].down) for c in range(len(best))]
                tolerance = np.deg2rad(self.config.revolution_merge_deg)

                def same_angle(i: int, j: int) -> bool:
                    return abs(angles[i] - angles[j]) <= tolerance

            groups = merge_symmetric(comparer, [best[c].rotation for c in range(len(best))],
                                     also_same=same_angle)
        for placement, label in zip(placements, labels):
            placement.cluster = clusters[label]
            placement.type = groups[clusters[label]]
        return axis

