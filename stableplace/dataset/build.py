"""Building a ground-truth dataset: drops, placement types and touching placements per object.

Objects are independent: each has its own seed, derived from the build seed and its name,
and its own PyBullet world, so the result does not depend on the number of workers or the
order in which they finish. Finished objects are skipped on a rerun.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from tqdm import tqdm

from stableplace.dataset.storage import (FORMAT_VERSION, MANIFEST, OBJECTS_DIR, ObjectRecord,
                                         object_path, read_object, stored_recipe, summarize,
                                         write_object)
from stableplace.dataset.types import DEFAULT_BANDWIDTH, placement_types
from stableplace.errors import DatasetError
from stableplace.geometry.pose import Pose
from stableplace.geometry.rotations import matrix_to_quat, rotation_about_z
from stableplace.io import folder_lock, remove_temporaries, write_json_atomic
from stableplace.objects.rigid import RigidObject
from stableplace.parallel import Executor, run_tasks
from stableplace.seeding import object_seed
from stableplace.sim.drops import DropConfig, drop_object
from stableplace.sim.observe import ObservationConfig, observe_placement
from stableplace.sim.placements import sample_touching_placements
from stableplace.sim.world import resting_position
from stableplace.version import __version__


@dataclass(frozen=True)
class Recipe:
    """Everything that determines an object's ground truth besides the object itself."""

    drops: int = 1000
    placements: int = 200
    observations: int = 4
    surface_points: int = 2048
    seed: int = 0
    bandwidth: float | str = DEFAULT_BANDWIDTH
    drop: DropConfig = field(default_factory=DropConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)

    def to_dict(self) -> dict:
        return {"format_version": FORMAT_VERSION, **asdict(self)}


@dataclass(frozen=True)
class ObjectSpec:
    """What to build: a catalog part (made in the worker) or an already loaded object."""

    name: str
    category: str
    split: str
    catalog_seed: int | None = None
    obj: RigidObject | None = None

    def load(self) -> RigidObject:
        if self.obj is not None:
            return self.obj
        from stableplace.objects.catalog import make_part
        return make_part(self.category, self.catalog_seed, self.split)


def catalog_specs(split: str, objects_per_category: int,
                  categories: list[str] | None = None, first_seed: int = 0
                  ) -> list[ObjectSpec]:
    from stableplace.objects.catalog import catalog_entries, part_name
    return [ObjectSpec(part_name(cat, sp, seed), cat, sp, catalog_seed=seed)
            for cat, sp, seed in catalog_entries(split, objects_per_category, categories,
                                                 first_seed)]


def object_specs(objects: list[RigidObject]) -> list[ObjectSpec]:
    return [ObjectSpec(o.name, o.category, o.split, obj=o) for o in objects]


