"""Tilted releases: leaned poses from the cloud, the fall they promise, where plans use them."""

import numpy as np
import pytest
import trimesh

from stableplace.geometry.rotations import angle_between, gravity_direction
from stableplace.objects.rigid import RigidObject
from stableplace.regrasp.graph import INITIAL, ManipulationGraph, Node, PlanningError
from stableplace.regrasp.support import com_estimate, lean_rotation
from stableplace.regrasp.tilts import TiltConfig, edge_tip_angles, tilted_poses
from stableplace.sim.rest import RestConfig, settle
from stableplace.sim.world import World

from clouds import box_cloud

PLATE = np.array([0.06, 0.04, 0.01])        # lying flat: 60 × 40 mm face, 10 mm thick


def test_the_tipping_angle_of_a_box_edge_is_atan_of_half_width_over_half_height():
    points = box_cloud(PLATE)
    edges = edge_tip_angles(np.eye(3), points, com_estimate(points))
    long_edges = [e for e in edges if e[0] > 0.04]       # along x, 30 → 20 mm to the COM
    short_edges = [e for e in edges if 0.03 < e[0] < 0.045]
    assert len(long_edges) == 2 and len(short_edges) == 2
    for _, _, _, tip in long_edges:
        assert abs(tip - np.arctan2(0.02, 0.005)) < np.deg2rad(1.5)
    for _, _, _, tip in short_edges:
        assert abs(tip - np.arctan2(0.03, 0.005)) < np.deg2rad(1.5)


def test_tilted_poses_lean_on_an_edge_below_its_tipping_angle_touching_the_table():
    points = box_cloud(PLATE)
    config = TiltConfig()
    poses = tilted_poses(np.eye(3), PLATE[2] / 2, points, com_estimate(points), config)
    assert poses
    # Four edges (two long, two short), and each lean on an edge keeps the margin.
    assert len({round(float(np.rad2deg(angle_between(gravity_direction(p.rotation),
                                                      [0, 0, -1.0])))) for p in poses}) > 1
    for pose in poses:
        assert pose.tilt <= pose.tip_angle - np.deg2rad(config.margin_deg) + 1e-9
        world = points @ pose.rotation.T + [0.0, 0.0, pose.height]
        assert abs(world[:, 2].min()) < 1e-9
        # The face it rests on turned by the tilt, about a horizontal axis.
        assert abs(angle_between(gravity_direction(pose.rotation), [0, 0, -1.0])
                   - pose.tilt) < 1e-6
        # It touches the table along an edge: the lowest points lie on one line.
        low = world[world[:, 2] < 5e-4, :2]
        spread = np.linalg.svd(low - low.mean(axis=0), compute_uv=False)
        assert spread[1] / np.sqrt(len(low)) < 1e-3


def test_a_release_above_the_table_is_the_touching_lean_lifted_by_the_drop():
    points = box_cloud(PLATE)
    com = com_estimate(points)
    touching = tilted_poses(np.eye(3), PLATE[2] / 2, points, com)
    dropped = tilted_poses(np.eye(3), PLATE[2] / 2, points, com, drop=0.02)
    assert len(dropped) == len(touching) > 0
    for low, high in zip(touching, dropped):
        assert np.allclose(low.rotation, high.rotation) and high.tilt == low.tilt
        assert low.drop == 0.0 and high.drop == 0.02
        world = points @ high.rotation.T + [0.0, 0.0, high.height]
        assert abs(world[:, 2].min() - 0.02) < 1e-9


def test_a_placement_on_a_narrow_face_has_no_tilted_release():
    """Standing on its 10 × 60 mm side (tips at atan(5 / 20) = 14° < 15°), the plate would
    land with the energy of a fall on a face it rolls off."""
    points = box_cloud(PLATE)
    side = lean_rotation(np.array([0.0, 1.0, 0.0]), np.pi / 2)     # its −y face down
    side_down = side @ np.array([0.0, -1.0, 0.0])
    assert angle_between(side_down, [0, 0, -1.0]) < 1e-6
    height = -float((points @ side.T)[:, 2].min())
    assert tilted_poses(side, height, points, com_estimate(points)) == []


@pytest.mark.parametrize("beyond,drop", [(False, 0.0), (True, 0.0),
                                         (False, max(TiltConfig().drop_heights))])
def test_a_plate_let_go_leaned_falls_back_below_the_tipping_angle_and_over_beyond(beyond, drop):
    """The promise of a tilted release, in PyBullet: let go at the largest lean kept on
    a long edge, touching the table or from the highest drop above it, the plate falls
    back onto its face; leaned 10° past that edge's tipping angle instead, it falls over
    onto its side."""
    points = box_cloud(PLATE)
    com = com_estimate(points)
    poses = [p for p in tilted_poses(np.eye(3), PLATE[2] / 2, points, com, drop=drop)
             if abs(p.tip_angle - np.arctan2(0.02, 0.005)) < np.deg2rad(2)]
    pose = max(poses, key=lambda p: p.tilt)
    rotation, height = pose.rotation, pose.height
    if beyond:
        extra = lean_rotation(np.array([*_edge_normal(rotation), 0.0]),
                              -(pose.tip_angle - pose.tilt + np.deg2rad(10)))
        rotation = extra @ rotation
        height = -float((points @ rotation.T)[:, 2].min())
    plate = RigidObject("plate", "test-solid", trimesh.creation.box(PLATE))
    with World() as world:
        body = world.add_object(plate)
        world.set_pose(body, rotation, np.array([0.0, 0.0, height + 1e-4]))
        settle(world, body, RestConfig(max_time=4.0))
        final, _ = world.pose(body)
    flat = angle_between(gravity_direction(final), [0.0, 0.0, -1.0])
    if beyond:
        assert flat > np.deg2rad(60)           # on a 10 mm side (90°) or further
    else:
        assert flat < np.deg2rad(3)


