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

from stableplace.dataset.storage import safe_name
from stableplace.io import write_atomic, write_json_atomic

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


def save_refined(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write one object's labelled candidates (``quat``, ``stable``) atomically."""
    # A stream, not a name: np.savez would append ".npz" to the temporary name.
    write_atomic(path, lambda stream: np.savez(stream, **arrays))


def record_labelling_run(data: Path, run: dict, source: str) -> None:
    """Append one labelling run to ``<source>/info.json``: objects added to a labelled
    dataset later may be labelled by other networks, and the file says which did which."""
    path = data / SOURCES[source] / "info.json"
    info = json.loads(path.read_text()) if path.is_file() else {}
    if info and "runs" not in info:          # a file from before runs were listed
        info = {"runs": [info]}
    info.setdefault("runs", []).append(run)
    info["note"] = "validation objects are labelled too; training never sees them"
    write_json_atomic(path, info)
