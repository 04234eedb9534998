"""The stages and their variants: model, training sample and loss of each.

A stage is everything the shared loop (:mod:`stableplace.training.loop`) needs to know.
Variants are the paper's baselines trained on the same data: G_CD, G_L2G and a
yaw-invariant loss for G; D_PN2 for D.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from stableplace.dataset import samples
from stableplace.errors import StableplaceError
from stableplace.geometry.so3_torch import yaw_invariant_distance
from stableplace.models import losses
# SampleSizes and PRESETS are re-exported: they are the stages' settings, defined beside
# TrainConfig so that loading a model needs no dataset code.
from stableplace.training.checkpoints import PRESETS, SampleSizes, build_model

__all__ = ["PRESETS", "STAGES", "SampleSizes", "make_stage"]


class GeneratorStage:
    """G, paper Sec. III-A; variants: ``ours`` (Eq. 3 with the polynomial of Eq. 2),
    ``cd`` (G_CD), ``l2g`` (G_L2G), ``yaw`` (yaw-invariant Chamfer), ``matched`` (Eq. 3
    plus the matched d̃ of :func:`~stableplace.models.losses.matched_geodesic_loss`)."""

    name = "generator"
    variants = ("ours", "cd", "l2g", "yaw", "matched")

    def __init__(self, variant: str, sizes: SampleSizes):
        self.variant, self.sizes = variant, sizes

    def build_model(self, preset: str) -> nn.Module:
        return build_model(self.name, self.variant, preset)

    def make_sample(self, record, rng: np.random.Generator) -> dict:
        return samples.generator_sample(record, rng, self.sizes.points, self.sizes.targets,
                                        self.sizes.jitter)

    def loss(self, model, batch: dict, generator: torch.Generator | None):
        points, targets = batch["points"], batch["rotations"]
        noise = model.sample_noise(len(points), self.sizes.noises, generator, points.device)
        generated = model(points, noise)
        if self.variant == "ours":
            loss = losses.chamfer_geodesic_loss(generated, targets)
        elif self.variant == "matched":
            loss = (losses.chamfer_geodesic_loss(generated, targets)
                    + losses.matched_geodesic_loss(generated, targets))
        elif self.variant == "cd":
            loss = losses.chamfer_euclidean_loss(generated, targets)
        elif self.variant == "l2g":
            loss = losses.chamfer_l2g_loss(generated, targets, points, squared=True)
        else:
            loss = losses.chamfer_yaw_invariant_loss(generated, targets)
        with torch.no_grad():
            angles = yaw_invariant_distance(generated[:, :, None], targets[:, None])
            coverage = angles.min(dim=1).values.mean()       # every type found?
            precision = angles.min(dim=2).values.mean()      # every output stable?
        return loss, {"coverage_deg": float(torch.rad2deg(coverage)),
                      "precision_deg": float(torch.rad2deg(precision))}


class RefinerStage:
    """R, paper Sec. III-B, Eq. (5)."""

    name = "refiner"
    variants = ("ours",)
    alpha, beta, smooth_l1_beta = 1.0, 0.1, 0.1

    def __init__(self, variant: str, sizes: SampleSizes):
        self.variant, self.sizes = variant, sizes

    def build_model(self, preset: str) -> nn.Module:
        return build_model(self.name, self.variant, preset)

    def make_sample(self, record, rng: np.random.Generator) -> dict:
        return samples.refiner_sample(record, rng, self.sizes.points, jitter=self.sizes.jitter)

    def loss(self, model, batch: dict, generator: torch.Generator | None):
        points, plane = batch["points"], batch["plane"]
        offsets = model(points)
        loss = losses.refine_loss(points, offsets, plane, self.alpha, self.beta,
                                  self.smooth_l1_beta)
        with torch.no_grad():
            predicted = losses.refined_plane_vector(points, offsets)
            cosine = torch.nn.functional.cosine_similarity(predicted, plane, dim=-1)
            angle = torch.rad2deg(torch.arccos(cosine.clamp(-1, 1))).mean()
            offset = (predicted.norm(dim=-1) - plane.norm(dim=-1)).abs().mean()
        return loss, {"plane_angle_deg": float(angle), "plane_offset": float(offset)}


class DiscriminatorStage:
    """D, paper Sec. III-C; variants ``ours`` (feature planes + U-Net + ResNet-18) and
    ``pn2`` (D_PN2, a plain PointNet++ classifier)."""

    name = "discriminator"
    variants = ("ours", "pn2")

    def __init__(self, variant: str, sizes: SampleSizes):
        self.variant, self.sizes = variant, sizes

    def build_model(self, preset: str) -> nn.Module:
        return build_model(self.name, self.variant, preset)

    def make_sample(self, record, rng: np.random.Generator) -> dict:
        return samples.discriminator_sample(record, rng, self.sizes.points,
                                            self.sizes.plane_side, self.sizes.jitter,
                                            self.sizes.refined_share,
                                            self.sizes.hull_share,
                                            self.sizes.hull_balanced)

    def loss(self, model, batch: dict, generator: torch.Generator | None):
        logits = model(batch["points"])
        loss = torch.nn.functional.cross_entropy(logits, batch["label"])
        accuracy = (logits.argmax(dim=-1) == batch["label"]).float().mean()
        return loss, {"accuracy": float(accuracy)}


STAGES = {stage.name: stage for stage in (GeneratorStage, RefinerStage, DiscriminatorStage)}


def make_stage(name: str, variant: str = "ours", sizes: SampleSizes | None = None):
    if name not in STAGES:
        raise StableplaceError(f"unknown stage {name!r}; known: {', '.join(STAGES)}")
    stage = STAGES[name]
    if variant not in stage.variants:
        raise StableplaceError(f"unknown {name} variant {variant!r}; known: "
                               f"{', '.join(stage.variants)}")
    return stage(variant, sizes or SampleSizes())
