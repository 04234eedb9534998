"""Read the rigid geometry of a URDF as one triangle mesh in the base link frame.

Only the base link and the links rigidly attached to it (``fixed`` joints) form the object;
links behind movable joints are ignored with a warning, since their pose is not defined.
Each link contributes its ``<collision>`` geometry, or its ``<visual>`` geometry when it has
no collision element.
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from stableplace.errors import MeshError
from stableplace.objects.mesh_file import read_mesh_file

log = logging.getLogger(__name__)

#: Subdivisions of the icosphere standing in for a URDF sphere (642 vertices).
SPHERE_SUBDIVISIONS = 3
#: Facets around a URDF cylinder.
CYLINDER_SECTIONS = 48


@dataclass(frozen=True)
class _Joint:
    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray  # 4×4, child link frame in the parent link frame


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """3×3 rotation for URDF ``rpy``: fixed-axis X, then Y, then Z, i.e. Rz·Ry·Rx."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    rot_x = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    rot_y = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rot_z = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rot_z @ rot_y @ rot_x


def _floats(text: str | None, count: int, default: float, label: str, what: str
            ) -> np.ndarray:
    """Parse ``count`` whitespace-separated numbers; absent text gives ``default``s."""
    if text is None or not text.strip():
        return np.full(count, default, dtype=float)
    try:
        values = np.array([float(v) for v in text.split()], dtype=float)
    except ValueError:
        raise MeshError(f"{label}: {what} {text!r} is not a list of numbers") from None
    if values.shape != (count,) or not np.all(np.isfinite(values)):
        raise MeshError(f"{label}: {what} {text!r} must be {count} finite numbers")
    return values


def _positive_floats(shape: ET.Element, attribute: str, count: int, label: str
                     ) -> np.ndarray:
    """A required primitive dimension such as ``<box size>``: ``count`` numbers > 0."""
    what = f"<{shape.tag} {attribute}>"
    text = shape.get(attribute)
    if text is None:
        raise MeshError(f"{label}: {what} is missing")
    values = _floats(text, count, np.nan, label, what)
    if np.any(values <= 0):
        raise MeshError(f"{label}: {what} {text!r} must be positive")
    return values


def _origin_matrix(element: ET.Element, label: str) -> np.ndarray:
    """4×4 transform of an element's ``<origin xyz rpy>`` child (identity when absent)."""
    origin = element.find("origin")
    matrix = np.eye(4)
    if origin is None:
        return matrix
    matrix[:3, :3] = rpy_matrix(*_floats(origin.get("rpy"), 3, 0.0, label, "origin rpy"))
    matrix[:3, 3] = _floats(origin.get("xyz"), 3, 0.0, label, "origin xyz")
    return matrix


def _mesh_scale(text: str | None, label: str) -> np.ndarray:
    """``<mesh scale>``: absent, one number (uniform) or three numbers."""
    if text is None or not text.strip():
        return np.ones(3)
    count = len(text.split())
    if count == 1:
        return np.repeat(_floats(text, 1, 1.0, label, "mesh scale"), 3)
    return _floats(text, 3, 1.0, label, "mesh scale")


def _package_candidates(urdf_dir: Path, package: str, rest: str) -> list[Path]:
    """Where ``package://package/rest`` may live: the URDF folder and its parents, each
    either holding the package folder or being (inside) it."""
    candidates = []
    for folder in (urdf_dir, *urdf_dir.parents):
        candidates.append(folder / package / rest)
        candidates.append(folder / rest)
    return candidates


def resolve_mesh_filename(filename: str, urdf_path: Path) -> Path:
    """Find the file a ``<mesh filename>`` refers to, or raise a :class:`MeshError`."""
    urdf_dir = urdf_path.resolve().parent
    if filename.startswith("package://"):
        package, _, rest = filename[len("package://"):].partition("/")
        candidates = _package_candidates(urdf_dir, package, rest)
    elif filename.startswith("file://"):
        candidates = [Path(filename[len("file://"):])]
    else:
        candidate = Path(filename).expanduser()
        candidates = [candidate if candidate.is_absolute() else urdf_dir / candidate]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise MeshError(f"{urdf_path}: mesh file {filename!r} not found")


