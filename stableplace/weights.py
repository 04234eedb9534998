"""The bundled weights of the three stages and how to load them.

``stableplace/data/weights/<name>/`` holds, per trained network, the files a training run
writes (``config.json``, ``model.pt``, ``log.csv``, ``loss.png``); the README beside them
says which command, data and seed made them. Names: ``generator``, ``refiner``,
``discriminator``, the baselines ``generator_cd``, ``generator_l2g``,
``discriminator_pn2``, and ``generator_interim`` (the run ``generator`` was fine-tuned from).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from torch import nn

from stableplace.errors import StableplaceError
from stableplace.training.checkpoints import load_model

BUNDLED = Path(__file__).resolve().parent / "data" / "weights"


@dataclass
class LearnedStages:
    """Trained G, R and D (eval mode), the folders they were loaded from, and the input
    sizes they were trained with (``sizes`` of their ``config.json``): ``points`` per cloud
    and D's feature-plane side ``plane_side``."""

    generator: nn.Module
    refiner: nn.Module
    discriminator: nn.Module
    folders: dict[str, Path]
    points: int = 1024
    plane_side: int = 16


def weight_folder(name: str, root: Path | None = None) -> Path:
    folder = Path(root or BUNDLED) / name
    if not (folder / "model.pt").is_file():
        raise StableplaceError(f"no trained {name} in {folder.parent} (expected "
                               f"{name}/model.pt and config.json; see docs/learning.md)")
    return folder


def load_pipeline(weights: Path | None = None, device: str = "cpu",
                  generator: str = "generator", discriminator: str = "discriminator"
                  ) -> LearnedStages:
    """Load G, R and D; with no arguments, the bundled weights.

    Args:
        weights: a folder with one sub-folder per network (as ``stableplace train -o``
            writes them), default the bundled ones.
        generator, discriminator: which sub-folders to use, e.g. ``generator_cd`` or
            ``discriminator_pn2`` for the paper's baselines.
    """
    folders = {role: weight_folder(name, weights) for role, name in
               (("generator", generator), ("refiner", "refiner"),
                ("discriminator", discriminator))}
    loaded = {role: load_model(folder, device) for role, folder in folders.items()}
    return stages_of({role: model for role, (model, _) in loaded.items()},
                     {role: config for role, (_, config) in loaded.items()}, folders)


def stages_of(models: dict[str, nn.Module], configs: dict, folders: dict[str, Path]
              ) -> LearnedStages:
    """G, R and D (``models`` by role) with the input sizes their training ``configs``
    share; networks trained on different numbers of points cannot share one input."""
    points = {role: config.sizes.points for role, config in configs.items()}
    if len(set(points.values())) != 1:
        raise StableplaceError("the networks were trained on different numbers of points "
                               f"per cloud ({points}); train them alike or load others")
    return LearnedStages(folders=folders, points=next(iter(points.values())),
                         plane_side=configs["discriminator"].sizes.plane_side, **models)
