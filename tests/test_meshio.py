"""Mesh import: file formats, URDF geometry, folder imports and one-line errors."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from stableplace.errors import MeshError
from stableplace.objects.meshio import load_object, load_objects, save_mesh
from stableplace.objects.rigid import DEFAULT_DENSITY
from stableplace.objects.urdf import load_urdf_mesh, rpy_matrix

# Off-centre so that a centre of mass at the origin cannot pass by accident.
BOX_EXTENTS = (0.04, 0.03, 0.02)
BOX_CENTRE = (0.01, 0.02, 0.03)


def make_box(extents=BOX_EXTENTS, centre=BOX_CENTRE) -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=extents)
    box.apply_translation(centre)
    return box


def box_between(lower, upper) -> trimesh.Trimesh:
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    return make_box(extents=upper - lower, centre=(lower + upper) / 2)


def assert_one_line_error(excinfo: pytest.ExceptionInfo, path: Path) -> None:
    message = str(excinfo.value)
    assert "\n" not in message
    assert str(path) in message


def write_urdf(path: Path, body: str) -> Path:
    path.write_text(f'<?xml version="1.0"?>\n<robot name="test">\n{body}\n</robot>\n')
    return path


# --- file formats -------------------------------------------------------------------------

@pytest.mark.parametrize("suffix", [".obj", ".stl", ".ply"])
def test_round_trip_keeps_volume_and_com(tmp_path, suffix):
    box = make_box()
    path = tmp_path / f"box{suffix}"
    save_mesh(box, path)
    obj = load_object(path)
    assert obj.name == "box"
    assert obj.category == "custom"
    assert obj.source == str(path.resolve())
    assert obj.params == {"scale": 1.0}
    assert obj.mesh.is_watertight and not obj.mass_from_hull
    np.testing.assert_allclose(obj.volume, box.volume, rtol=1e-6)
    np.testing.assert_allclose(obj.com, BOX_CENTRE, rtol=1e-6)
    # No temporary files are left next to the target.
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


@pytest.mark.parametrize("suffix", [".off", ".glb"])
def test_other_readable_formats(tmp_path, suffix):
    box = make_box()
    path = tmp_path / f"box{suffix}"
    box.export(path)
    obj = load_object(path)
    np.testing.assert_allclose(obj.volume, box.volume, rtol=1e-6)


def test_save_mesh_accepts_rigid_object_and_rejects_unknown_suffix(tmp_path):
    obj = load_object(_saved(make_box(), tmp_path / "box.obj"))
    save_mesh(obj, tmp_path / "copy.stl")
    np.testing.assert_allclose(load_object(tmp_path / "copy.stl").volume, obj.volume, rtol=1e-6)
    with pytest.raises(MeshError) as excinfo:
        save_mesh(obj, tmp_path / "copy.xyz")
    assert_one_line_error(excinfo, tmp_path / "copy.xyz")


def _saved(mesh: trimesh.Trimesh, path: Path) -> Path:
    save_mesh(mesh, path)
    return path


def test_non_convex_l_shape_mass_properties(tmp_path):
    long_arm = box_between((0, 0, 0), (0.06, 0.02, 0.02))
    short_arm = box_between((0, 0, 0), (0.02, 0.06, 0.02))
    l_shape = trimesh.boolean.union([long_arm, short_arm], engine="manifold")
    obj = load_object(_saved(l_shape, tmp_path / "l_shape.obj"))
    # Disjoint split: [0,.06]x[0,.02]x[0,.02] plus [0,.02]x[.02,.06]x[0,.02].
    volumes = np.array([0.06 * 0.02 * 0.02, 0.02 * 0.04 * 0.02])
    centres = np.array([[0.03, 0.01, 0.01], [0.01, 0.04, 0.01]])
    expected_com = volumes @ centres / volumes.sum()
    assert not obj.mass_from_hull
    np.testing.assert_allclose(obj.volume, volumes.sum(), rtol=1e-6)
    np.testing.assert_allclose(obj.com, expected_com, rtol=1e-6)
    assert np.linalg.norm(obj.hull.center_mass - obj.com) > 1e-3
    np.testing.assert_allclose(obj.inertia, obj.inertia.T, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(obj.inertia) > 0)


# --- URDF ---------------------------------------------------------------------------------

def test_rpy_is_fixed_axis_roll_pitch_yaw():
    roll, pitch, yaw = 0.3, -0.7, 1.1
    rot_x = trimesh.transformations.rotation_matrix(roll, [1, 0, 0])[:3, :3]
    rot_y = trimesh.transformations.rotation_matrix(pitch, [0, 1, 0])[:3, :3]
    rot_z = trimesh.transformations.rotation_matrix(yaw, [0, 0, 1])[:3, :3]
    np.testing.assert_allclose(rpy_matrix(roll, pitch, yaw), rot_z @ rot_y @ rot_x, atol=1e-12)


def test_urdf_millimetre_mesh_with_scale_and_origin(tmp_path):
    # 20 x 10 x 40 mm box centred at x = 10 mm, i.e. spanning x in [0, 20] mm.
    save_mesh(make_box(extents=(20, 10, 40), centre=(10, 0, 0)), tmp_path / "part_mm.obj")
    urdf = write_urdf(tmp_path / "part.urdf", f"""
      <link name="base">
        <collision>
          <origin xyz="0.1 0.2 0.3" rpy="0 0 {math.pi / 2!r}"/>
          <geometry><mesh filename="part_mm.obj" scale="0.001 0.001 0.001"/></geometry>
        </collision>
      </link>""")
    obj = load_object(urdf)
    # In metres x in [0, .02], y in [-.005, .005], z in [-.02, .02]; a yaw of 90° maps
    # (x, y) to (-y, x), then the origin translation applies.
    expected = np.array([[0.095, 0.2, 0.28], [0.105, 0.22, 0.32]])
    np.testing.assert_allclose(obj.mesh.bounds, expected, atol=1e-9)
    np.testing.assert_allclose(obj.volume, 0.02 * 0.01 * 0.04, rtol=1e-6)
    assert obj.name == "part"


def test_urdf_package_uri_and_uniform_scale(tmp_path):
    package = tmp_path / "my_pkg"
    (package / "meshes").mkdir(parents=True)
    (package / "urdf").mkdir()
    save_mesh(make_box(extents=(2, 2, 2), centre=(0, 0, 0)), package / "meshes" / "cube.stl")
    urdf = write_urdf(package / "urdf" / "cube.urdf", """
      <link name="base">
        <visual><geometry>
          <mesh filename="package://my_pkg/meshes/cube.stl" scale="0.01"/>
        </geometry></visual>
      </link>""")
    mesh = load_urdf_mesh(urdf)
    np.testing.assert_allclose(mesh.bounds, [[-0.01] * 3, [0.01] * 3], atol=1e-9)


def test_urdf_fixed_joint_child_is_included_and_unioned(tmp_path, caplog):
    radius, length = 0.01, 0.04
    urdf = write_urdf(tmp_path / "assembly.urdf", f"""
      <link name="base">
        <collision><geometry><box size="0.04 0.04 0.04"/></geometry></collision>
      </link>
      <link name="peg">
        <collision><geometry><cylinder radius="{radius}" length="{length}"/></geometry></collision>
      </link>
      <link name="lid">
        <collision><geometry><box size="0.5 0.5 0.5"/></geometry></collision>
      </link>
      <joint name="peg_joint" type="fixed">
        <parent link="base"/><child link="peg"/><origin xyz="0 0 0.03"/>
      </joint>
      <joint name="lid_joint" type="revolute">
        <parent link="base"/><child link="lid"/><origin xyz="1 0 0"/>
      </joint>""")
    with caplog.at_level(logging.WARNING):
        obj = load_object(urdf)
    assert "lid" in caplog.text  # the movable link is reported, not silently dropped
    # Peg spans z in [0.01, 0.05]: 0.01 of it sits inside the box, counted once.
    np.testing.assert_allclose(obj.mesh.bounds, [[-0.02, -0.02, -0.02], [0.02, 0.02, 0.05]],
                               atol=1e-9)
    assert obj.mesh.is_watertight and not obj.mass_from_hull
    sections = 48
    peg_area = 0.5 * sections * radius ** 2 * math.sin(2 * math.pi / sections)
    expected_volume = 0.04 ** 3 + peg_area * (length - 0.01)
    np.testing.assert_allclose(obj.volume, expected_volume, rtol=1e-6)


def test_urdf_mass_sets_the_density_and_leaves_the_geometry(tmp_path):
    """The masses of the base and its fixed children sum to the object's mass; a URDF
    without any keeps steel's density; the centre of mass is the geometry's either way."""
    link = """<link name="{name}">
        <inertial><mass value="{mass}"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0"
          iyz="0"/><origin xyz="0.5 0 0"/></inertial>
        <collision><geometry><box size="0.04 0.02 0.02"/></geometry></collision>
      </link>"""
    urdf = write_urdf(tmp_path / "two.urdf", link.format(name="base", mass=0.3)
                      + link.format(name="tip", mass=0.2) + """
      <joint name="j" type="fixed"><parent link="base"/><child link="tip"/>
        <origin xyz="0.04 0 0"/></joint>""")
    obj = load_object(urdf)
    np.testing.assert_allclose(obj.mass, 0.5, rtol=1e-9)
    np.testing.assert_allclose(obj.com, [0.02, 0.0, 0.0], atol=1e-9)   # not the 0.5 m origin
    plain = write_urdf(tmp_path / "plain.urdf", """<link name="base">
        <collision><geometry><box size="0.04 0.02 0.02"/></geometry></collision></link>""")
    assert load_object(plain).density == DEFAULT_DENSITY
    bad = write_urdf(tmp_path / "bad.urdf", link.format(name="base", mass=-1))
    with pytest.raises(MeshError) as excinfo:
        load_object(bad)
    assert_one_line_error(excinfo, bad)
    assert "must be positive" in str(excinfo.value)


def test_urdf_errors_are_one_line(tmp_path):
    malformed = tmp_path / "malformed.urdf"
    malformed.write_text("<robot><link name='a'>")
    empty = write_urdf(tmp_path / "empty.urdf", '<link name="base"/>')
    missing_mesh = write_urdf(tmp_path / "missing_mesh.urdf", """
      <link name="base"><collision><geometry><mesh filename="nope.obj"/></geometry>
      </collision></link>""")
    for path in (malformed, empty, missing_mesh):
        with pytest.raises(MeshError) as excinfo:
            load_object(path)
        assert_one_line_error(excinfo, path)


# --- folders ------------------------------------------------------------------------------

def test_folder_import_uses_subfolders_as_categories(tmp_path):
    root = tmp_path / "root"
    for relative in ("nuts/c.ply", "bolts/b.stl", "bolts/a.obj"):
        (root / relative).parent.mkdir(parents=True, exist_ok=True)
        save_mesh(make_box(), root / relative)
    (root / "bolts" / "README.txt").write_text("not a mesh")
    objects = load_objects([root])
    assert [o.category for o in objects] == ["bolts", "bolts", "nuts"]
    assert [o.name for o in objects] == ["bolts/a", "bolts/b", "nuts/c"]


def test_folder_import_top_level_files_and_name_clashes(tmp_path):
    root = tmp_path / "parts"
    (root / "bolts").mkdir(parents=True)
    for relative in ("top.obj", "bolts/a.obj", "bolts/a.stl"):
        save_mesh(make_box(), root / relative)
    objects = load_objects([root, root / "top.obj"], scale=1.0)
    assert [(o.category, o.name) for o in objects] == [
        ("bolts", "bolts/a.obj"), ("bolts", "bolts/a.stl"), ("parts", "parts/top")]


def test_folder_without_meshes_is_an_error(tmp_path):
    (tmp_path / "notes.txt").write_text("nothing here")
    with pytest.raises(MeshError) as excinfo:
        load_objects([tmp_path])
    assert_one_line_error(excinfo, tmp_path)


# --- errors -------------------------------------------------------------------------------

def test_missing_file(tmp_path):
    path = tmp_path / "missing.obj"
    with pytest.raises(MeshError) as excinfo:
        load_object(path)
    assert_one_line_error(excinfo, path)


def test_unsupported_suffix_lists_supported(tmp_path):
    path = tmp_path / "cloud.xyz"
    path.write_text("0 0 0\n")
    with pytest.raises(MeshError) as excinfo:
        load_object(path)
    assert_one_line_error(excinfo, path)
    assert ".stl" in str(excinfo.value)


@pytest.mark.parametrize("filename, content", [
    ("bad.stl", "this is not an STL file\nat all\n"),
    ("bad.ply", "garbage"),
    ("empty.obj", ""),
    ("comments.obj", "# only a comment\n"),
])
def test_unreadable_or_empty_files(tmp_path, filename, content):
    path = tmp_path / filename
    path.write_text(content)
    with pytest.raises(MeshError) as excinfo:
        load_object(path)
    assert_one_line_error(excinfo, path)


def test_millimetre_mesh_needs_scale(tmp_path):
    path = _saved(make_box(extents=(20, 20, 20), centre=(0, 0, 0)), tmp_path / "cube_mm.stl")
    with pytest.raises(MeshError) as excinfo:
        load_object(path)
    assert_one_line_error(excinfo, path)
    assert "0.001" in str(excinfo.value)
    obj = load_object(path, scale=0.001)
    np.testing.assert_allclose(obj.extent, 0.02, rtol=1e-6)
    assert obj.params == {"scale": 0.001}


@pytest.mark.parametrize("scale", [0, -1.0, float("nan"), float("inf")])
def test_bad_scale(tmp_path, scale):
    path = _saved(make_box(), tmp_path / "box.obj")
    with pytest.raises(MeshError) as excinfo:
        load_object(path, scale=scale)
    assert_one_line_error(excinfo, path)


# --- repair -------------------------------------------------------------------------------

def test_box_with_missing_face_is_repaired_or_uses_hull(tmp_path):
    box = make_box()
    # Drop both triangles of the +z face.
    top = np.where(box.face_normals[:, 2] > 0.5)[0]
    open_box = trimesh.Trimesh(box.vertices, np.delete(box.faces, top, axis=0), process=False)
    assert not open_box.is_watertight
    obj = load_object(_saved(open_box, tmp_path / "open_box.obj"))
    assert obj.mesh.is_watertight or obj.mass_from_hull
    assert np.all(np.isfinite(obj.com))
    np.testing.assert_allclose(obj.volume, box.volume, rtol=1e-6)


def test_open_tube_falls_back_to_hull(tmp_path):
    cylinder = trimesh.creation.cylinder(radius=0.02, height=0.05, sections=32)
    sides = np.abs(cylinder.face_normals[:, 2]) < 0.5
    tube = trimesh.Trimesh(cylinder.vertices, cylinder.faces[sides], process=False)
    obj = load_object(_saved(tube, tmp_path / "tube.stl"))
    assert obj.mass_from_hull
    assert np.all(np.isfinite(obj.com))
    np.testing.assert_allclose(obj.com, [0, 0, 0], atol=1e-9)
    with pytest.raises(MeshError) as excinfo:
        load_object(tmp_path / "tube.stl", allow_hull_fallback=False)
    assert_one_line_error(excinfo, tmp_path / "tube.stl")