def _geometry_mesh(geometry: ET.Element, urdf_path: Path) -> trimesh.Trimesh | None:
    """The mesh of one ``<geometry>`` element in its own frame; None for unknown shapes."""
    label = str(urdf_path)
    shape = next(iter(geometry), None)
    if shape is None:
        raise MeshError(f"{label}: a <geometry> element is empty")
    if shape.tag == "mesh":
        filename = shape.get("filename")
        if not filename:
            raise MeshError(f"{label}: a <mesh> element has no filename")
        mesh_path = resolve_mesh_filename(filename, urdf_path)
        mesh = read_mesh_file(mesh_path, f"{label}: {mesh_path}")
        scale = _mesh_scale(shape.get("scale"), label)
        if not np.allclose(scale, 1.0):
            mesh.apply_transform(np.diag([*scale, 1.0]))
        return mesh
    if shape.tag == "box":
        size = _positive_floats(shape, "size", 3, label)
        return trimesh.creation.box(extents=size)
    if shape.tag == "cylinder":
        radius = _positive_floats(shape, "radius", 1, label)[0]
        length = _positive_floats(shape, "length", 1, label)[0]
        return trimesh.creation.cylinder(radius=radius, height=length,
                                         sections=CYLINDER_SECTIONS)
    if shape.tag == "sphere":
        radius = _positive_floats(shape, "radius", 1, label)[0]
        return trimesh.creation.icosphere(subdivisions=SPHERE_SUBDIVISIONS, radius=radius)
    log.warning("%s: ignoring unsupported geometry <%s>", label, shape.tag)
    return None


def _link_pieces(link: ET.Element, link_to_base: np.ndarray, urdf_path: Path
                 ) -> list[trimesh.Trimesh]:
    """A link's geometry pieces in the base frame (collision, else visual)."""
    elements = link.findall("collision") or link.findall("visual")
    pieces = []
    for element in elements:
        geometry = element.find("geometry")
        if geometry is None:
            continue
        mesh = _geometry_mesh(geometry, urdf_path)
        if mesh is None:
            continue
        mesh.apply_transform(link_to_base @ _origin_matrix(element, str(urdf_path)))
        pieces.append(mesh)
    return pieces


def _parse(urdf_path: Path) -> ET.Element:
    """Parse the XML and check it is a ``<robot>``."""
    label = str(urdf_path)
    if not urdf_path.is_file():
        raise MeshError(f"{label}: no such file")
    try:
        root = ET.parse(urdf_path).getroot()
    except ET.ParseError as exc:
        raise MeshError(f"{label}: malformed URDF XML ({' '.join(str(exc).split())})") from None
    except OSError as exc:
        raise MeshError(f"{label}: cannot read the file ({exc.strerror or exc})") from None
    if root.tag != "robot":
        raise MeshError(f"{label}: not a URDF (root element is <{root.tag}>, not <robot>)")
    return root


def _joints(root: ET.Element, label: str) -> list[_Joint]:
    """All joints with their parent, child and origin."""
    joints = []
    for element in root.findall("joint"):
        parent, child = element.find("parent"), element.find("child")
        if parent is None or child is None or not parent.get("link") or not child.get("link"):
            raise MeshError(f"{label}: joint {element.get('name')!r} lacks a parent or child link")
        joints.append(_Joint(name=element.get("name", ""), kind=element.get("type", ""),
                             parent=parent.get("link"), child=child.get("link"),
                             origin=_origin_matrix(element, label)))
    return joints


