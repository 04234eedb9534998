"""The nine methods of the evaluation and the placements each selects for one cloud.

Learned (paper Sec. V-A, all with the same R, D and threshold unless named):
``ours`` G+R+D; ``g_random`` G_random (Euler angles uniform in [−π, π]) +R+D; ``g_cd`` and
``g_l2g`` the baseline generators +R+D; ``no_refine`` G+D; ``d_pn2`` G+R+D_PN2; ``d_random``
G+R with a random choice instead of D. Analytic (not in the paper, :mod:`.hull`):
``hull_cloud`` and ``hull_mesh``.

Selection, the same for every method: at most ``select`` placements per object (default
10). Learned methods choose among the placements scored above 0.92, grouped into types
like :class:`stableplace.predict.Pipeline` does, taking the best of each type in turn (best
types first, those 15° or more from every placement chosen before the others) so that a
selection shows the variety a regrasp needs (:func:`select_by_type`); ``d_random`` draws at
random among all refined placements; the hull methods take their faces, each its own
type, by decreasing quasi-static probability in the same way.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from stableplace.errors import StableplaceError
from stableplace.evaluate import hull
from stableplace.evaluate.metrics import TYPE_MATCH_DEG
from stableplace.geometry.pointcloud import PointCloud
from stableplace.geometry.pose import Pose
from stableplace.predict import Pipeline, Placement, PredictConfig, gravity_directions
from stableplace.training.checkpoints import load_model
from stableplace.weights import stages_of, weight_folder

METHODS = ("ours", "g_random", "g_cd", "g_l2g", "no_refine", "d_pn2", "d_random",
           "hull_cloud", "hull_mesh")

#: Which generator each learned method uses (None: G_random).
GENERATOR_OF = {"ours": "generator", "no_refine": "generator", "d_pn2": "generator",
                "d_random": "generator", "g_cd": "generator_cd", "g_l2g": "generator_l2g",
                "g_random": None}


def check_methods(methods: list[str]) -> list[str]:
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise StableplaceError(f"unknown method(s) {', '.join(unknown)}; known: "
                               f"{', '.join(METHODS)}")
    return list(dict.fromkeys(methods))


@dataclass
class MethodOutput:
    """What one method proposes for one cloud."""

    selected: list[Placement]                       # in selection order
    generated_down: np.ndarray | None = None        # G's raw outputs, object frame (d_to)
    extra: dict = field(default_factory=dict)


def select_by_type(kept: list[Placement], count: int,
                   distinct_deg: float = TYPE_MATCH_DEG) -> list[Placement]:
    """Best of each type in turn (types by their best score) until ``count`` are chosen.

    Within a round, the types whose candidate lies at least ``distinct_deg`` (gravity
    directions) from every placement chosen so far go first: two predicted types that
    are one rest of the part split in two by the clustering (a clump of blocks' faces a
    few degrees apart) would otherwise take two places of a short selection.
    """
    queues: dict[int, list[Placement]] = {}
    for placement in sorted(kept, key=lambda p: -p.score):
        queues.setdefault(placement.type, []).append(placement)
    limit = np.cos(np.deg2rad(distinct_deg))
    chosen: list[Placement] = []

    def distinct(placement: Placement) -> bool:
        return all(float(placement.down @ c.down) < limit for c in chosen)

    while len(chosen) < count and any(queues.values()):
        heads = [queue for queue in queues.values() if queue]
        later = []
        for queue in heads:
            if len(chosen) < count and distinct(queue[0]):
                chosen.append(queue.pop(0))
            else:
                later.append(queue)
        for queue in later:
            if len(chosen) < count:
                chosen.append(queue.pop(0))
    return chosen


def random_rotations_euler(count: int, rng: np.random.Generator) -> np.ndarray:
    """G_random of the paper: Euler angles drawn uniformly in [−π, π] (not uniform on SO(3))."""
    angles = rng.uniform(-np.pi, np.pi, (count, 3))
    return Rotation.from_euler("xyz", angles).as_matrix()


class MethodRunner:
    """Loads the networks the chosen methods need once and runs them on clouds, each as
    the one :class:`stableplace.predict.Pipeline` with its own stages injected."""

    def __init__(self, methods: list[str], weights: Path | None = None,
                 config: PredictConfig | None = None, select: int = 10, device: str = "cpu"):
        self.methods = check_methods(methods)
        self.config = config or PredictConfig()
        self.select = select
        self.device = device
        needed = {GENERATOR_OF[m] for m in self.methods if m in GENERATOR_OF} - {None}
        needed |= {"refiner", "discriminator"} if set(self.methods) & set(GENERATOR_OF) else set()
        if "d_pn2" in self.methods:
            needed.add("discriminator_pn2")
        if "g_random" in self.methods:
            needed.add("generator")   # only as a stand-in in the pipeline object
        self.models = {name: load_model(weight_folder(name, weights), device)
                       for name in sorted(needed)}

    def pipeline(self, method: str, rng: np.random.Generator) -> Pipeline:
        """The product's pipeline with ``method``'s generator, refiner and discriminator;
        G_random and D_random draw from ``rng``."""
        names = {"generator": GENERATOR_OF[method] or "generator", "refiner": "refiner",
                 "discriminator": "discriminator_pn2" if method == "d_pn2" else "discriminator"}
        stages = stages_of({role: self.models[name][0] for role, name in names.items()},
                           {role: self.models[name][1] for role, name in names.items()}, {})
        generate = score = None
        if GENERATOR_OF[method] is None:
            def generate(points: torch.Tensor) -> torch.Tensor:
                return torch.as_tensor(random_rotations_euler(self.config.noises, rng),
                                       dtype=torch.float32, device=points.device)
        if method == "d_random":
            def score(placed: torch.Tensor) -> torch.Tensor:
                return torch.ones(len(placed))
        return Pipeline(stages, self.config, self.device, refine=method != "no_refine",
                        generate=generate, score=score)

    def run(self, cloud: PointCloud, pose_in: Pose, obj, rng: np.random.Generator,
            methods: list[str] | None = None) -> dict[str, MethodOutput]:
        """The chosen methods (default: all the runner loaded) on one observed cloud of
        ``obj`` at pose ``pose_in``.

        The random methods draw from ``rng`` in the runner's method order, so a run of the same
        methods repeats exactly; methods added to a finished evaluation get other draws.
        """
        chosen = [m for m in self.methods if methods is None or m in methods]
        outputs: dict[str, MethodOutput] = {}
        for method in (m for m in chosen if m in GENERATOR_OF):
            outputs[method] = self._learned(method, cloud, pose_in, rng)
        if "hull_cloud" in chosen:
            shape, com = hull.cloud_hull_and_com(cloud.points)
            placements = hull.hull_placements(shape, com, cloud.points.mean(axis=0))
            outputs["hull_cloud"] = MethodOutput(select_by_type(placements, self.select))
        if "hull_mesh" in chosen:
            to_object = pose_in.inverse()
            placements = hull.hull_placements(obj.mesh, obj.com, cloud.points.mean(axis=0),
                                              (to_object.rotation, to_object.translation))
            outputs["hull_mesh"] = MethodOutput(select_by_type(placements, self.select))
        return outputs

    def _learned(self, method: str, cloud: PointCloud, pose_in: Pose,
                 rng: np.random.Generator) -> MethodOutput:
        pipeline = self.pipeline(method, rng)
        candidates = pipeline.candidates(cloud)
        if method == "d_random":
            order = rng.permutation(len(candidates.generated))[:self.select]
            selected = [candidates.generated[i] for i in order]
        else:
            kept = pipeline.select(candidates.all, candidates.inputs.centroid, cloud.points,
                                   candidates.poses).placements
            selected = select_by_type(kept, self.select)
        extra = {"candidates": len(candidates.generated)}
        if method in ("ours", "d_pn2"):
            extra["all"] = candidates.generated        # for the precision–recall curves
        # G's raw outputs' gravity directions in the object frame: R_inᵀ u per row.
        down = gravity_directions(candidates.raw).cpu().numpy() @ pose_in.rotation
        return MethodOutput(selected, down, extra)


def prediction_config(noises: int, seed: int, hull_proposals: int | None = None
                      ) -> PredictConfig:
    """The pipeline's settings with the evaluation's noises and seed; ``hull_proposals``
    (None: the pipeline's default) 0 gives the paper's candidates, G's alone."""
    config = replace(PredictConfig(), noises=noises, seed=seed)
    return config if hull_proposals is None else replace(config, hull_proposals=hull_proposals)