def build_record(obj: RigidObject, recipe: Recipe, progress=None) -> ObjectRecord:
    """Simulate the ground truth of one object (paper Sec. IV-A)."""
    drop_rng, type_rng, placement_rng, observation_rng, surface_rng = (
        np.random.default_rng(s) for s in object_seed(recipe.seed, obj.name).spawn(5))
    drops = drop_object(obj, recipe.drops, drop_rng, recipe.drop, progress=progress)
    types, drop_type = placement_types(
        obj, drops.stable_rotation, drops.stable_position, drops.contact_points,
        drops.settled, type_rng, recipe.bandwidth)
    resting = drops.stable_rotation[drop_type >= 0]
    placements = sample_touching_placements(
        obj, recipe.placements, resting, placement_rng, recipe.drop.physics, recipe.drop.rest)
    observations = observe_initial_placements(
        obj, drops, drop_type, recipe.observations, recipe.observation, observation_rng,
        recipe.drop.physics)
    down = [t.down for t in types]
    return ObjectRecord(
        obj=obj, seed=recipe.seed, recipe=recipe.to_dict(),
        drops={
            "start_position": drops.start_position,
            "start_quat": matrix_to_quat(drops.start_rotation),
            "stable_position": drops.stable_position,
            "stable_quat": matrix_to_quat(drops.stable_rotation),
            "midair_position": drops.midair_position,
            "midair_quat": matrix_to_quat(drops.midair_rotation),
            "contact_points": drops.contact_points,
            "contact_kind": drops.contact_kind.astype(np.int8),
            "settled": drops.settled.astype(bool),
            "sim_time": drops.sim_time,
            "type": drop_type.astype(np.int32),
        },
        types={
            "frequency": np.array([t.frequency for t in types]),
            "position": np.array([t.position for t in types]).reshape(-1, 3),
            "quat": matrix_to_quat(np.array([t.rotation for t in types]).reshape(-1, 3, 3))
            .reshape(-1, 4),
            "contact_points": np.array([t.contact_points for t in types]).reshape(-1, 3, 3),
            "down": np.concatenate(down) if down else np.empty((0, 3)),
            "down_type": np.concatenate([np.full(len(d), k) for k, d in enumerate(down)])
            .astype(np.int32) if down else np.empty(0, dtype=np.int32),
        },
        placements={
            "position": placements["position"],
            "quat": matrix_to_quat(placements["rotation"]).reshape(-1, 4),
            "stable": placements["stable"].astype(bool),
            "angle_change": placements["angle_change"],
            "height_change": placements["height_change"],
            "origin": placements["origin"].astype(np.int8),
        },
        observations=observations,
        surface=surface_sample(obj, recipe.surface_points, surface_rng),
    )


def observe_initial_placements(obj: RigidObject, drops, drop_type: np.ndarray, count: int,
                               config: ObservationConfig, rng: np.random.Generator,
                               physics=None) -> dict[str, np.ndarray]:
    """Observed clouds of ``obj`` in ``count`` stable initial placements.

    The placements cycle through the types, most frequent first, so that every type is an
    initial placement when ``count`` allows; each is a real drop's resting orientation of
    that type with a random yaw, moved to x = y = 0. Clouds of different sizes are stored
    one after another, ``offsets`` marking where each starts.
    """
    type_ids = np.unique(drop_type[drop_type >= 0])
    clouds, rotations, positions, chosen_types, chosen_drops = [], [], [], [], []
    for k in range(count if len(type_ids) else 0):
        type_id = type_ids[k % len(type_ids)]
        drop = int(rng.choice(np.flatnonzero(drop_type == type_id)))
        rotation = rotation_about_z(rng.uniform(0, 2 * np.pi)) @ drops.stable_rotation[drop]
        position = resting_position(obj, rotation)
        clouds.append(observe_placement(obj, Pose(rotation, position), config, rng, physics))
        rotations.append(rotation)
        positions.append(position)
        chosen_types.append(type_id)
        chosen_drops.append(drop)
    sizes = [len(c) for c in clouds]
    return {
        "points": np.concatenate([c.points for c in clouds]).astype(np.float32)
        if clouds else np.empty((0, 3), np.float32),
        "normals": np.concatenate([c.normals for c in clouds]).astype(np.float32)
        if clouds else np.empty((0, 3), np.float32),
        "offsets": np.r_[0, np.cumsum(sizes)].astype(np.int64),
        "quat": matrix_to_quat(np.array(rotations).reshape(-1, 3, 3)).reshape(-1, 4),
        "position": np.array(positions).reshape(-1, 3),
        "type": np.array(chosen_types, dtype=np.int32),
        "drop": np.array(chosen_drops, dtype=np.int32),
    }


def surface_sample(obj: RigidObject, count: int, rng: np.random.Generator
                   ) -> dict[str, np.ndarray]:
    """Points and normals spread uniformly over the whole surface (object frame)."""
    points, faces = trimesh.sample.sample_surface(obj.mesh, count, seed=rng)
    return {"points": np.asarray(points, dtype=np.float32),
            "normals": np.asarray(obj.mesh.face_normals[faces], dtype=np.float32)}


