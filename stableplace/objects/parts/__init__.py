"""Mesh builders for the procedural mechanical-part catalog, one topic per module.

Every builder takes a mapping of named parameters (lengths in metres, ratios unitless,
counts as integers) and returns a closed ``trimesh.Trimesh`` in the part's natural frame.
The parameter ranges, the train/test split and the public API live in
:mod:`stableplace.objects.catalog`.
"""

from stableplace.objects.parts import (
    assemblies,
    bearings,
    brackets,
    fasteners,
    fittings,
    nuts,
    pins,
    rings,
    transmission,
)

__all__ = ["assemblies", "bearings", "brackets", "fasteners", "fittings", "nuts", "pins", "rings",
           "transmission"]
