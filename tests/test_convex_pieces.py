"""Convex pieces of a cloud (the planner's model of the part): invariants on shapes whose
decomposition is known."""

import numpy as np
import pybullet
import pytest
from scipy.spatial import ConvexHull

from stableplace.geometry.convex_pieces import convex_pieces, hull_misfit, mesh_pieces
from stableplace.objects.catalog import make_part
from stableplace.sim.robot import Scene


def box_surface(size, centre, count, rng) -> np.ndarray:
    size = np.asarray(size, dtype=float)
    points = rng.uniform(-0.5, 0.5, (count, 3)) * size
    axis = rng.integers(0, 3, count)
    points[np.arange(count), axis] = np.sign(rng.standard_normal(count)) * size[axis] / 2
    return points + centre


def l_shape(rng) -> np.ndarray:
    """Two 90 × 30 × 30 mm bars meeting at a right angle (the inside corner at
    x = y = 15 mm), their surface points but where one bar lies inside the other."""
    along_x = box_surface([0.09, 0.03, 0.03], [0.03, 0.0, 0.0], 4000, rng)
    along_y = box_surface([0.03, 0.09, 0.03], [0.0, 0.03, 0.0], 4000, rng)
    inside_y = np.all(np.abs(along_x - [0.0, 0.03, 0.0]) < np.array([0.015, 0.045, 0.015]) - 1e-9,
                      axis=1)
    inside_x = np.all(np.abs(along_y - [0.03, 0.0, 0.0]) < np.array([0.045, 0.015, 0.015]) - 1e-9,
                      axis=1)
    return np.vstack([along_x[~inside_y], along_y[~inside_x]])


def inside_hull(points, queries) -> np.ndarray:
    equations = ConvexHull(points).equations
    return np.all(queries @ equations[:, :3].T + equations[:, 3] <= 1e-9, axis=1)


def inside_any(pieces, queries) -> np.ndarray:
    return np.logical_or.reduce([inside_hull(p, queries) for p in pieces])


def test_a_convex_part_stays_one_piece():
    points = box_surface([0.03, 0.05, 0.04], 0.0, 3000, np.random.default_rng(0))
    pieces = convex_pieces(points)
    assert len(pieces) == 1 and len(pieces[0]) == len(points)


def test_an_l_frees_its_inside_corner_and_covers_both_bars():
    points = l_shape(np.random.default_rng(1))
    pieces = convex_pieces(points)
    assert 2 <= len(pieces) <= 4
    # Every cloud point is in some piece, and every piece's hull fits the cloud.
    assert len(np.unique(np.vstack(pieces), axis=0)) == len(np.unique(points, axis=0))
    # The one hull fills the corner between the bars; the pieces leave it free.
    corner = np.array([[0.035, 0.035, 0.0], [0.05, 0.025, 0.0], [0.025, 0.05, 0.01]])
    assert inside_hull(points, corner).all()
    assert not inside_any(pieces, corner).any()
    # The bars' insides stay covered, the joint too.
    solid = np.array([[0.06, 0.0, 0.0], [0.0, 0.06, 0.0], [0.0, 0.0, 0.0], [0.01, -0.01, 0.01]])
    assert inside_any(pieces, solid).all()


def test_cut_faces_inside_the_part_do_not_count_as_misfit():
    """Half a box (a piece cut from it) has no cloud points on its cut face; measured
    without the cut, its hull seems to stand 15 mm off the cloud."""
    from scipy.spatial import cKDTree
    points = box_surface([0.06, 0.03, 0.03], 0.0, 6000, np.random.default_rng(2))
    half = points[points[:, 0] <= 0.002]
    tree = cKDTree(points[points[:, 0] <= 0.0])
    assert hull_misfit(half, tree) > 0.01
    assert hull_misfit(half, tree, cuts=[(np.array([1.0, 0.0, 0.0]), 0.0)]) < 0.004


@pytest.fixture(scope="module")
def scene():
    with Scene() as s:
        yield s


def test_the_planning_obstacle_collides_where_its_pieces_are(scene):
    """The pieces are links of one body: a probe meets it inside either bar, not in the
    corner the one hull would fill."""
    pieces = convex_pieces(l_shape(np.random.default_rng(3)))
    scene.set_obstacle(pieces)
    scene.set_obstacle_pose(np.eye(3), np.zeros(3))
    client = scene.client
    probe = client.createMultiBody(0.0, client.createCollisionShape(
        pybullet.GEOM_SPHERE, radius=0.004), basePosition=[0, 0, 1])
    try:
        def hits(xyz):
            client.resetBasePositionAndOrientation(probe, list(xyz), [0, 0, 0, 1])
            return bool(client.getClosestPoints(probe, scene.obstacle, 0.0))
        assert hits([0.07, 0.0, 0.0]) and hits([0.0, 0.07, 0.0])
        assert not hits([0.04, 0.04, 0.0])
        scene.set_obstacle(l_shape(np.random.default_rng(3)))      # the one hull
        scene.set_obstacle_pose(np.eye(3), np.zeros(3))
        assert hits([0.04, 0.04, 0.0])
    finally:
        client.removeBody(probe)


