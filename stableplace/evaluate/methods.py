"""The nine methods of the evaluation and the placements each selects for one cloud.

Learned (paper Sec. V-A, all with the same R, D and threshold unless named):
``ours`` G+R+D; ``g_random`` G_random (Euler angles uniform in [−π, π]) +R+D; ``g_cd`` and
``g_l2g`` the baseline generators +R+D; ``no_refine`` G+D; ``d_pn2`` G+R+D_PN2; ``d_random``
G+R with a random choice instead of D. Analytic (not in the paper, :mod:`.hull`):
``hull_cloud`` and ``hull_mesh``.

Selection, the same for every method: at most ``select`` placements per object (default
10). Learned methods choose among the placements scored above 0.92, grouped into types
like :class:`stableplace.predict.Pipeline` does, taking the best of each type in turn (best
types first) so that a selection shows the variety a regrasp needs; ``d_random`` draws at
random among all refined placements; the hull methods take their faces by decreasing
quasi-static probability.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from stableplace.errors import StableplaceError
from stableplace.evaluate import hull
from stableplace.geometry.pointcloud import PointCloud
from stableplace.predict import (Pipeline, Placement, PredictConfig, gravity_directions,
                                 prefer_higher_score, prune_orientations)
from stableplace.training.checkpoints import load_model
from stableplace.weights import LearnedStages, weight_folder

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


def select_by_type(kept: list[Placement], count: int) -> list[Placement]:
    """Best of each type in turn (types by their best score) until ``count`` are chosen."""
    queues: dict[int, list[Placement]] = {}
    for placement in sorted(kept, key=lambda p: -p.score):
        queues.setdefault(placement.type, []).append(placement)
    chosen: list[Placement] = []
    while len(chosen) < count and any(queues.values()):
        for queue in queues.values():
            if queue and len(chosen) < count:
                chosen.append(queue.pop(0))
    return chosen


def random_rotations_euler(count: int, rng: np.random.Generator) -> np.ndarray:
    """G_random of the paper: Euler angles drawn uniformly in [−π, π] (not uniform on SO(3))."""
    angles = rng.uniform(-np.pi, np.pi, (count, 3))
    return Rotation.from_euler("xyz", angles).as_matrix()


class MethodRunner:
    """Loads the networks the chosen methods need once and runs them on clouds."""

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
        self.models = {name: load_model(weight_folder(name, weights), device)[0]
                       for name in sorted(needed)}

    def _pipeline(self, generator: str, refine: bool = True) -> Pipeline:
        stages = LearnedStages(generator=self.models[generator], refiner=self.models["refiner"],
                               discriminator=self.models["discriminator"], folders={})
        return Pipeline(stages, self.config, self.device, refine=refine)

    def run(self, cloud: PointCloud, pose_in: tuple[np.ndarray, np.ndarray], obj,
            rng: np.random.Generator, methods: list[str] | None = None
            ) -> dict[str, MethodOutput]:
        """The chosen methods (default: all the runner loaded) on one observed cloud of
        ``obj`` at pose ``pose_in``.

        The random methods draw from ``rng`` in the runner's method order, so a run of the same
        methods repeats exactly; methods added to a finished evaluation get other draws.
        """
        chosen = [m for m in self.methods if methods is None or m in methods]
        outputs: dict[str, MethodOutput] = {}
        rotation_in = np.asarray(pose_in[0])
        learned = [m for m in chosen if m in GENERATOR_OF]
        if learned:
            outputs.update(self._learned(cloud, rotation_in, learned, rng))
        if "hull_cloud" in chosen:
            shape, com = hull.cloud_hull_and_com(cloud.points)
            placements = hull.hull_placements(shape, com, cloud.points.mean(axis=0))
            outputs["hull_cloud"] = MethodOutput(placements[:self.select])
        if "hull_mesh" in chosen:
            to_object = (rotation_in.T, -rotation_in.T @ np.asarray(pose_in[1]))
            placements = hull.hull_placements(obj.mesh, obj.com, cloud.points.mean(axis=0),
                                              to_object)
            outputs["hull_mesh"] = MethodOutput(placements[:self.select])
        return outputs

    @torch.no_grad()
    def _learned(self, cloud: PointCloud, rotation_in: np.ndarray, methods: list[str],
                 rng: np.random.Generator) -> dict[str, MethodOutput]:
        base = self._pipeline("generator")
        points, centroid, radius = base.normalised_input(cloud)
        outputs = {}
        runs: dict[tuple, tuple] = {}      # (generator, refine) → its candidates, shared

        def candidates(generator: str | None, refine: bool):
            key = (generator, refine)
            if key not in runs:
                pipeline = self._pipeline(generator or "generator", refine)
                if (generator, not refine) in runs:     # same G outputs, other R setting
                    raw = runs[(generator, not refine)][0]
                elif generator is None:
                    raw = torch.as_tensor(random_rotations_euler(self.config.noises, rng),
                                          dtype=torch.float32, device=points.device)
                else:
                    raw = pipeline.generate(points)
                pruned = raw[prune_orientations(raw, self.config.duplicate_deg,
                                                self.config.max_orientations)]
                total, translation, placed = pipeline.place(points, pruned)
                runs[key] = (raw, pruned, total, translation, placed, pipeline)
            return runs[key]

        def down_in_object_frame(raw: torch.Tensor) -> np.ndarray:
            return gravity_directions(raw).cpu().numpy() @ rotation_in   # R_inᵀ u per row

        scored: dict[tuple, torch.Tensor] = {}   # (generator, refine, D) → s_D, shared
        poses = base.hull_poses(cloud.points, centroid)
        from_hull: dict[str, list[Placement]] = {}   # D → the hull poses it scored

        def hull_candidates(judge: str) -> list[Placement]:
            if judge not in from_hull:
                from_hull[judge] = base.hull_candidates(points, poses, centroid, radius,
                                                        self.models[judge])
            return [replace(p) for p in from_hull[judge]]   # select() numbers their types

        def scores_of(generator: str | None, refine: bool, discriminator: str) -> torch.Tensor:
            key = (generator, refine, discriminator)
            if key not in scored:
                *_, placed, pipeline = candidates(generator, refine)
                scored[key] = pipeline.score(placed, self.models[discriminator])
            return scored[key]

        for method in methods:
            generator = GENERATOR_OF[method]
            refine = method != "no_refine"
            raw, pruned, total, translation, placed, pipeline = candidates(generator, refine)
            if method == "d_random":
                scores = torch.ones(len(placed))
            else:
                judge = "discriminator_pn2" if method == "d_pn2" else "discriminator"
                scores = scores_of(generator, refine, judge)
                if refine and self.config.unrefined_when_preferred:
                    _, _, plain_total, plain_translation, _, _ = candidates(generator, False)
                    total, translation, scores = prefer_higher_score(
                        (total, translation, scores),
                        (plain_total, plain_translation, scores_of(generator, False, judge)))
            placements = pipeline.placements(pruned, total, translation, scores, centroid, radius)
            if method == "d_random":
                order = rng.permutation(len(placements))[:self.select]
                selected = [placements[i] for i in order]
            else:
                candidates_all = placements + hull_candidates(judge)
                selected = select_by_type(pipeline.select(candidates_all, centroid,
                                                          cloud.points, poses).placements,
                                          self.select)
            extra = {"candidates": len(placements)}
            if method in ("ours", "d_pn2"):
                extra["all"] = placements        # for the precision–recall curves
            outputs[method] = MethodOutput(selected, down_in_object_frame(raw), extra)
        return outputs


def prediction_config(noises: int, seed: int, hull_proposals: int | None = None
                      ) -> PredictConfig:
    """The pipeline's settings with the evaluation's noises and seed; ``hull_proposals``
    (None: the pipeline's default) 0 gives the paper's candidates, G's alone."""
    config = replace(PredictConfig(), noises=noises, seed=seed)
    return config if hull_proposals is None else replace(config, hull_proposals=hull_proposals)