def _build_one(spec: ObjectSpec, recipe: Recipe) -> ObjectRecord:
    return build_record(spec.load(), recipe)


def plan_build(root: Path, specs: list[ObjectSpec], recipe: Recipe, overwrite: bool
               ) -> tuple[list[ObjectSpec], list[ObjectSpec]]:
    """Split specs into (to build, already done). A finished object of another recipe is
    an error unless ``overwrite``: mixing recipes in one dataset would go unnoticed."""
    names = [s.name for s in specs]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise DatasetError(f"duplicate object names: {', '.join(duplicates[:5])}")
    todo, done = [], []
    wanted = json.loads(json.dumps(recipe.to_dict()))
    for spec in specs:
        found = stored_recipe(object_path(root, spec.name))
        if found is None or overwrite:
            todo.append(spec)
        elif found == wanted:
            done.append(spec)
        else:
            raise DatasetError(
                f"{object_path(root, spec.name)} was built with another recipe "
                "(drops, seed or simulation settings); use --overwrite or another folder")
    return todo, done


def _listed_entries(root: Path, recipe: Recipe) -> dict[str, dict]:
    """Manifest entries of an existing build of the same recipe whose files are there."""
    manifest = root / MANIFEST
    if not manifest.is_file():
        return {}
    content = json.loads(manifest.read_text())
    if content.get("recipe") != json.loads(json.dumps(recipe.to_dict())):
        return {}
    return {entry["name"]: entry for entry in content.get("objects", [])
            if (root / OBJECTS_DIR / entry["file"]).is_file()}


def build_dataset(root: Path, specs: list[ObjectSpec], recipe: Recipe,
                  executor: Executor = Executor(), overwrite: bool = False,
                  show_progress: bool = True) -> dict:
    """Build (or finish building) a dataset folder and return its manifest.

    Workers (processes or Ray tasks, :mod:`stableplace.parallel`) simulate; this process
    writes each object file atomically as it arrives and rewrites the manifest after it,
    so the manifest always lists exactly the complete object files, whenever the build is
    interrupted.

    One build at a time per folder: a second one raises :class:`StableplaceError` at once
    (:func:`stableplace.io.folder_lock`) instead of racing for the manifest.
    """
    root = Path(root)
    with folder_lock(root, "built"):
        return _build_locked(root, specs, recipe, executor, overwrite, show_progress)


def _build_locked(root: Path, specs: list[ObjectSpec], recipe: Recipe, executor: Executor,
                  overwrite: bool, show_progress: bool) -> dict:
    """:func:`build_dataset`'s work, run while this process holds the folder's lock."""
    # Safe under the lock: every temporary file here is a killed build's.
    remove_temporaries(root)
    remove_temporaries(root / OBJECTS_DIR)
    todo, done = plan_build(root, specs, recipe, overwrite)
    # Objects an earlier build put in the folder stay listed (a build may add categories).
    entries = _listed_entries(root, recipe)
    entries.update({s.name: summarize(read_object(object_path(root, s.name)),
                                      object_path(root, s.name))
                    for s in done if s.name not in entries})
    order = list(entries) + [s.name for s in specs if s.name not in entries]

    def save_manifest() -> dict:
        manifest = {"format_version": FORMAT_VERSION, "stableplace": __version__,
                    "recipe": recipe.to_dict(),
                    "objects": [entries[n] for n in order if n in entries]}
        write_json_atomic(root / MANIFEST, manifest)
        return manifest

    save_manifest()
    bar = tqdm(total=len(specs), initial=len(done), unit="object", disable=not show_progress,
               desc="dataset")
    try:
        for record in run_tasks(_build_one, [(spec, recipe) for spec in todo], executor):
            path = object_path(root, record.obj.name)
            write_object(path, record)
            entries[record.obj.name] = summarize(record, path)
            save_manifest()
            bar.update(1)
    finally:
        bar.close()
    return save_manifest()
