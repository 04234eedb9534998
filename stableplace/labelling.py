"""Labelling D's hard cases: the predictor's own candidates, re-simulated (10° / 2 cm).

What is labelled and where it is stored: :mod:`stableplace.dataset.refined`. This module
runs the predictor, so it sits above :mod:`stableplace.predict`; the dataset layer only
stores and reads the labels.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from stableplace.dataset.refined import (SOURCES, record_labelling_run, refined_path,
                                         save_refined)
from stableplace.dataset.storage import ObjectRecord, object_files, read_object
from stableplace.geometry.rotations import matrix_to_quat
from stableplace.io import folder_lock, remove_temporaries
from stableplace.parallel import Executor, run_tasks
from stableplace.seeding import object_rng


def refined_candidates(pipeline, inputs, rng: np.random.Generator, count: int) -> list:
    """``count`` of R's refined placements of G's distinct outputs, drawn at random
    (``inputs``: the pipeline's normalised input of the cloud)."""
    import torch
    with torch.no_grad():
        generated = pipeline.generate_distinct(inputs.points)
        total, translation, _ = pipeline.place(inputs.points, generated)
    placements = pipeline.placements(generated, total, translation,
                                     torch.zeros(len(generated)), inputs)
    return [placements[i] for i in rng.permutation(len(placements))[:count]]


def hull_candidates(pipeline, inputs, cloud_points: np.ndarray, count: int) -> list:
    """The ``count`` most probable stable poses of the cloud's hull, placed as the
    predictor's hull proposals."""
    from stableplace.geometry.stable_poses import cloud_hull_poses
    poses = cloud_hull_poses(cloud_points, inputs.centroid)[:count]
    return pipeline.hull_candidates(inputs, poses) if poses else []


def label_record(record: ObjectRecord, pipeline, rng: np.random.Generator, count: int,
                 source: str = "refined") -> dict[str, np.ndarray]:
    """``count`` candidates of one object from ``source`` with their simulated labels."""
    from stableplace.sim.stability import check_placements
    index = int(rng.integers(record.observation_count))
    cloud, pose_in = record.observation(index)
    inputs = pipeline.normalised_input(cloud)
    if source == "hull":
        chosen = hull_candidates(pipeline, inputs, cloud.points, count)
    else:
        chosen = refined_candidates(pipeline, inputs, rng, count)
    poses = [p.object_pose(pose_in) for p in chosen]
    stable = [result.stable for result in check_placements(record.obj, poses)]
    return {"quat": np.asarray([matrix_to_quat(pose.rotation) for pose in poses],
                               dtype=np.float32).reshape(-1, 4),
            "stable": np.asarray(stable, dtype=bool)}


_PIPELINE: dict = {}


def _init(weights: str | None) -> None:
    import torch

    from stableplace.predict import Pipeline
    from stableplace.weights import load_pipeline
    torch.set_num_threads(1)
    _PIPELINE["pipeline"] = Pipeline(load_pipeline(Path(weights) if weights else None))


def _label_one(record: ObjectRecord, count: int, seed: int, source: str
               ) -> tuple[str, dict]:
    rng = object_rng(seed, record.obj.name)
    return record.obj.name, label_record(record, _PIPELINE["pipeline"], rng, count, source)


def label_dataset(data: Path, weights: Path | None = None, count: int = 32, seed: int = 0,
                  executor: Executor = Executor(), show_progress: bool = True,
                  source: str = "refined") -> dict:
    """Label ``count`` candidates from ``source`` of every training-split object of a
    dataset.

    Workers (:mod:`stableplace.parallel`) predict and simulate; this process writes each
    object's file atomically as it arrives. One labelling of a source at a time per
    dataset: a second raises :class:`StableplaceError` (:func:`stableplace.io.folder_lock`).
    """
    data = Path(data)
    object_files(data)                 # a folder without a dataset: an error, nothing made
    with folder_lock(data / SOURCES[source], "labelled"):
        # Safe under the lock: every temporary file here is a killed labelling's.
        remove_temporaries(data / SOURCES[source])
        return _label_locked(data, weights, count, seed, executor, show_progress, source)


def _label_locked(data: Path, weights: Path | None, count: int, seed: int,
                  executor: Executor, show_progress: bool, source: str) -> dict:
    """:func:`label_dataset`'s work, run while this process holds the source's lock."""
    todo = []
    for path in object_files(data):
        record = read_object(path)
        if (record.obj.split in ("train", "custom") and record.observation_count > 0
                and not refined_path(data, record.obj.name, source).is_file()):
            todo.append(path)
    # Records are read one at a time as workers free up, not all at once.
    tasks = ((read_object(path), count, seed, source) for path in todo)
    record_labelling_run(data, {"weights": str(weights) if weights else "bundled",
                                "per_object": count, "seed": seed,
                                "objects": [p.stem for p in todo]}, source)
    bar = tqdm(total=len(todo), unit="object", desc=f"label {source}",
               disable=not show_progress)
    stable = total = 0
    try:
        for name, arrays in run_tasks(_label_one, tasks, executor, initializer=_init,
                                      initargs=(str(weights) if weights else None,)):
            save_refined(refined_path(data, name, source), arrays)
            stable, total = stable + int(arrays["stable"].sum()), total + len(arrays["stable"])
            bar.update(1)
    finally:
        bar.close()
    return {"labelled": len(todo), "placements": total, "stable": stable}