def _base_link(links: dict[str, ET.Element], joints: list[_Joint], label: str) -> str:
    """The link that is no joint's child; the first in file order when there are several."""
    children = {joint.child for joint in joints}
    roots = [name for name in links if name not in children]
    if not roots:
        raise MeshError(f"{label}: the URDF has no base link (every link is a joint child)")
    if len(roots) > 1:
        log.warning("%s: several base links %s; using %r", label, roots, roots[0])
    return roots[0]


def _rigid_link_frames(base: str, joints: list[_Joint], label: str) -> dict[str, np.ndarray]:
    """Base-frame transform of every link reachable from ``base`` through fixed joints."""
    frames = {base: np.eye(4)}
    pending = [base]
    while pending:
        parent = pending.pop()
        for joint in joints:
            if joint.parent != parent or joint.child in frames:
                continue
            if joint.kind != "fixed":
                log.warning("%s: ignoring link %r behind %s joint %r", label, joint.child,
                            joint.kind or "untyped", joint.name)
                continue
            frames[joint.child] = frames[parent] @ joint.origin
            pending.append(joint.child)
    return frames


def _combine(pieces: list[trimesh.Trimesh], label: str) -> trimesh.Trimesh:
    """One mesh from all pieces; a boolean union keeps overlapping parts watertight and
    their volume counted once, concatenation is the fallback."""
    if len(pieces) == 1:
        return pieces[0]
    if all(piece.is_watertight for piece in pieces):
        try:
            union = trimesh.boolean.union(pieces, engine="manifold")
        except Exception as exc:  # noqa: BLE001 - any engine failure falls back
            log.warning("%s: union of %d pieces failed (%s); concatenating", label,
                        len(pieces), exc)
        else:
            if isinstance(union, trimesh.Trimesh) and len(union.faces) > 0:
                return union
            log.warning("%s: union of %d pieces is empty; concatenating", label, len(pieces))
    return trimesh.util.concatenate(pieces)


def load_urdf_mesh(path: Path) -> trimesh.Trimesh:
    """The base link and its fixed-joint children of a URDF, as one mesh in the base frame.

    Mesh scales and ``<origin>`` transforms are applied; the user's ``scale`` is not (the
    caller applies it).
    """
    urdf_path = Path(path)
    label = str(path)
    root = _parse(urdf_path)
    links = {link.get("name", ""): link for link in root.findall("link")}
    if not links:
        raise MeshError(f"{label}: the URDF has no <link>")
    joints = _joints(root, label)
    frames = _rigid_link_frames(_base_link(links, joints, label), joints, label)
    pieces = []
    for link_name, link_to_base in frames.items():
        if link_name in links:
            pieces.extend(_link_pieces(links[link_name], link_to_base, urdf_path))
    if not pieces:
        raise MeshError(f"{label}: the URDF's rigid links have no collision or visual geometry")
    return _combine(pieces, label)


def load_urdf_mass(path: Path) -> float | None:
    """Total ``<inertial><mass>`` (kg) of the links :func:`load_urdf_mesh` combines; None
    when none of them has one.

    Only the mass: the inertial origin and inertia are not read, because many URDFs carry
    placeholders there (pybullet_data's random objects: inertia 1 kg·m² on a 0.1 kg part)
    and the centre of mass a part rests on matters more than any other number; it comes
    from the geometry at uniform density, like a mesh file's.
    """
    urdf_path = Path(path)
    label = str(path)
    root = _parse(urdf_path)
    links = {link.get("name", ""): link for link in root.findall("link")}
    joints = _joints(root, label)
    frames = _rigid_link_frames(_base_link(links, joints, label), joints, label)
    masses = []
    for link_name in frames:
        element = links[link_name].find("inertial/mass") if link_name in links else None
        if element is not None:
            masses.append(_positive_floats(element, "value", 1, label)[0])
    return float(sum(masses)) if masses else None


__all__ = ["load_urdf_mass", "load_urdf_mesh", "resolve_mesh_filename", "rpy_matrix"]
