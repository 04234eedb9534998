"""Solid-modelling helpers shared by the part builders.

Profiles are 2-D ``manifold3d.CrossSection`` objects (the environment has no shapely, and
manifold's polygon union/offset/hull is robust); they are turned into solids by extrusion
along +z or revolution about z. Solids are ``trimesh.Trimesh`` objects, combined by
manifold's booleans (the engine behind ``trimesh.boolean``, called here in double
precision; see the note above :func:`union`), which always return closed, oriented meshes.
Every builder ends with :func:`finish` (use the :func:`finished` decorator).

Conventions: lengths in metres, angles in degrees where named ``*_deg``; a part's main
axis is z unless a builder says otherwise.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np
import trimesh
from manifold3d import CrossSection, Error, FillRule, JoinType, Manifold, Mesh64, OpType
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

#: Segments on a full circle: smooth enough for resting contact, cheap enough that a part
#: stays well under the 6000-face budget after a few booleans.
SECTIONS = 32
#: Cutters overshoot the solid they cut by this much, so no two faces are coplanar
#: (coplanar faces make booleans leave slivers).
OVERSHOOT = 1e-4

#: Edges shorter than this are artefacts of booleans, never features of a part; it is
#: ten times the merge distance of the checks downstream.
WELD_TOLERANCE = 1e-7
#: The longest edge :func:`weld` may collapse to remove a needle triangle: far below any
#: feature of a part, so the collapse cannot change its shape.
MAX_COLLAPSE = 5e-5


# --- 2-D profiles -------------------------------------------------------------------------

def polygon(points: Sequence[Sequence[float]]) -> CrossSection:
    """A simple polygon from (x, y) points in either winding order."""
    return CrossSection([np.asarray(points, dtype=float)], FillRule.NonZero)


def circle(radius: float, center: Sequence[float] = (0.0, 0.0),
           sections: int = SECTIONS) -> CrossSection:
    return CrossSection.circle(float(radius), int(sections)).translate(
        (float(center[0]), float(center[1])))


def rectangle(x0: float, x1: float, y0: float, y1: float) -> CrossSection:
    return polygon([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])


def regular_polygon(count: int, circumradius: float, phase_deg: float = 0.0) -> CrossSection:
    angles = np.radians(phase_deg) + np.arange(count) * 2.0 * math.pi / count
    return polygon(np.column_stack([np.cos(angles), np.sin(angles)]) * circumradius)


def hexagon(across_flats: float) -> CrossSection:
    """Regular hexagon centred on the origin with two flats parallel to x."""
    return regular_polygon(6, across_flats / math.sqrt(3.0), phase_deg=0.0)


def hull(*profiles: CrossSection) -> CrossSection:
    return CrossSection.batch_hull(list(profiles))


def stadium(length: float, width: float, sections: int = SECTIONS) -> CrossSection:
    """Slot shape along x: a rectangle with semicircular ends, overall ``length``×``width``."""
    offset = max(length - width, 0.0) / 2.0
    return hull(circle(width / 2.0, (-offset, 0.0), sections),
                circle(width / 2.0, (offset, 0.0), sections))


def inset(profile: CrossSection, distance: float) -> CrossSection:
    """The profile shrunk by ``distance`` with sharp (mitred) corners kept sharp."""
    return profile.offset(-float(distance), JoinType.Miter)


def hex_corner_radius(across_flats: float) -> float:
    return across_flats / math.sqrt(3.0)


# --- solids from profiles -----------------------------------------------------------------

def to_trimesh(solid: Manifold) -> trimesh.Trimesh:
    mesh = solid.to_mesh64()
    return trimesh.Trimesh(vertices=np.asarray(mesh.vert_properties, dtype=float)[:, :3],
                           faces=np.asarray(mesh.tri_verts, dtype=np.int64), process=False)


def extrude(profile: CrossSection, z0: float, z1: float) -> trimesh.Trimesh:
    """The profile swept along +z from ``z0`` to ``z1``."""
    return to_trimesh(profile.extrude(float(z1 - z0)).translate((0.0, 0.0, float(z0))))


def revolve(profile: CrossSection | Sequence[Sequence[float]], sections: int = SECTIONS,
            degrees: float = 360.0) -> trimesh.Trimesh:
    """A solid of revolution about z; the profile's x is the radius, its y is z.

    ``sections`` counts segments on a full turn; a partial turn (``degrees`` < 360, swept
    counter-clockwise from the xz plane) gets its share of them.
    """
    if not isinstance(profile, CrossSection):
        profile = polygon(profile)
    # manifold spreads the segment count it is given over the swept angle.
    segments = max(3, math.ceil(sections * degrees / 360.0))
    return to_trimesh(profile.revolve(int(segments), float(degrees)))


def cylinder(radius: float, z0: float, z1: float, center: Sequence[float] = (0.0, 0.0),
             sections: int = SECTIONS) -> trimesh.Trimesh:
    return extrude(circle(radius, center, sections), z0, z1)


def tube(outer_radius: float, inner_radius: float, z0: float, z1: float,
         sections: int = SECTIONS) -> trimesh.Trimesh:
    return revolve(rectangle(inner_radius, outer_radius, z0, z1), sections)


def frustum(bottom_radius: float, top_radius: float, z0: float, z1: float,
            sections: int = SECTIONS) -> trimesh.Trimesh:
    return revolve([(0.0, z0), (bottom_radius, z0), (top_radius, z1), (0.0, z1)], sections)


def convex_loft(levels: Sequence[tuple[CrossSection, float]]) -> trimesh.Trimesh:
    """Convex hull of convex outlines placed at heights z: chamfered or tapered bars."""
    points = [np.column_stack([ring, np.full(len(ring), z)])
              for profile, z in levels for ring in profile.to_polygons()]
    return to_trimesh(Manifold.hull_points(np.vstack(points)))


def box(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float) -> trimesh.Trimesh:
    return extrude(rectangle(x0, x1, y0, y1), z0, z1)


def chamfered_cylinder(radius: float, z0: float, z1: float,
                       bottom_radius: float | None = None, top_radius: float | None = None,
                       angle_deg: float = 45.0, sections: int = SECTIONS) -> trimesh.Trimesh:
    """A cylinder whose end faces shrink to ``bottom_radius``/``top_radius``.

    ``angle_deg`` is the chamfer angle measured from the end face: 30° is the nut chamfer
    (intersect a hex prism with this to cut its corners), 45° the usual edge break.
    """
    slope = math.tan(math.radians(angle_deg))
    r_bottom = radius if bottom_radius is None else bottom_radius
    r_top = radius if top_radius is None else top_radius
    rise_bottom = (radius - r_bottom) * slope
    rise_top = (radius - r_top) * slope
    height = z1 - z0
    if rise_bottom + rise_top >= height:
        # Very short bodies: keep both chamfers but stop them meeting in a knife edge.
        scale = 0.45 * height / (rise_bottom + rise_top)
        rise_bottom, rise_top = rise_bottom * scale, rise_top * scale
        r_bottom = radius - rise_bottom / slope
        r_top = radius - rise_top / slope
    profile = [(0.0, z0), (r_bottom, z0)]
    if rise_bottom > 0.0:
        profile.append((radius, z0 + rise_bottom))
    if rise_top > 0.0:
        profile.append((radius, z1 - rise_top))
    profile += [(r_top, z1), (0.0, z1)]
    return revolve(profile, sections)


def spherical_cap_points(base_radius: float, height: float, z_base: float,
                         count: int = 8) -> list[tuple[float, float]]:
    """(r, z) points of a spherical cap from its rim to its apex (for revolved heads)."""
    sphere_radius = (base_radius ** 2 + height ** 2) / (2.0 * height)
    center_z = z_base + height - sphere_radius
    start = math.asin(min(base_radius / sphere_radius, 1.0))
    points = []
    for angle in np.linspace(start, 0.0, count + 1):
        points.append((sphere_radius * math.sin(angle),
                       center_z + sphere_radius * math.cos(angle)))
    return points


def to_manifold(mesh: trimesh.Trimesh) -> Manifold:
    vertices = np.array(mesh.vertices, dtype=np.float64, order="C")
    faces = np.array(mesh.faces, dtype=np.uint64, order="C")
    solid = Manifold(Mesh64(vertices, faces))
    if solid.status() != Error.NoError:
        raise ValueError(f"not a closed oriented mesh: {solid.status()}")
    return solid


def weld(mesh: trimesh.Trimesh, tolerance: float = WELD_TOLERANCE) -> trimesh.Trimesh:
    """Remove the sub-micrometre edges and needle triangles that booleans leave where two
    input surfaces cross at (almost) a vertex.

    Left in, they are merged or dropped by the mesh checks downstream (``prepare_mesh``
    works at 1e-8 m), which would tear the closed surface open; manifold's own
    ``simplify`` keeps them because they sit on feature edges. Short edges are collapsed;
    a needle whose apex lies on its long edge (a T-junction) has that edge flipped. Both
    keep the surface closed and move it by less than ``tolerance``/``MAX_COLLAPSE``.
    """
    for _ in range(20):
        vertices = np.asarray(mesh.vertices, dtype=float)
        pairs = cKDTree(vertices).query_pairs(tolerance, output_type="ndarray").reshape(-1, 2)
        thin = np.flatnonzero(~trimesh.triangles.nondegenerate(mesh.triangles, height=tolerance))
        edges, lengths = _face_edges(mesh, thin)
        shortest = lengths.argmin(axis=1)
        short = lengths[np.arange(len(thin)), shortest] <= MAX_COLLAPSE
        pairs = np.vstack([pairs, edges[np.flatnonzero(short), shortest[short]]])
        if len(pairs):
            mesh = _collapse(mesh, pairs)
        elif len(thin):
            mesh = _flip_longest_edges(mesh, thin, lengths.argmax(axis=1))
        else:
            return mesh
    raise ValueError("welding did not converge")


def _face_edges(mesh: trimesh.Trimesh, face_index: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """The three directed edges (k, k+1) of the given faces and their lengths."""
    faces = np.asarray(mesh.faces)[face_index]
    edges = np.stack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], axis=1)
    vertices = np.asarray(mesh.vertices, dtype=float)
    lengths = np.linalg.norm(vertices[edges[..., 0]] - vertices[edges[..., 1]], axis=2)
    return edges, lengths


def _flip_longest_edges(mesh: trimesh.Trimesh, thin: np.ndarray, longest: np.ndarray
                        ) -> trimesh.Trimesh:
    """Flip the long edge of each needle (a, b, c) with neighbour (b, a, d) to (c, d):
    the faces become (a, d, c) and (d, b, c), with the same orientation."""
    faces = np.array(mesh.faces)
    touched: set[int] = set()
    for face, edge in zip(thin.tolist(), longest.tolist()):
        a, b, c = np.roll(faces[face], -edge)
        rows = np.flatnonzero((faces == a).any(axis=1) & (faces == b).any(axis=1))
        rows = [int(r) for r in rows if r != face]
        if len(rows) != 1 or face in touched or rows[0] in touched:
            continue
        other = rows[0]
        d = next(v for v in faces[other] if v not in (a, b))
        if ((faces == c).any(axis=1) & (faces == d).any(axis=1)).any():
            continue  # the flipped edge exists already; flipping would pinch the surface
        faces[face], faces[other] = (a, d, c), (d, b, c)
        touched.update((face, other))
    if not touched:
        raise ValueError("a needle triangle could not be removed")
    return trimesh.Trimesh(vertices=mesh.vertices, faces=faces, process=False)


def _collapse(mesh: trimesh.Trimesh, pairs: np.ndarray) -> trimesh.Trimesh:
    vertices = np.asarray(mesh.vertices, dtype=float)
    _, labels = connected_components(
        coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
                   shape=(len(vertices), len(vertices))), directed=False)
    faces = labels[np.asarray(mesh.faces)]
    keep = ((faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2])
            & (faces[:, 0] != faces[:, 2]))
    # Each cluster keeps the position of one of its (nearly coincident) members.
    representative = np.zeros((labels.max() + 1, 3))
    representative[labels] = vertices
    welded = trimesh.Trimesh(vertices=representative, faces=faces[keep], process=False)
    welded.remove_unreferenced_vertices()
    return welded


def finish(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The last step of every builder: weld, then insist on a closed, outward solid."""
    mesh = weld(mesh)
    if not (mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0):
        raise ValueError("builder produced an open or inverted mesh")
    return mesh


