"""Random block assemblies: training shapes that no catalog category describes.

The named categories are families of one design each, so the networks learn their
placements partly by recognising the family. A block assembly is a base solid (box,
cylinder or prism) with one to three smaller solids fused onto its faces and optional
through holes, laid out by a seeded generator: random shapes in the spirit of procedural
"random objects" used to train grasping networks. They exist only in the training split,
to widen what D and R see; no test category is built from them.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import trimesh

from stableplace.objects.parts import _shapes as sh

#: Primitive solids an assembly is made of.
PRIMITIVES = ("box", "cylinder", "prism")


def _primitive(kind: str, size: np.ndarray, rng: np.random.Generator) -> trimesh.Trimesh:
    """A solid of ``kind`` filling the box ``size`` (x, y, z), centred on the origin."""
    hx, hy, hz = size / 2
    if kind == "box":
        return sh.box(-hx, hx, -hy, hy, -hz, hz)
    radius = min(hx, hy)
    if kind == "cylinder":
        return sh.cylinder(radius, -hz, hz)
    corners = int(rng.integers(3, 9))
    return sh.extrude(sh.regular_polygon(corners, radius, float(rng.uniform(0, 360))), -hz, hz)


def _z_to(mesh: trimesh.Trimesh, axis: int) -> trimesh.Trimesh:
    """A solid built along z turned so that its z runs along ``axis`` (0, 1, 2)."""
    return sh.z_to_x(mesh) if axis == 0 else sh.z_to_y(mesh) if axis == 1 else mesh


def _turned_up(mesh: trimesh.Trimesh, size: np.ndarray, rng: np.random.Generator
               ) -> tuple[trimesh.Trimesh, np.ndarray]:
    """The solid with a random one of its axes up, and its new axis-aligned size."""
    axis = int(rng.integers(3))
    return _z_to(mesh, axis), size[[[2, 1, 0], [0, 2, 1], [0, 1, 2]][axis]]


@sh.finished
def build_block_assembly(p: Mapping[str, float]) -> trimesh.Trimesh:
    """A base solid with ``features`` smaller solids fused onto random faces and ``holes``
    through holes; the layout comes from the integer ``layout`` (a seed).

    Params: ``size`` the base's first side (m); ``aspect_y``, ``aspect_z`` its other two
    sides / ``size``; ``features`` solids added (1–3); ``holes`` through holes (0–2);
    ``layout`` seed of the shapes, sizes and positions.
    """
    rng = np.random.default_rng(int(p["layout"]))
    base_size = p["size"] * np.array([1.0, p["aspect_y"], p["aspect_z"]])
    base = _primitive(str(rng.choice(PRIMITIVES)), base_size, rng)
    body = base
    half = (base.bounds[1] - base.bounds[0]) / 2
    for _ in range(int(p["features"])):
        size = base_size * rng.uniform(0.25, 0.8, 3)
        solid, size = _turned_up(_primitive(str(rng.choice(PRIMITIVES)), size, rng), size, rng)
        # Onto a random face of the base's bounding box, sunk into it by a third of its
        # depth; on a round or polygonal base that may miss it, and a solid that does not
        # fuse into one body with the rest is left out.
        axis, sign = int(rng.integers(3)), float(rng.choice([-1.0, 1.0]))
        centre = rng.uniform(-0.6, 0.6, 3) * half
        centre[axis] = sign * (half[axis] + size[axis] / 6)
        fused = sh.union(body, sh.translated(solid, centre))
        if _pieces(fused) == 1:
            body = fused
    extent = body.bounds[1] - body.bounds[0]
    cutters = []
    for _ in range(int(p["holes"])):
        axis = int(rng.integers(3))
        others = [a for a in range(3) if a != axis]
        radius = float(rng.uniform(0.08, 0.2) * min(base_size[others]))
        centre = rng.uniform(-0.5, 0.5, 3) * half
        length = extent[axis] * 2 + 2 * sh.OVERSHOOT
        cutter = _z_to(sh.cylinder(radius, -length / 2, length / 2), axis)
        cutters.append(sh.translated(cutter, centre))
    drilled = sh.difference(body, *cutters)
    # A hole may cut a fused solid off the base: then the assembly stays undrilled.
    return drilled if _pieces(drilled) == 1 else body


def _pieces(mesh: trimesh.Trimesh) -> int:
    return len(mesh.split(only_watertight=False))