def _l_solid():
    """A watertight L of two 90 × 30 × 30 mm bars (manifold union)."""
    import manifold3d
    import trimesh
    bars = [trimesh.creation.box([0.09, 0.03, 0.03]), trimesh.creation.box([0.03, 0.09, 0.03])]
    bars[0].apply_translation([0.03, 0.0, 0.0])
    bars[1].apply_translation([0.0, 0.03, 0.0])
    solids = [manifold3d.Manifold(mesh=manifold3d.Mesh(
        vert_properties=np.asarray(b.vertices, np.float32),
        tri_verts=np.asarray(b.faces, np.uint32))) for b in bars]
    union = (solids[0] + solids[1]).to_mesh()
    return trimesh.Trimesh(np.asarray(union.vert_properties)[:, :3],
                           np.asarray(union.tri_verts), process=True)


def test_mesh_pieces_of_an_l_are_two_bars():
    mesh = _l_solid()
    pieces = mesh_pieces(mesh)
    assert len(pieces) == 2
    # Cut near the bars' joint (the candidate planes are fractions of the extent): the
    # pieces' hulls fit the L within 2 %; its one hull is a third larger.
    volumes = [ConvexHull(p).volume for p in pieces]
    assert mesh.volume <= sum(volumes) < 1.02 * mesh.volume
    assert mesh.convex_hull.volume > 1.3 * mesh.volume
    assert not inside_any(pieces, np.array([[0.035, 0.035, 0.0]])).any()


def test_a_part_simulated_as_pieces_leaves_its_inside_corner_free():
    """The same L in the simulator: a probe in its inside corner touches the hull model,
    not the pieces; dropped flat, both come to rest at the same height."""
    from stableplace.objects.rigid import RigidObject
    from stableplace.sim.rest import RestConfig, settle
    from stableplace.sim.world import World
    obj = RigidObject(name="l", category="custom", mesh=_l_solid())
    rest = {}
    with World() as world:
        client = world.client
        probe = client.createMultiBody(0.0, client.createCollisionShape(
            pybullet.GEOM_SPHERE, radius=0.004), basePosition=[0.035, 0.035, 0.5])
        for collision, touches in (("hull", True), ("pieces", False)):
            body = world.add_object(obj, collision=collision)
            world.set_pose(body, np.eye(3), np.array([0.0, 0.0, 0.5]))
            assert bool(client.getClosestPoints(probe, body.uid, 0.0)) is touches
            world.set_pose(body, np.eye(3), np.array([0.0, 0.0, 0.03]))
            settle(world, body, RestConfig(max_time=2.0))
            rest[collision] = world.pose(body)[1][2]
            world.remove(body)
        client.removeBody(probe)
        with pytest.raises(ValueError, match="unknown collision shape"):
            world.add_object(obj, collision="mesh")
    assert abs(rest["hull"] - 0.015) < 0.001 and abs(rest["pieces"] - 0.015) < 0.001


def _thinnest_width(vertices: np.ndarray) -> float:
    """The hull's least width: its extent along the face normal that makes it smallest."""
    normals = ConvexHull(vertices).equations[:, :3]
    return float(np.ptp(vertices @ normals.T, axis=0).min())


def test_no_piece_of_a_square_nut_is_a_slab_a_finger_goes_through():
    """The catalog's square nut (22 × 22 × 16 mm, its bore 11 mm): cuts at fractions of
    a piece's extent had made four slabs 1 mm thick of it; none is under 3 mm now, and
    the pieces' hulls still fit the nut within a quarter of its volume."""
    mesh = make_part("square_nut", 0, "test").mesh
    assert min(_thinnest_width(v) for v in mesh_pieces(mesh, min_thickness=0.0)) < 0.002
    pieces = mesh_pieces(mesh)
    assert min(_thinnest_width(v) for v in pieces) >= 0.003
    volumes = [ConvexHull(p).volume for p in pieces]
    assert mesh.volume <= sum(volumes) < 1.25 * mesh.volume
