"""The rigid object every stage works with: a watertight mesh in metres plus its mass properties.

The object frame is the mesh's own frame (for an imported file, the file's frame after its
scale). Poses of the object always map this frame to the world; the centre of mass is *not*
moved to the origin, so that poses stay meaningful to the user who supplied the mesh.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import trimesh

from stableplace.errors import MeshError

log = logging.getLogger(__name__)

#: Steel; mass only scales the dynamics, the resting poses do not depend on it.
DEFAULT_DENSITY = 7800.0
#: A part whose largest extent exceeds this is almost surely modelled in millimetres.
MAX_EXTENT_M = 1.5
#: Below this the mesh is degenerate (or modelled in kilometres).
MIN_EXTENT_M = 5e-4


@dataclass(frozen=True, eq=False)
class RigidObject:
    """A rigid, uniform-density object.

    Attributes:
        name: unique name, e.g. ``"t_nut-test-0003"`` or a file stem.
        category: e.g. ``"t_nut"``; imported files use their folder name or ``"custom"``.
        mesh: watertight triangle mesh in metres, object frame.
        split: ``"train"``, ``"test"`` or ``"custom"``.
        params: the generator parameters (catalog parts) or import options.
        source: where it came from, for provenance (``"catalog"`` or a path).
        density: kg/m³.
        mass_from_hull: True when the mesh could not be made watertight and the mass
            properties come from its convex hull (see :func:`prepare_mesh`).
    """

    name: str
    category: str
    mesh: trimesh.Trimesh
    split: str = "custom"
    params: dict = field(default_factory=dict)
    source: str = ""
    density: float = DEFAULT_DENSITY
    mass_from_hull: bool = False

    def scaled(self, factor: float) -> "RigidObject":
        """The same part ``factor`` times larger (a 3D-printed model of it, say): the name
        gets ``-x<factor>``, ``params`` the factor; the mass properties follow."""
        if not np.isfinite(factor) or factor <= 0:
            raise MeshError(f"scale must be a positive number, got {factor!r}")
        mesh = self.mesh.copy()
        mesh.apply_scale(factor)
        return RigidObject(name=f"{self.name}-x{factor:g}", category=self.category, mesh=mesh,
                           split=self.split, params={**self.params, "scale": factor},
                           source=self.source, density=self.density,
                           mass_from_hull=self.mass_from_hull)

    @cached_property
    def hull(self) -> trimesh.Trimesh:
        """Convex hull: an exact collision shape for contact with a plane."""
        return self.mesh.convex_hull

    @cached_property
    def _mass_mesh(self) -> trimesh.Trimesh:
        return self.hull if self.mass_from_hull else self.mesh

    @cached_property
    def volume(self) -> float:
        return float(self._mass_mesh.volume)

    @property
    def mass(self) -> float:
        return self.density * self.volume

    @cached_property
    def com(self) -> np.ndarray:
        """Centre of mass of the real (non-convex) solid, object frame."""
        return np.asarray(self._mass_mesh.center_mass, dtype=float)

    @cached_property
    def inertia(self) -> np.ndarray:
        """3×3 inertia tensor about the centre of mass, object axes, kg·m²."""
        return np.asarray(self._mass_mesh.moment_inertia, dtype=float) * self.density

    @cached_property
    def extent(self) -> float:
        """Largest side of the axis-aligned bounding box, metres."""
        return float(np.max(self.mesh.extents))

    def surface_points(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """``count`` points sampled uniformly on the surface, object frame."""
        points, _ = trimesh.sample.sample_surface(self.mesh, count, seed=rng)
        return np.asarray(points, dtype=float)


def prepare_mesh(mesh: trimesh.Trimesh, label: str, allow_hull_fallback: bool = True
                 ) -> tuple[trimesh.Trimesh, bool]:
    """Check and repair a mesh for use as a rigid object.

    Rules (documented in ``docs/objects.md``):

    * empty, non-finite or flat meshes are rejected;
    * a largest extent above ``MAX_EXTENT_M`` is taken as a millimetre model and rejected
      with a hint to pass ``scale=0.001``;
    * a non-watertight mesh is repaired (merge vertices, remove degenerate faces, fill
      holes, fix winding); if it is still open, its convex hull supplies the mass
      properties (the second return value is then True), because resting on a plane
      depends only on the hull and the centre of mass.

    Returns:
        The cleaned mesh and whether mass properties must come from the hull.
    """
    if not isinstance(mesh, trimesh.Trimesh):
        raise MeshError(f"{label}: not a triangle mesh")
    if len(mesh.faces) == 0 or len(mesh.vertices) < 4:
        raise MeshError(f"{label}: the mesh is empty")
    if not np.all(np.isfinite(mesh.vertices)):
        raise MeshError(f"{label}: the mesh has NaN or infinite vertices")
    mesh = mesh.copy()
    mesh.merge_vertices()
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0:
        raise MeshError(f"{label}: the mesh has only degenerate faces")
    extents = mesh.extents
    if extents.max() > MAX_EXTENT_M:
        raise MeshError(
            f"{label}: largest extent {extents.max():.4g} is over {MAX_EXTENT_M} m; "
            "the mesh looks like it is in millimetres (use --scale 0.001)")
    if extents.min() < MIN_EXTENT_M:
        raise MeshError(
            f"{label}: the mesh is flat or tiny (smallest extent {extents.min():.3g} m); "
            "check its unit (use --scale)")
    from_hull = False
    if not mesh.is_watertight:
        trimesh.repair.fill_holes(mesh)
        trimesh.repair.fix_winding(mesh)
        trimesh.repair.fix_normals(mesh)
    if mesh.is_watertight:
        if mesh.volume < 0:
            mesh.invert()
    else:
        if not allow_hull_fallback:
            raise MeshError(f"{label}: the mesh is not watertight and could not be repaired")
        log.warning("%s: mesh is not watertight after repair; using its convex hull "
                    "for mass properties", label)
        from_hull = True
    volume = mesh.convex_hull.volume if from_hull else mesh.volume
    if not np.isfinite(volume) or volume < (MIN_EXTENT_M ** 3):
        raise MeshError(f"{label}: the mesh encloses no volume")
    return mesh, from_hull
