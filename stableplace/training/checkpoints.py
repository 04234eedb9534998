"""A trained network's folder: its configuration, its weights and the training checkpoint.

What prediction needs from training, without the training loop: :func:`load_model` rebuilds
a network from ``config.json`` and ``model.pt``. This module imports the models and
nothing of :mod:`stableplace.dataset` or the loop (:mod:`stableplace.training.loop`), so
that loading weights does not import the code that reads datasets.

Files are loaded with ``torch.load(..., weights_only=True)``: checkpoints hold tensors and
plain values only (state dicts, the RNG state as a tensor, the configuration as a dict).
Every way a folder can be unusable (a missing, corrupt or truncated file, an invalid
``config.json``, another stage's weights) is one :class:`StableplaceError` line.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
from torch import nn

from stableplace.errors import StableplaceError
from stableplace.io import atomic_path

PRESETS = ("cpu", "paper")
CONFIG, WEIGHTS, CHECKPOINT = "config.json", "model.pt", "checkpoint.pt"


@dataclass(frozen=True)
class SampleSizes:
    """Sizes of one training sample."""

    points: int = 1024        # points per input cloud
    targets: int = 64         # ground-truth rotations per G sample
    noises: int = 64          # generated rotations per G sample while training
    plane_side: int = 16      # table grid of D's input (side × side points)
    jitter: float = 0.002     # Gaussian point noise, share of the object's extent
    refined_share: float = 0.0  # D: share of samples from R's labelled outputs, if stored
    hull_share: float = 0.0     # D: share of samples from the labelled hull poses, if stored
    hull_balanced: bool = False  # D: hull samples half stable, half not (labelled_pick)


@dataclass(frozen=True)
class TrainConfig:
    stage: str
    variant: str = "ours"
    preset: str = "cpu"
    epochs: int = 20
    steps_per_epoch: int = 200
    batch_size: int = 16
    learning_rate: float = 1e-3
    weight_decay: float = 0.0
    validation_batches: int = 8
    checkpoint_every: int = 50
    seed: int = 0
    device: str = "cpu"
    sizes: SampleSizes = field(default_factory=SampleSizes)
    init_from: str | None = None      # a trained folder of the same stage to start from

    def __post_init__(self):
        if self.preset not in PRESETS:
            raise StableplaceError(f"unknown preset {self.preset!r}; known: {', '.join(PRESETS)}")
        if min(self.epochs, self.steps_per_epoch, self.batch_size) < 1:
            raise StableplaceError("epochs, steps per epoch and batch size must be positive")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> TrainConfig:
        data = dict(data)
        data["sizes"] = SampleSizes(**data.get("sizes", {}))
        return cls(**data)


def build_model(stage: str, variant: str = "ours", preset: str = "cpu") -> nn.Module:
    """The untrained network of a stage and variant at a preset's sizes.

    Raises:
        StableplaceError: an unknown stage or variant.
    """
    if stage == "generator":
        from stableplace.models.generator import GeneratorConfig, OrientationGenerator
        return OrientationGenerator(getattr(GeneratorConfig, preset)())
    if stage == "refiner":
        from stableplace.models.refiner import PlacementRefiner, RefinerConfig
        return PlacementRefiner(getattr(RefinerConfig, preset)())
    if stage == "discriminator":
        from stableplace.models.discriminator import DiscriminatorConfig, build_discriminator
        try:
            return build_discriminator(variant, getattr(DiscriminatorConfig, preset)())
        except ValueError as exc:      # an unknown variant, with the known ones
            raise StableplaceError(str(exc)) from None
    raise StableplaceError(f"unknown stage {stage!r}; known: generator, refiner, "
                           "discriminator")


def save_atomic(obj, path: Path) -> None:
    """``torch.save`` through the package's atomic writer (:mod:`stableplace.io`)."""
    with atomic_path(path) as temporary:
        torch.save(obj, temporary)


def load_tensors(path: Path, device: str | torch.device = "cpu"):
    """``torch.load(path, weights_only=True)``; an unreadable file is a StableplaceError.

    ``weights_only`` refuses pickled code, so a file from elsewhere cannot run anything.
    """
    try:
        return torch.load(path, map_location=device, weights_only=True)
    except Exception as exc:  # noqa: BLE001
        # Random bytes reach the unpickler's opcode loop, which fails in any way (IndexError,
        # KeyError, UnicodeDecodeError, struct.error ...); torch's own messages (a page on
        # weights_only for any unpickling problem) would mislead: the usual causes are these.
        raise StableplaceError(f"{path}: not a readable PyTorch file (corrupt, truncated, or "
                               f"holding more than tensors and plain values; "
                               f"{type(exc).__name__})") from None


def read_config(folder: Path) -> TrainConfig:
    """The training configuration of a trained folder (``config.json``'s ``train``).

    Raises:
        StableplaceError: the file is missing, not JSON, or not a stableplace config.
    """
    path = Path(folder) / CONFIG
    try:
        return TrainConfig.from_dict(json.loads(path.read_text())["train"])
    except FileNotFoundError:
        raise StableplaceError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError, AttributeError,
            StableplaceError) as exc:
        raise StableplaceError(f"{path}: not a stableplace training config "
                               f"({type(exc).__name__}: {_first_line(exc)})") from None


def load_model(folder: Path, device: str = "cpu") -> tuple[nn.Module, TrainConfig]:
    """The trained model of an output folder (eval mode), rebuilt from its ``config.json``.

    Raises:
        StableplaceError: no ``config.json``/``model.pt``, an unreadable one, or weights
            that do not fit the network ``config.json`` describes (another stage's).
    """
    folder = Path(folder)
    config_path, weights = folder / CONFIG, folder / WEIGHTS
    if not config_path.is_file() or not weights.is_file():
        raise StableplaceError(f"{folder}: no trained model (config.json and model.pt)")
    config = read_config(folder)
    try:
        model = build_model(config.stage, config.variant, config.preset)
    except StableplaceError as exc:
        raise StableplaceError(f"{config_path}: {exc}") from None
    load_weights(model, load_tensors(weights, device), weights,
                 f"the {config.stage}/{config.variant} ({config.preset}) of {config_path}")
    return model.to(device).eval(), config


def load_weights(model: nn.Module, state, path: Path, described: str) -> None:
    """``model.load_state_dict(state)``; weights of another network are a StableplaceError
    naming ``path`` and what ``model`` is (``described``)."""
    try:
        model.load_state_dict(state)
    except (RuntimeError, TypeError, AttributeError, KeyError) as exc:
        raise StableplaceError(f"{path} does not match {described} "
                               f"({_first_line(exc)})") from None


def _first_line(exc: BaseException, limit: int = 160) -> str:
    """A short one-line account of ``exc`` (torch's messages run over many lines)."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    text = lines[0] if lines else type(exc).__name__
    if len(lines) > 1 and text.endswith(":"):     # "Error(s) in loading state_dict …:"
        text = f"{text} {lines[1]}"
    return text if len(text) <= limit else text[:limit - 1] + "…"
