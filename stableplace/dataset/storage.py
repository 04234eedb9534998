"""One HDF5 file per object, written atomically, plus a JSON manifest per dataset folder.

Layout of ``<dataset>/objects/<name>.h5`` (format version 2)::

    attrs        name, category, split, source, params (JSON), density, mass, com, inertia,
                 mass_from_hull, seed, recipe (JSON), format_version, complete
    mesh/        vertices (V, 3) m, faces (F, 3)
    drops/       start_/stable_/midair_ position (N, 3) and quat (N, 4, xyzw),
                 contact_points (N, 3, 3) object frame, contact_kind (N,), settled (N,),
                 sim_time (N,) s, type (N,) placement type or −1
    types/       frequency (T,), position (T, 3), quat (T, 4), contact_points (T, 3, 3),
                 down (K, 3) with down_type (K,): the merged cluster directions of each type
    placements/  position (P, 3), quat (P, 4), stable (P,), angle_change (P,) rad,
                 height_change (P,) m, origin (P,): 0 random orientation, 1 perturbed stable
    observations/ fused camera clouds of the object in K stable initial placements:
                 points (ΣN, 3) and normals (ΣN, 3) float32, world frame, cloud k is rows
                 offsets[k]:offsets[k+1]; quat (K, 4) and position (K, 3) the object pose
                 observed; type (K,) its placement type; drop (K,) the drop it came from
    surface/     points (S, 3), normals (S, 3): uniform sample of the whole surface, object frame

A file is written under a temporary name and renamed when complete, so a killed build
never leaves a half-written object behind.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import trimesh

from stableplace.errors import DatasetError
from stableplace.geometry.pointcloud import PointCloud
from stableplace.geometry.pose import Pose
from stableplace.geometry.rotations import quat_to_matrix
from stableplace.io import atomic_path
from stableplace.objects.rigid import RigidObject

FORMAT_VERSION = 2
OBJECTS_DIR = "objects"
GROUPS = ("drops", "types", "placements", "observations", "surface")
MANIFEST = "manifest.json"


def safe_name(name: str) -> str:
    """File name for an object name (folder imports use ``category/stem``)."""
    return re.sub(r"[^A-Za-z0-9._-]+", "__", name)


def object_path(root: Path, name: str) -> Path:
    return Path(root) / OBJECTS_DIR / f"{safe_name(name)}.h5"


@dataclass
class ObjectRecord:
    """Everything stored for one object, as NumPy arrays (see the module docstring)."""

    obj: RigidObject
    seed: int
    recipe: dict
    drops: dict[str, np.ndarray]
    types: dict[str, np.ndarray]
    placements: dict[str, np.ndarray]
    observations: dict[str, np.ndarray]
    surface: dict[str, np.ndarray]
    #: R's labelled outputs (:mod:`stableplace.dataset.refined`), stored beside the file.
    refined: dict[str, np.ndarray] | None = None
    #: The cloud hull's stable poses, labelled (the same module, source ``hull``).
    hull: dict[str, np.ndarray] | None = None

    @property
    def observation_count(self) -> int:
        return int(len(self.observations["type"]))

    def observation(self, index: int) -> tuple[PointCloud, Pose]:
        """Observed cloud ``index`` (world frame) and the object's pose it shows."""
        start, stop = self.observations["offsets"][index:index + 2]
        cloud = PointCloud(self.observations["points"][start:stop].astype(np.float64),
                           self.observations["normals"][start:stop].astype(np.float64))
        return cloud, Pose(quat_to_matrix(self.observations["quat"][index]),
                           self.observations["position"][index])

    @property
    def drop_count(self) -> int:
        return int(len(self.drops["settled"]))

    @property
    def type_count(self) -> int:
        return int(len(self.types["frequency"]))

    def type_summary(self) -> list[dict]:
        """JSON-able summary of the types: id, frequency, down directions."""
        down, owner = self.types["down"], self.types["down_type"]
        return [{"id": k, "frequency": round(float(f), 6),
                 "down": np.round(down[owner == k], 6).tolist()}
                for k, f in enumerate(self.types["frequency"])]

    def type_rotation(self, type_id: int) -> np.ndarray:
        return quat_to_matrix(self.types["quat"][type_id])


