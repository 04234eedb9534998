"""D's hard cases: the candidates the predictor itself proposes, labelled by simulation.

D must tell stable from unstable among the placements the pipeline actually scores (issue
#4, paper Sec. IV-A), which look much more alike than random touching placements. Two
sources, each for one stored observation of every training object, re-simulated (10° /
2 cm) and kept with their label, stable or not, as object orientations:

- ``refined``: the current G and R run; ``count`` of the refined placements, drawn at
  random (``dataset label-refined``).
- ``hull``: the ``count`` most probable quasi-static stable poses of the observed cloud's
  convex hull, placed like the predictor's hull proposals
  (:meth:`stableplace.predict.Pipeline.hull_candidates`; ``dataset label-hull``). D scores
  them at prediction time, and on unfamiliar shapes it doubted most stable ones and
  passed some unstable ones (docs/prediction.md), which no random touching placement
  teaches it.

Files: ``DATA/<source>/<object>.npz`` (``quat`` (K, 4) xyzw object orientations,
``stable`` (K,) bool), each written atomically, and ``DATA/<source>/info.json`` (one entry
per labelling run: which weights, how many per object, which objects). A rerun skips
finished objects.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from stableplace.dataset.storage import ObjectRecord, object_files, read_object, safe_name
from stableplace.geometry.rotations import matrix_to_quat
from stableplace.io import (folder_lock, remove_temporaries, write_atomic,
                            write_json_atomic)
from stableplace.parallel import Executor, run_tasks

REFINED_DIR = "refined"
HULL_DIR = "hull"
#: Labelled sources and the folder each is stored in.
SOURCES = {"refined": REFINED_DIR, "hull": HULL_DIR}


def refined_path(data: Path, name: str, source: str = "refined") -> Path:
    return Path(data) / SOURCES[source] / f"{safe_name(name)}.npz"


def load_refined(data: Path, name: str, source: str = "refined"
                 ) -> dict[str, np.ndarray] | None:
    path = refined_path(data, name, source)
    if not path.is_file():
        return None
    with np.load(path) as f:
        return {"quat": f["quat"], "stable": f["stable"].astype(bool)}


def refined_candidates(pipeline, points, centroid: np.ndarray, radius: float,
                       rng: np.random.Generator, count: int) -> list:
    """``count`` of R's refined placements of G's distinct outputs, drawn at random."""
    import torch
    with torch.no_grad():
        generated = pipeline.generate_distinct(points)
        total, translation, placed = pipeline.place(points, generated)
    placements = pipeline.placements(generated, total, translation,
                                     torch.zeros(len(generated)), centroid, radius)
    return [placements[i] for i in rng.permutation(len(placements))[:count]]


def hull_candidates(pipeline, points, centroid: np.ndarray, radius: float, cloud_points,
                    count: int) -> list:
    """The ``count`` most probable stable poses of the cloud's hull, placed as the
    predictor's hull proposals."""
    from stableplace.geometry.stable_poses import cloud_hull_poses
    poses = cloud_hull_poses(cloud_points, centroid)[:count]
    return pipeline.hull_candidates(points, poses, centroid, radius) if poses else []


def label_record(record: ObjectRecord, pipeline, rng: np.random.Generator, count: int,
                 source: str = "refined") -> dict[str, np.ndarray]:
    """``count`` candidates of one object from ``source`` with their simulated labels."""
    from stableplace.predict import placed_object_pose
    from stableplace.sim.stability import check_placement
    from stableplace.sim.world import World
    index = int(rng.integers(record.observation_count))
    cloud, rotation_in, position_in = record.observation(index)
    points, centroid, radius = pipeline.normalised_input(cloud)
    if source == "hull":
        chosen = hull_candidates(pipeline, points, centroid, radius, cloud.points, count)
    else:
        chosen = refined_candidates(pipeline, points, centroid, radius, rng, count)
    quats, stable = [], []
    with World() as world:
        body = world.add_object(record.obj)
        for placement in chosen:
            rotation, position = placed_object_pose(placement, centroid, rotation_in,
                                                    position_in)
            stable.append(check_placement(world, body, rotation, position).stable)
            quats.append(matrix_to_quat(rotation))
    return {"quat": np.asarray(quats, dtype=np.float32).reshape(-1, 4),
            "stable": np.asarray(stable, dtype=bool)}


def _save(path: Path, arrays: dict[str, np.ndarray]) -> None:
    # A stream, not a name: np.savez would append ".npz" to the temporary name.
    write_atomic(path, lambda stream: np.savez(stream, **arrays))


_PIPELINE: dict = {}


def _init(weights: str | None) -> None:
    import torch

    from stableplace.predict import Pipeline
    from stableplace.weights import load_pipeline
    torch.set_num_threads(1)
    _PIPELINE["pipeline"] = Pipeline(load_pipeline(Path(weights) if weights else None))


def _label_one(record: ObjectRecord, count: int, seed: int, source: str
               ) -> tuple[str, dict]:
    import zlib
    rng = np.random.default_rng([seed, zlib.crc32(record.obj.name.encode())])
    return record.obj.name, label_record(record, _PIPELINE["pipeline"], rng, count, source)


def _record_run(data: Path, run: dict, source: str) -> None:
    """Append one labelling run to ``<source>/info.json``: objects added to a labelled
    dataset later may be labelled by other networks, and the file says which did which."""
    path = data / SOURCES[source] / "info.json"
    info = json.loads(path.read_text()) if path.is_file() else {}
    if info and "runs" not in info:          # a file from before runs were listed
        info = {"runs": [info]}
    info.setdefault("runs", []).append(run)
    info["note"] = "validation objects are labelled too; training never sees them"
    write_json_atomic(path, info)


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
    _record_run(data, {"weights": str(weights) if weights else "bundled", "per_object": count,
                       "seed": seed, "objects": [p.stem for p in todo]}, source)
    bar = tqdm(total=len(todo), unit="object", desc=f"label {source}",
               disable=not show_progress)
    stable = total = 0
    try:
        for name, arrays in run_tasks(_label_one, tasks, executor, initializer=_init,
                                      initargs=(str(weights) if weights else None,)):
            _save(refined_path(data, name, source), arrays)
            stable, total = stable + int(arrays["stable"].sum()), total + len(arrays["stable"])
            bar.update(1)
    finally:
        bar.close()
    return {"labelled": len(todo), "placements": total, "stable": stable}
