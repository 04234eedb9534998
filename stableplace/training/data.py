"""Training data: the records of one or several dataset folders, split into training and
validation objects, served as seeded samples of one stage."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from stableplace.dataset.storage import MANIFEST, ObjectRecord, object_files, read_object
from stableplace.errors import DatasetError
from stableplace.seeding import name_key

#: Share of the training objects held out for validation (by a hash of their names).
VALIDATION_SHARE = 0.1


def is_validation(name: str) -> bool:
    return (name_key(name) % 1000) < VALIDATION_SHARE * 1000


def dataset_folders(data: Path | Sequence[Path]) -> tuple[Path, ...]:
    """One dataset folder or several, as a tuple of paths (at least one)."""
    folders = (Path(data),) if isinstance(data, (str, Path)) else tuple(Path(d) for d in data)
    if not folders:
        raise DatasetError("no dataset folder given")
    return folders


def load_records(data: Path | Sequence[Path], split: str = "train"
                 ) -> tuple[list[ObjectRecord], list[ObjectRecord]]:
    """(training, validation) records of the objects of ``split`` in one dataset folder or
    several (a catalog build and a build of other meshes, say; their records are pooled,
    each object drawn as often as any other).

    Objects of the catalog's test split are never used for training. When the hash puts no
    object into validation (tiny datasets), the last object validates. An object name in two
    folders is an error: the pooled set would hold it twice.
    """
    from stableplace.dataset.refined import load_refined
    records, seen = [], {}
    for folder in dataset_folders(data):
        found = [r for r in (read_object(p) for p in object_files(folder))
                 if r.obj.split in (split, "custom") and r.observation_count > 0
                 and np.any(r.drops["type"] >= 0)]
        if not found:
            raise DatasetError(f"{folder}: no {split} objects with observations and "
                               "placement types")
        for record in found:
            name = record.obj.name
            if name in seen:
                raise DatasetError(f"object {name} is in both {seen[name]} and {folder}")
            seen[name] = folder
            record.refined = load_refined(folder, name)
            record.hull = load_refined(folder, name, "hull")
        records += found
    validation = [r for r in records if is_validation(r.obj.name)]
    training = [r for r in records if not is_validation(r.obj.name)]
    if not validation:
        validation = [records[-1]]
        training = records[:-1] or records
    if not training:
        training = validation
    return training, validation


def data_fingerprint(data: Path | Sequence[Path]) -> str:
    """SHA-256 of the manifest's recipe and object list: which data made a checkpoint.

    Several folders: the SHA-256 of their fingerprints in the order given (one folder gives
    its own fingerprint, so a run on one folder keeps the fingerprint it always had)."""
    folders = dataset_folders(data)
    if len(folders) > 1:
        return hashlib.sha256(",".join(data_fingerprint(f) for f in folders).encode()
                              ).hexdigest()
    manifest = folders[0] / MANIFEST
    if not manifest.is_file():
        raise DatasetError(f"{folders[0]}: no {MANIFEST}; is this a stableplace dataset "
                           "folder?")
    content = json.loads(manifest.read_text())
    key = json.dumps({"recipe": content["recipe"],
                      "objects": sorted(o["name"] for o in content["objects"])}, sort_keys=True)
    return hashlib.sha256(key.encode()).hexdigest()


class StageSamples(torch.utils.data.Dataset):
    """``length`` samples of one stage; sample i of epoch e is a pure function of
    (seed, e, i), so a resumed run sees the same data as an uninterrupted one."""

    def __init__(self, records: list[ObjectRecord], make_sample, length: int, seed: int):
        self.records = records
        self.make_sample = make_sample
        self.length = length
        self.seed = seed
        self.epoch = 0

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int) -> dict[str, np.ndarray]:
        rng = np.random.default_rng([self.seed, self.epoch, index])
        record = self.records[int(rng.integers(len(self.records)))]
        return self.make_sample(record, rng)
