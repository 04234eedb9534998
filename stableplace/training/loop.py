"""One training loop for every stage and variant: Adam, checkpoints, resume, validation,
a CSV log and a loss-curve picture.

An output folder holds::

    config.json      the TrainConfig, the model's sizes and the data fingerprint
    checkpoint.pt    model, optimiser, step and epoch (rewritten every N steps, atomically)
    model.pt         final weights (state dict), loaded with config.json by load_model
                     (:mod:`stableplace.training.checkpoints`, which reads these files)
    log.csv          step, epoch, split (train/val), loss and the stage's metrics
    loss.png         training and validation loss against steps

Rerunning the same command resumes from ``checkpoint.pt``; a finished run is left as is.
"""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from stableplace.errors import StableplaceError
from stableplace.io import write_text_atomic
from stableplace.training.checkpoints import (CHECKPOINT, CONFIG, WEIGHTS, TrainConfig,
                                              load_model, load_tensors, load_weights,
                                              save_atomic)
from stableplace.training.data import (StageSamples, data_fingerprint, dataset_folders,
                                        load_records)
from stableplace.training.stages import make_stage

__all__ = ["Trainer", "plot_losses"]


def _collate(items: list[dict]) -> dict[str, torch.Tensor]:
    return {key: torch.as_tensor(np.stack([item[key] for item in items])) for key in items[0]}


def _batches(dataset: StageSamples, batch_size: int, first: int, count: int,
             offsets: list[int] | None = None):
    """Batches ``first`` … ``count − 1``; with ``offsets``, only those samples of each (the
    share of one process in data-parallel training)."""
    offsets = range(batch_size) if offsets is None else offsets
    for step in range(first, count):
        start = step * batch_size
        yield step, _collate([dataset[start + i] for i in offsets])


def _to(batch: dict, device: torch.device) -> dict:
    return {key: value.to(device) for key, value in batch.items()}


def _check_device(name: str) -> torch.device:
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise StableplaceError("--device cuda asked for, but no CUDA device is available")
    return device


