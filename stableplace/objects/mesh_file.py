"""Reading one mesh file into one triangle mesh, with one-line errors.

A leaf of :mod:`stableplace.objects`: :mod:`.meshio` (user meshes) and :mod:`.urdf` (the
meshes a URDF references) both read their files here.
"""

from __future__ import annotations

from pathlib import Path

import trimesh

from stableplace.errors import MeshError, one_line


def read_mesh_file(path: Path, label: str) -> trimesh.Trimesh:
    """Read any file trimesh understands as one triangle mesh (scenes are concatenated).

    The suffix is not checked here, so URDFs can reference formats such as ``.dae``.
    Loader failures of any kind become a :class:`MeshError`: trimesh raises a wide range
    of exception types on corrupt input, and none of them is a bug of ours.
    """
    if not path.is_file():
        raise MeshError(f"{label}: no such file")
    if path.stat().st_size == 0:
        raise MeshError(f"{label}: the file is empty")
    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as exc:  # noqa: BLE001 - see docstring
        raise MeshError(
            f"{label}: cannot read the mesh ({type(exc).__name__}: {one_line(exc)})") from None
    if not isinstance(mesh, trimesh.Trimesh):
        raise MeshError(f"{label}: the file holds no triangle mesh "
                        f"(got {type(mesh).__name__})")
    if len(mesh.faces) == 0:
        # Text or foreign files often parse "successfully" into nothing.
        raise MeshError(f"{label}: no triangles could be read; the file is empty, "
                        f"corrupt or not a valid {path.suffix.lstrip('.').upper()} file")
    return mesh
