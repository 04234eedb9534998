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
    """Trained G, R and D (eval mode) and the folders they were loaded from."""

    generator: nn.Module
    refiner: nn.Module
    discriminator: nn.Module
    folders: dict[str, Path]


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
    models = {role: load_model(folder, device)[0] for role, folder in folders.items()}
    return LearnedStages(folders=folders, **models)
