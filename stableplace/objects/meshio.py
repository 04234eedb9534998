"""Import user meshes (OBJ, STL, PLY, OFF, GLB, URDF) as :class:`RigidObject` and export meshes.

Every problem with a user's file is raised as a one-line :class:`MeshError` that names the
file, so the CLI can print it as is. Unit handling is left to :func:`prepare_mesh`, which
rejects millimetre models with a hint to pass ``scale=0.001``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import trimesh

from stableplace.errors import MeshError
from stableplace.io import write_bytes_atomic
from stableplace.objects.mesh_file import read_mesh_file
from stableplace.objects.rigid import RigidObject, prepare_mesh
from stableplace.objects.urdf import load_urdf_mass, load_urdf_mesh

#: Suffixes read as plain meshes (compared case-insensitively).
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb")
#: Suffix read as a robot description; its geometry becomes one object.
URDF_SUFFIX = ".urdf"
#: Suffixes :func:`save_mesh` can write.
SAVE_SUFFIXES = (".obj", ".stl", ".ply")
#: Category of objects imported from individual files.
DEFAULT_CATEGORY = "custom"


def validate_scale(scale: float, label: str) -> float:
    """Return ``scale`` as a float, or raise when it is not a finite positive number."""
    try:
        value = float(scale)
    except (TypeError, ValueError):
        raise MeshError(f"{label}: scale {scale!r} is not a number") from None
    if not math.isfinite(value) or value <= 0:
        raise MeshError(f"{label}: scale must be a finite number > 0, got {scale!r}")
    return value


def _read_any(path: Path, label: str) -> trimesh.Trimesh:
    """Read a mesh or a URDF, chosen by suffix."""
    suffix = path.suffix.lower()
    if suffix == URDF_SUFFIX:
        return load_urdf_mesh(path)
    if suffix in MESH_SUFFIXES:
        return read_mesh_file(path, label)
    supported = ", ".join((*MESH_SUFFIXES, URDF_SUFFIX))
    raise MeshError(f"{label}: unsupported file type {path.suffix or '(none)'!r}; "
                    f"supported: {supported}")


def load_object(path: str | Path, scale: float = 1.0, name: str | None = None,
                category: str = DEFAULT_CATEGORY, allow_hull_fallback: bool = True
                ) -> RigidObject:
    """Load one mesh or URDF file as a rigid object in metres.

    Args:
        path: a file with a suffix in :data:`MESH_SUFFIXES` or ``.urdf``.
        scale: uniform factor applied to the file's coordinates (``0.001`` for millimetres).
        name: object name; defaults to the file stem.
        category: object category.
        allow_hull_fallback: when False, a mesh that cannot be made watertight is an error
            instead of taking its mass properties from the convex hull.
    """
    label = str(path)
    scale = validate_scale(scale, label)
    file_path = Path(path).expanduser()
    if file_path.is_dir():
        raise MeshError(f"{label}: is a folder, not a mesh file (use load_objects)")
    if not file_path.exists():
        raise MeshError(f"{label}: no such file")
    mesh = _read_any(file_path, label)
    if scale != 1.0:
        mesh.apply_scale(scale)
    mesh, from_hull = prepare_mesh(mesh, label=label, allow_hull_fallback=allow_hull_fallback)
    obj = RigidObject(
        name=name if name is not None else file_path.stem,
        category=category,
        mesh=mesh,
        params={"scale": scale},
        source=str(file_path.resolve()),
        mass_from_hull=from_hull,
    )
    if file_path.suffix.lower() == URDF_SUFFIX:
        mass = load_urdf_mass(file_path)
        if mass is not None:
            # The URDF's mass, spread uniformly: what the hand must hold.
            obj = replace(obj, density=mass / obj.volume)
    return obj


@dataclass(frozen=True)
class _ImportEntry:
    """One file to import, with its category and name candidates (preferred first)."""

    path: Path
    category: str
    names: tuple[str, ...]


def _is_importable(path: Path) -> bool:
    """True for visible mesh files; URDFs in folders are skipped because their meshes
    usually sit next to them and would be imported twice."""
    return (path.is_file() and not path.name.startswith(".")
            and path.suffix.lower() in MESH_SUFFIXES)


def _folder_entries(folder: Path, label: str) -> list[_ImportEntry]:
    """Mesh files under ``folder`` in sorted order, categorised by their parent folder."""
    files = sorted((p for p in folder.rglob("*") if _is_importable(p)),
                   key=lambda p: p.relative_to(folder).as_posix())
    if not files:
        raise MeshError(f"{label}: the folder holds no mesh files "
                        f"({', '.join(MESH_SUFFIXES)})")
    entries = []
    for file in files:
        # The immediate parent is the category, so category/file layouts (e.g. the
        # Mechanical Components Benchmark) and deeper trees both work.
        category = file.parent.name
        relative = file.relative_to(folder)
        entries.append(_ImportEntry(
            path=file,
            category=category,
            names=(f"{category}/{file.stem}", relative.with_suffix("").as_posix(),
                   relative.as_posix()),
        ))
    return entries


def _file_entry(path: Path) -> _ImportEntry:
    """A single explicitly given file: category ``custom``, named by its stem."""
    return _ImportEntry(path=path, category=DEFAULT_CATEGORY,
                        names=(path.stem, path.name, str(path.resolve())))


def _assign_unique_names(entries: list[_ImportEntry]) -> list[str]:
    """Pick each entry's first name candidate, falling back to longer ones on clashes.

    Clashes happen for e.g. ``bolts/a.obj`` next to ``bolts/a.stl``; the fallback keeps
    the order and is deterministic.
    """
    level = [0] * len(entries)
    while True:
        names = [entry.names[lvl] for entry, lvl in zip(entries, level)]
        counts: dict[str, int] = {}
        for name in names:
            counts[name] = counts.get(name, 0) + 1
        clashing = [i for i, name in enumerate(names) if counts[name] > 1]
        if not clashing:
            return names
        for i in clashing:
            if level[i] + 1 >= len(entries[i].names):
                raise MeshError(f"{entries[i].path}: object name {names[i]!r} is used by "
                                "another file; rename one of them")
            level[i] += 1


def _drop_repeated_files(entries: list[_ImportEntry]) -> list[_ImportEntry]:
    """Keep the first entry of each file, so overlapping arguments do not duplicate it."""
    seen: set[Path] = set()
    kept = []
    for entry in entries:
        key = entry.path.resolve()
        if key not in seen:
            seen.add(key)
            kept.append(entry)
    return kept


def load_objects(paths: list[str | Path], scale: float = 1.0,
                 unreadable: list[str] | None = None) -> list[RigidObject]:
    """Load files and folders of meshes as rigid objects.

    A folder is searched recursively; each file's category is the name of the folder that
    directly holds it and its name is ``"<category>/<stem>"``. Files given directly get
    category ``custom`` and their stem as name. Folders are listed in sorted order; the
    given paths keep their order; a file reached twice is imported once.

    The first file that cannot be read raises its :class:`MeshError`, unless
    ``unreadable`` is a list: then each such file's one-line error is appended to it and
    the file is left out (a folder of hundreds of scans with an empty one among them).
    """
    entries: list[_ImportEntry] = []
    for raw in paths:
        path = Path(raw).expanduser()
        if path.is_dir():
            entries.extend(_folder_entries(path, str(raw)))
        else:
            entries.append(_file_entry(path))
    entries = _drop_repeated_files(entries)
    names = _assign_unique_names(entries)
    objects = []
    for entry, name in zip(entries, names):
        try:
            objects.append(load_object(entry.path, scale=scale, name=name,
                                       category=entry.category))
        except MeshError as error:
            if unreadable is None:
                raise
            unreadable.append(str(error))
    return objects


def save_mesh(obj_or_mesh: RigidObject | trimesh.Trimesh, path: str | Path) -> None:
    """Write a mesh (or an object's mesh) to ``path``; the format follows the suffix.

    The file is written to a temporary file in the same folder and then moved into place,
    so readers never see a half-written mesh.
    """
    target = Path(path).expanduser()
    label = str(path)
    mesh = obj_or_mesh.mesh if isinstance(obj_or_mesh, RigidObject) else obj_or_mesh
    if not isinstance(mesh, trimesh.Trimesh):
        raise MeshError(f"{label}: can only save a trimesh.Trimesh or a RigidObject")
    suffix = target.suffix.lower()
    if suffix not in SAVE_SUFFIXES:
        raise MeshError(f"{label}: cannot save as {target.suffix or '(none)'!r}; "
                        f"supported: {', '.join(SAVE_SUFFIXES)}")
    data = mesh.export(file_type=suffix.lstrip("."))
    if isinstance(data, str):
        data = data.encode("utf-8")
    write_bytes_atomic(target, data)


__all__ = ["MESH_SUFFIXES", "load_object", "load_objects", "save_mesh", "read_mesh_file",
           "validate_scale"]
