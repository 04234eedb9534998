"""Rigid objects: the procedural mechanical-part catalog, mesh import, mass properties."""

from stableplace.objects.rigid import RigidObject, prepare_mesh

__all__ = ["RigidObject", "prepare_mesh"]