def _edge_normal(rotation):
    """Outward xy normal of the edge a leaned pose stands on: the horizontal direction its
    raised face's normal leans away from."""
    up = rotation @ np.array([0.0, 0.0, 1.0])     # the face that was on top
    horizontal = up[:2] / np.linalg.norm(up[:2])
    return horizontal


def _graph(nodes, edges):
    graph = ManipulationGraph(scene=None, grasps=[])
    for node in nodes:
        graph.nodes[node.id] = node
        graph.graph.add_node(node.id, type=node.type, tilted=node.tilted,
                             release=node.release)
    graph.graph.add_edges_from(edges, grasps=[0])
    return graph


def test_a_tilted_release_only_ends_a_plan_and_only_when_asked():
    """Start → a tilted release of type 1 → type 2 would be 2 steps, but the part does not
    stay tilted to be picked again; the plain way is 3. A tilted goal node 1 step away is
    the plan only with ``tilted``."""
    def node(node_id, type_id, tilted=False):
        return Node(node_id, type_id, np.eye(3), np.zeros(3), feasible={0: None},
                    settles_to=np.eye(3) if tilted else None)
    nodes = [node(INITIAL, 0), node(1, 1, tilted=True), node(2, 2), node(3, 1), node(4, 3),
             node(5, 2, tilted=True)]
    graph = _graph(nodes, [(INITIAL, 1), (1, 2), (INITIAL, 3), (3, 4), (4, 2)])
    assert graph.shortest_path(2) == [INITIAL, 3, 4, 2]
    assert graph.shortest_path(2, tilted=True) == [INITIAL, 3, 4, 2]
    graph.graph.add_edge(INITIAL, 5, grasps=[0])
    assert graph.shortest_path(2) == [INITIAL, 3, 4, 2]
    assert graph.shortest_path(2, tilted=True) == [INITIAL, 5]
    assert graph.one_step_goals(2) == []          # one plain pick-and-place: none
    only_tilted = _graph([node(INITIAL, 0), node(5, 2, tilted=True)], [(INITIAL, 5)])
    with pytest.raises(PlanningError, match="no feasible grasp in any placement"):
        only_tilted.shortest_path(2)


def test_an_avoided_tilted_release_is_not_planned_with_again():
    """Two tilted releases of the goal type one step away (releases 0 and 1); the part
    fell elsewhere from release 0 often enough (``avoid_releases``): the plan takes 1, and
    with both avoided, the plain two steps."""
    def node(node_id, type_id, release=-1):
        return Node(node_id, type_id, np.eye(3), np.zeros(3), feasible={0: None},
                    settles_to=np.eye(3) if release >= 0 else None, release=release)
    nodes = [node(INITIAL, 0), node(1, 2, release=0), node(2, 2, release=1), node(3, 1),
             node(4, 2)]
    graph = _graph(nodes, [(INITIAL, 1), (INITIAL, 2), (INITIAL, 3), (3, 4)])
    assert graph.shortest_path(2, tilted=True) == [INITIAL, 1]
    assert graph.shortest_path(2, tilted=True, avoid_releases=frozenset({0})) == [INITIAL, 2]
    assert graph.shortest_path(2, tilted=True,
                               avoid_releases=frozenset({0, 1})) == [INITIAL, 3, 4]


def test_the_fall_clears_a_hand_whose_pads_straddle_it():
    """A plate leaned on an edge falls back by turning about it: the grasped region moves
    perpendicular to the edge. Closing along the edge (within 35°), the pads lie on either
    side of that motion; closing across it, the part falls into a pad."""
    points = box_cloud(PLATE)
    pose = tilted_poses(np.eye(3), PLATE[2] / 2, points, com_estimate(points))[0]
    across = np.cross(pose.axis, [0.0, 0.0, 1.0])

    def grasp(closing):
        closing = np.asarray(closing, float) / np.linalg.norm(closing)
        approach = np.cross(closing, across) if abs(closing @ across) < 0.99 \
            else np.array([0.0, 0.0, -1.0])
        approach /= np.linalg.norm(approach)
        frame = np.eye(4)
        frame[:3, :3] = pose.rotation.T @ np.column_stack(
            [np.cross(closing, approach), closing, approach])
        return frame
    turned = [np.cos(a) * pose.axis + np.sin(a) * across for a in np.deg2rad([30.0, 40.0])]
    mask = pose.fall_clears_the_hand(np.array([
        grasp(pose.axis), grasp(-pose.axis), grasp(turned[0]),     # clear
        grasp(turned[1]), grasp(across), grasp([0.0, 0.0, 1.0])]))  # into a pad
    assert mask.tolist() == [True, True, True, False, False, False]