def _write_group(group: h5py.Group, arrays: dict[str, np.ndarray]) -> None:
    for key in sorted(arrays):
        group.create_dataset(key, data=np.asarray(arrays[key]))


def write_object(path: Path, record: ObjectRecord) -> None:
    """Write ``record`` to ``path`` atomically (temporary file in the same folder, rename)."""
    obj = record.obj
    with atomic_path(path) as temporary:
        with h5py.File(temporary, "w", track_order=True) as f:
            attrs = {
                "format_version": FORMAT_VERSION, "name": obj.name, "category": obj.category,
                "split": obj.split, "source": obj.source,
                "params": json.dumps(obj.params, sort_keys=True), "density": obj.density,
                "mass": obj.mass, "com": obj.com, "inertia": obj.inertia,
                "mass_from_hull": obj.mass_from_hull, "seed": record.seed,
                "recipe": json.dumps(record.recipe, sort_keys=True),
            }
            for key, value in attrs.items():
                f.attrs[key] = value
            _write_group(f.create_group("mesh"), {
                "vertices": np.asarray(obj.mesh.vertices, dtype=np.float64),
                "faces": np.asarray(obj.mesh.faces, dtype=np.int64)})
            for group in GROUPS:
                _write_group(f.create_group(group), getattr(record, group))
            f.attrs["complete"] = True


def read_object(path: Path) -> ObjectRecord:
    """Read one object file; a missing, corrupt or foreign file raises :class:`DatasetError`."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no such dataset file")
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format_version") != FORMAT_VERSION or not f.attrs.get("complete"):
                raise DatasetError(f"{path}: not a complete stableplace object file "
                                   f"(format version {FORMAT_VERSION})")
            a = f.attrs
            mesh = trimesh.Trimesh(f["mesh/vertices"][()], f["mesh/faces"][()], process=False)
            obj = RigidObject(
                name=str(a["name"]), category=str(a["category"]), mesh=mesh,
                split=str(a["split"]), params=json.loads(a["params"]), source=str(a["source"]),
                density=float(a["density"]), mass_from_hull=bool(a["mass_from_hull"]))
            groups = {g: {k: f[g][k][()] for k in f[g]} for g in GROUPS}
            return ObjectRecord(obj=obj, seed=int(a["seed"]), recipe=json.loads(a["recipe"]),
                                **groups)
    except DatasetError:
        raise
    except (OSError, KeyError, ValueError) as exc:
        raise DatasetError(f"{path}: unreadable dataset file ({type(exc).__name__}: "
                           f"{' '.join(str(exc).split())})") from None


def stored_recipe(path: Path) -> dict | None:
    """The recipe of a complete object file, or None if the file is missing or incomplete."""
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format_version") == FORMAT_VERSION and f.attrs.get("complete"):
                return json.loads(f.attrs["recipe"])
    except (OSError, KeyError, ValueError):
        return None
    return None


def object_files(root: Path) -> list[Path]:
    """The object files of a dataset folder (sorted), or ``[root]`` for one file.

    Raises:
        DatasetError: ``root`` does not exist, or is a folder without a dataset (neither a
            manifest nor an objects folder: a typo'd path must not read as 0 objects).
    """
    root = Path(root)
    if root.is_file():
        return [root]
    if not root.is_dir():
        raise DatasetError(f"{root}: no such dataset folder")
    if not (root / MANIFEST).is_file() and not (root / OBJECTS_DIR).is_dir():
        raise DatasetError(f"{root}: not a stableplace dataset folder (no {MANIFEST} and no "
                           f"{OBJECTS_DIR}/; see stableplace dataset build)")
    return sorted((root / OBJECTS_DIR).glob("*.h5"))


def summarize(record: ObjectRecord, path: Path) -> dict:
    """Manifest entry of one object."""
    return {
        "name": record.obj.name, "category": record.obj.category, "split": record.obj.split,
        "file": str(path.name), "drops": record.drop_count,
        "settled": int(np.sum(record.drops["settled"])),
        "placements": int(len(record.placements["stable"])),
        "observations": [{"type": int(t), "points": int(b - a)} for t, a, b in zip(
            record.observations["type"], record.observations["offsets"][:-1],
            record.observations["offsets"][1:])],
        "types": record.type_summary(),
    }