def finished(builder: Callable[[Mapping[str, float]], trimesh.Trimesh]
             ) -> Callable[[Mapping[str, float]], trimesh.Trimesh]:
    """Decorator for part builders: pass the result through :func:`finish`."""
    @functools.wraps(builder)
    def build(params: Mapping[str, float]) -> trimesh.Trimesh:
        return finish(builder(params))
    return build


# --- placement ------------------------------------------------------------------------------

def translated(mesh: trimesh.Trimesh, offset: Sequence[float]) -> trimesh.Trimesh:
    moved = mesh.copy()
    moved.apply_translation(np.asarray(offset, dtype=float))
    return moved


def rotated(mesh: trimesh.Trimesh, angle_deg: float, axis: Sequence[float],
            point: Sequence[float] = (0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    moved = mesh.copy()
    moved.apply_transform(trimesh.transformations.rotation_matrix(
        math.radians(angle_deg), np.asarray(axis, dtype=float), np.asarray(point, dtype=float)))
    return moved


def z_to_x(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Turn a solid built along z so that its axis runs along +x."""
    return rotated(mesh, 90.0, (0.0, 1.0, 0.0))


def z_to_y(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Turn a solid built along z so that its axis runs along +y."""
    return rotated(mesh, -90.0, (1.0, 0.0, 0.0))


def xy_to_xz(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Stand a plate extruded from an xy profile up: profile y becomes z, thickness is y."""
    return rotated(mesh, 90.0, (1.0, 0.0, 0.0))


def extrude_yz_along_x(profile: CrossSection, x0: float, x1: float) -> trimesh.Trimesh:
    """Extrude a profile drawn in the yz plane (its x is world y, its y is world z) along x."""
    mesh = extrude(profile, x0, x1)
    # A cyclic axis permutation (local x, y, z -> world y, z, x) is a proper rotation.
    permutation = np.eye(4)
    permutation[:3, :3] = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
    mesh.apply_transform(permutation)
    return mesh


# --- booleans -------------------------------------------------------------------------------
# The manifold engine, called directly in double precision: trimesh.boolean's wrapper
# rounds every operand and result to float32, and the near-duplicate vertices that rounding
# leaves are merged by prepare_mesh (1e-8 m), which tears the closed surface open.

def union(*meshes: trimesh.Trimesh) -> trimesh.Trimesh:
    if len(meshes) == 1:
        return meshes[0]
    return to_trimesh(Manifold.batch_boolean([to_manifold(m) for m in meshes], OpType.Add))


def difference(base: trimesh.Trimesh, *cutters: trimesh.Trimesh) -> trimesh.Trimesh:
    if not cutters:
        return base
    cutter = Manifold.batch_boolean([to_manifold(m) for m in cutters], OpType.Add)
    return to_trimesh(to_manifold(base) - cutter)


def intersection(*meshes: trimesh.Trimesh) -> trimesh.Trimesh:
    return to_trimesh(Manifold.batch_boolean([to_manifold(m) for m in meshes],
                                             OpType.Intersect))


def through_hole(radius: float, z0: float, z1: float, center: Sequence[float] = (0.0, 0.0),
                 sections: int = SECTIONS) -> trimesh.Trimesh:
    """A z-axis cutter that overshoots ``[z0, z1]`` so the hole opens cleanly at both ends."""
    return cylinder(radius, z0 - OVERSHOOT, z1 + OVERSHOOT, center, sections)