class Trainer:
    """Trains one stage into an output folder; see the module docstring for its files."""

    def __init__(self, config: TrainConfig, data: Path | Sequence[Path], out: Path,
                 distributed=None):
        """``data``: one dataset folder or several (pooled, :func:`load_records`).
        ``distributed``: a :class:`stableplace.training.distributed.Distributed` when this
        process is one rank of a data-parallel run; rank 0 alone writes files."""
        self.config, self.data, self.out = config, dataset_folders(data), Path(out)
        self.distributed = distributed
        self.is_main = distributed is None or distributed.is_main
        self.stage = make_stage(config.stage, config.variant, config.sizes)
        self.device = _check_device(distributed.device(config.device) if distributed
                                    else config.device)
        torch.manual_seed(config.seed)
        self.model = self.stage.build_model(config.preset).to(self.device)
        self.optimiser = torch.optim.Adam(self.model.parameters(), lr=config.learning_rate,
                                          weight_decay=config.weight_decay)
        training, validation = load_records(self.data)
        self.train_samples = StageSamples(training, self.stage.make_sample,
                                          config.steps_per_epoch * config.batch_size,
                                          config.seed)
        self.val_samples = StageSamples(validation, self.stage.make_sample,
                                        config.validation_batches * config.batch_size,
                                        config.seed + 1)
        self.fingerprint = data_fingerprint(self.data)
        self.step = 0
        self.generator = torch.Generator(device=self.device)
        if config.init_from:
            self._initialise(Path(config.init_from))
        self.offsets = distributed.shard(config.batch_size) if distributed else None

    def _initialise(self, folder: Path) -> None:
        """Start from another run's weights (fine-tuning); its network must be this one's.

        G's variants share one network and differ in their loss
        (:func:`stableplace.training.checkpoints.build_model`), so a generator may start
        from another variant's weights; other stages need the same variant."""
        other, other_config = load_model(folder, str(self.device))
        mine = (self.config.stage, self.config.variant, self.config.preset)
        theirs = (other_config.stage, other_config.variant, other_config.preset)
        same_network = theirs == mine or (
            mine[0] == theirs[0] == "generator" and mine[2] == theirs[2])
        if not same_network:
            raise StableplaceError(f"{folder} holds a {theirs[0]}/{theirs[1]} ({theirs[2]}), "
                                   f"not the network of a {mine[0]}/{mine[1]} ({mine[2]})")
        self.model.load_state_dict(other.state_dict())

    # -- files ------------------------------------------------------------------------------
    def _write_config(self) -> None:
        model_config = getattr(self.model, "config", None)
        data = [str(folder) for folder in self.data]
        info = {"train": self.config.to_dict(), "data": data[0] if len(data) == 1 else data,
                "data_fingerprint": self.fingerprint,
                "model": asdict(model_config) if model_config is not None else None,
                "training_objects": [r.obj.name for r in self.train_samples.records],
                "validation_objects": [r.obj.name for r in self.val_samples.records]}
        write_text_atomic(self.out / CONFIG, json.dumps(info, indent=1, default=list) + "\n")

    def _checkpoint(self) -> None:
        # Tensors and plain values only (the RNG state is a uint8 tensor, the config a
        # dict), so that _resume loads it with weights_only=True.
        save_atomic({"model": self.model.state_dict(),
                     "optimiser": self.optimiser.state_dict(), "step": self.step,
                     "generator": self.generator.get_state(),
                     "fingerprint": self.fingerprint,
                     "config": self.config.to_dict()}, self.out / CHECKPOINT)

    def _resume(self) -> None:
        path = self.out / CHECKPOINT
        if not path.is_file():
            return
        state = load_tensors(path, self.device)
        if not isinstance(state, dict) or not {"config", "fingerprint", "model", "optimiser",
                                               "generator", "step"} <= set(state):
            raise StableplaceError(f"{path}: not a stableplace training checkpoint; use "
                                   "another --out folder")
        if state["config"] != self.config.to_dict():
            raise StableplaceError(f"{path} was written by another training configuration; "
                                   "use another --out folder")
        if state["fingerprint"] != self.fingerprint:
            raise StableplaceError(f"{path} was trained on other data; use another --out folder")
        load_weights(self.model, state["model"], path, f"the {self.config.stage} trained here")
        self.optimiser.load_state_dict(state["optimiser"])
        self.generator.set_state(state["generator"])
        self.step = state["step"]

    def _log(self, rows: list[dict]) -> None:
        path = self.out / "log.csv"
        fields = ["step", "epoch", "split", "loss", "seconds"] + sorted(
            {k for row in rows for k in row} - {"step", "epoch", "split", "loss", "seconds"})
        new = not path.is_file()
        with open(path, "a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
            if new:
                writer.writeheader()
            writer.writerows(rows)

    # -- loop -------------------------------------------------------------------------------
    def validate(self) -> dict:
        self.model.eval()
        totals: dict[str, list[float]] = {}
        generator = torch.Generator(device=self.device).manual_seed(self.config.seed + 7)
        with torch.no_grad():
            for _, batch in _batches(self.val_samples, self.config.batch_size, 0,
                                     self.config.validation_batches):
                loss, metrics = self.stage.loss(self.model, _to(batch, self.device), generator)
                for key, value in {"loss": float(loss), **metrics}.items():
                    totals.setdefault(key, []).append(value)
        self.model.train()
        return {key: float(np.mean(values)) for key, values in totals.items()}

    def _save_point(self, rows: list[dict]) -> None:
        """Log and checkpoint (rank 0); in a data-parallel run first check the replicas."""
        if self.distributed is not None:
            self.distributed.check_replicas(self.model)
        if self.is_main:
            self._log(rows)
            self._checkpoint()
        if self.distributed is not None:
            self.distributed.barrier()     # nobody resumes from a half-written checkpoint

    def run(self, progress=None) -> dict:
        """Train to the configured number of epochs (resuming if a checkpoint exists)."""
        if self.is_main:
            self.out.mkdir(parents=True, exist_ok=True)
        self._resume()
        if self.is_main:
            self._write_config()
        config = self.config
        total = config.epochs * config.steps_per_epoch
        started = time.perf_counter()
        trained = self.distributed.wrap(self.model) if self.distributed else self.model
        self.model.train()
        last_val = {}
        while self.step < total:
            epoch, in_epoch = divmod(self.step, config.steps_per_epoch)
            self.train_samples.epoch = epoch
            rows = []
            for step, batch in _batches(self.train_samples, config.batch_size, in_epoch,
                                        config.steps_per_epoch, self.offsets):
                loss, metrics = self.stage.loss(trained, _to(batch, self.device),
                                                self.generator)
                self.optimiser.zero_grad()
                loss.backward()
                self.optimiser.step()
                self.step += 1
                value = float(loss.detach())
                if self.distributed is not None:
                    value = self.distributed.mean(value)
                rows.append({"step": self.step, "epoch": epoch, "split": "train",
                             "loss": value, "seconds": time.perf_counter() - started,
                             **metrics})
                if progress is not None:
                    progress(self.step, total, value)
                if self.step % config.checkpoint_every == 0:
                    self._save_point(rows)
                    rows = []
            last_val = self.validate()
            rows.append({"step": self.step, "epoch": epoch, "split": "val",
                         "seconds": time.perf_counter() - started, **last_val})
            self._save_point(rows)
        if self.is_main:
            save_atomic(self.model.state_dict(), self.out / WEIGHTS)
            plot_losses(self.out / "log.csv", self.out / "loss.png")
        return last_val or self.validate()


def plot_losses(log: Path, out: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    with open(log) as f:
        rows = list(csv.DictReader(f))
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=100)
    for split, style in (("train", "-"), ("val", "o-")):
        steps = [int(r["step"]) for r in rows if r["split"] == split and r["loss"]]
        values = [float(r["loss"]) for r in rows if r["split"] == split and r["loss"]]
        if split == "train" and len(values) > 20:
            width = max(1, len(values) // 50)
            values = list(np.convolve(values, np.ones(width) / width, mode="same"))
        ax.plot(steps, values, style, label=split, markersize=3)
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)

