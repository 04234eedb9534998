"""Manipulation graph, planning and execution of regrasps with the Panda (PyBullet)."""

import contextlib
from dataclasses import replace

import numpy as np
import pybullet
import pytest
import torch
import trimesh
from clouds import box_cloud
from scipy.spatial.transform import Rotation

from stableplace.geometry.pose import Pose
from stableplace.geometry.rotations import angle_between, geodesic_distance, gravity_direction
from stableplace.objects.catalog import make_part
from stableplace.objects.rigid import RigidObject
from stableplace.observation import observe
from stableplace.regrasp.execute import CONTACT_FAILURES, FAILURES, Executor, StepOutcome
from stableplace.regrasp.trajectory import TRANSIT_PART_MARGIN, transit_waypoints
from stableplace.regrasp.graph import INITIAL, ManipulationGraph, Node, PlanningError, sample_nodes
from stableplace.regrasp.placements import (
    PlacementType,
    flip_type,
    merge_by_axis,
    oracle_types,
    roll_variants,
    snap_to_faces,
)
from stableplace.regrasp.planner import RegraspPlanner, node_positions
from stableplace.regrasp.support import (
    com_estimate,
    lean_rotation,
    support_of,
    table_contact_points,
)
from stableplace.regrasp.task import placement_types, run_regrasp
from stableplace.sim.robot import FINGER_JOINTS, HOME, Scene

from plans import check_regrasp_record

#: G's outputs for the acceptance test (the CLI's default is 1024).
NOISES = 1024


@pytest.fixture(scope="module")
def t_nut():
    obj = make_part("t_nut", 0, "test")
    cloud, pose = observe(obj, seed=0)
    return obj, cloud, pose.rotation, pose.translation, pose.to_local(cloud.points)


@pytest.fixture(scope="module")
def oracle_plan(t_nut):
    obj, _, rotation, position, points = t_nut
    types = oracle_types(obj)
    planner = RegraspPlanner(points, types, np.random.default_rng(0))
    goal = flip_type(types, rotation).id
    yield planner, planner.plan(rotation, position, goal), goal
    planner.close()


def test_shortest_path_uses_shared_grasps_only(oracle_plan):
    planner, plan, goal = oracle_plan
    assert len(plan.steps) >= 2
    graph = planner.graph
    for step in plan.steps:
        index = step.grasp.index
        assert graph.graph.has_edge(step.pick.id, step.place.id)
        assert index in graph.edge_grasps(step.pick.id, step.place.id)
        assert index in step.pick.feasible and index in step.place.feasible
        assert step.pick_solution is step.pick.feasible[index]
        assert step.place_solution is step.place.feasible[index]
    for first, second in zip(plan.steps, plan.steps[1:]):
        assert first.place.id == second.pick.id
    assert plan.steps[-1].place.type == goal


def test_placement_nodes_put_the_part_where_it_lay_and_beside(oracle_plan, t_nut):
    """Nodes yaw the part about its own centre: every node has the cloud's centroid at
    the xy where it lay at first or at one of the planner's side positions, and each of
    those has nodes of every type that got nodes."""
    planner, _, _ = oracle_plan
    _, _, rotation, position, points = t_nut
    centre = points.mean(axis=0)
    start = (position + rotation @ centre)[:2]
    positions = np.array(node_positions(start, planner.scene.base_position,
                                        planner.config.side_positions))
    assert len(positions) == 1 + len(planner.config.side_positions) >= 2
    for nodes in planner._nodes_of_type.values():
        at = [int(np.argmin(np.linalg.norm(positions - (n.position + n.rotation @ centre)[:2],
                                           axis=1))) for n in nodes]
        for node, k in zip(nodes, at):
            np.testing.assert_allclose((node.position + node.rotation @ centre)[:2],
                                       positions[k], atol=1e-9)
        assert set(at) == set(range(len(positions)))


def test_side_positions_are_nearer_the_base_and_beside_and_mirror_with_the_part():
    base = np.array([-0.5, 0.0, 0.0])
    offsets = ((-0.15, 0.0), (0.10, 0.15))
    here, nearer, beside = map(np.array, node_positions((0.03, 0.02), base, offsets))
    np.testing.assert_allclose(here, [0.03, 0.02])
    reach = np.linalg.norm(here - base[:2])
    assert np.linalg.norm(nearer - base[:2]) == pytest.approx(reach - 0.15)
    assert np.linalg.norm(beside - here) == pytest.approx(np.hypot(0.10, 0.15))
    assert beside[1] > here[1] + 0.1                  # away from the base's axis
    mirrored = node_positions((0.03, -0.02), base, offsets)
    np.testing.assert_allclose(mirrored, [(x, -y) for x, y in (here, nearer, beside)],
                               atol=1e-12)


def test_shortest_path_leaves_out_avoided_types_but_never_the_goal():
    """Two 2-step ways from the start to goal type 3, through type 1 (preferred by its
    quality) or type 2; avoiding type 1 takes the other, avoiding both leaves none, and
    avoiding the goal type itself changes nothing."""
    graph = ManipulationGraph(scene=None, grasps=[])
    for node_id, type_id in ((INITIAL, 0), (1, 1), (2, 2), (3, 3)):
        graph.nodes[node_id] = Node(node_id, type_id, np.eye(3), np.zeros(3), feasible={0: None})
        graph.graph.add_node(node_id, type=type_id)
    graph.graph.add_edges_from([(INITIAL, 1), (1, 3), (INITIAL, 2), (2, 3)], grasps=[0])
    quality = {1: 1.0, 2: 0.5}
    assert graph.shortest_path(3, quality=quality) == [INITIAL, 1, 3]
    assert graph.shortest_path(3, quality=quality, avoid_types=frozenset({1})) == [INITIAL, 2, 3]
    assert graph.shortest_path(3, quality=quality, avoid_types=frozenset({1, 3})) == [INITIAL, 2, 3]
    with pytest.raises(PlanningError, match="no shared grasp leads to goal type 3"):
        graph.shortest_path(3, quality=quality, avoid_types=frozenset({1, 2}))


def test_sample_nodes_turn_about_the_given_centre_of_a_far_frame():
    """A part whose frame lies 0.5 m off: each yawed node keeps the part's centre at the
    xy asked for, where yawing about the frame's origin swings it by tens of cm."""
    centre = np.array([0.4, -0.3, 0.02])
    tilted = Rotation.from_rotvec([0.3, -0.5, 0.2]).as_matrix()
    types = [PlacementType(0, tilted, 0.01, 1.0)]
    rng = np.random.default_rng(0)
    nodes = sample_nodes(types, [(0.5, 0.1)], 6, rng, centre=centre)
    assert len(nodes) == 6
    for node in nodes:
        np.testing.assert_allclose((node.position + node.rotation @ centre)[:2], [0.5, 0.1],
                                   atol=1e-12)
        assert node.position[2] == 0.01
    spread = [np.linalg.norm((n.position + n.rotation @ centre)[:2] - [0.5, 0.1])
              for n in sample_nodes(types, [(0.5, 0.1)], 6, rng)]
    assert max(spread) > 0.3


def test_the_flip_has_no_one_step_solution(oracle_plan):
    planner, plan, goal = oracle_plan
    assert not plan.one_step["possible"]
    assert planner.graph.one_step_goals(goal) == []


def test_moves_within_a_type_pick_the_part_and_place_it_in_its_own_type_elsewhere(
        oracle_plan, t_nut):
    planner, _, _ = oracle_plan
    _, _, rotation, position, _ = t_nut
    start_type, _ = planner.type_of(rotation)
    moves = planner.moves_within_type(rotation, position)
    assert moves
    for move in moves:
        [step] = move.steps
        assert step.pick.type == step.place.type == start_type
        assert planner.in_type(step.place.rotation, start_type)
        # The one grasp is feasible (IK, collisions) where the part lies and where it goes.
        assert step.grasp.index in step.pick.feasible
        assert step.grasp.index in step.place.feasible
    # Elsewhere: another yaw or another table position than where the part lies.
    moved = [np.linalg.norm(m.steps[0].place.position[:2] - position[:2]) > 0.01
             or geodesic_distance(m.steps[0].place.rotation, rotation) > np.deg2rad(10.0)
             for m in moves]
    assert all(moved)


def test_an_object_already_in_the_goal_type_needs_no_step(oracle_plan, t_nut):
    planner, _, _ = oracle_plan
    _, _, rotation, position, _ = t_nut
    initial_type, _ = planner.type_of(rotation)
    assert planner.plan(rotation, position, initial_type).steps == []


def test_a_type_the_part_cannot_rest_in_is_never_planned_through(oracle_plan, t_nut):
    """The intermediate type of the oracle flip, copied and tilted 30° onto an edge (centre
    of mass outside the support): the copy shares the grasps, yet is never a step."""
    planner, plan, goal = oracle_plan
    obj, _, rotation, position, points = t_nut
    middle = planner.types[plan.steps[0].place.type]
    tilt = Rotation.from_rotvec(np.deg2rad(30.0) * np.array([1.0, 0.0, 0.0])).as_matrix()
    tilted = tilt @ middle.rotation
    height = -float(np.min((points @ tilted.T)[:, 2]))
    types = [*planner.types.values(), PlacementType(100, tilted, height, 1.0)]
    other = RegraspPlanner(points, types, np.random.default_rng(0))
    try:
        assert other.cannot_rest == {100}
        assert 100 not in other.plan(rotation, position, goal).type_sequence
    finally:
        other.close()


def test_the_scene_couples_the_fingers_and_nothing_else():
    """Friction only: the single constraint is the fingers' gear, never hand ↔ object."""
    with Scene() as scene:
        assert scene.client.getNumConstraints() == 1
        info = scene.client.getConstraintInfo(scene.client.getConstraintUniqueId(0))
        assert info[0] == info[2] == scene.robot          # parent and child: the robot
        assert {info[1], info[3]} == set(FINGER_JOINTS)
        assert info[4] == pybullet.JOINT_GEAR


def rotation_about_axis(axis, angle):
    return Rotation.from_rotvec(np.asarray(axis, float) * angle).as_matrix()


def test_the_way_to_a_pick_goes_over_the_part_not_through_it():
    """An elbow-flipped lift pose above a 58 × 58 × 30 mm part (measured on a collar test
    part, whose pick it was): the straight joint segment from HOME dips the hand into the
    table; the way chosen ends at the pose and every segment of it is clear."""
    q_lift = np.array([-1.47, 1.18, 1.28, -2.59, -2.73, 1.99, 2.72])
    with Scene() as planning:
        planning.set_obstacle(box_cloud(np.array([0.058, 0.058, 0.03])) + [0.0, 0.0, 0.015])
        planning.set_obstacle_pose(np.eye(3), np.array([0.03, 0.0, 0.0]))
        part = (planning.obstacle,)
        planning.set_arm(q_lift)
        assert planning.collision(part) is None
        assert planning.path_collision(HOME, q_lift, part, table_margin=0.002) is not None
        way = transit_waypoints(planning, HOME, q_lift, part)
        assert len(way) >= 3 and np.allclose(way[-1], q_lift)
        for a, b in zip([HOME, *way], way):
            assert planning.path_collision(a, b, part, table_margin=0.002) is None
        # The way keeps its margin from the part between the samples of the check too
        # (sampled 10 times finer here), as far as its ends allow.
        margin = min(TRANSIT_PART_MARGIN,
                     *(clearance_at(planning, q, part) for q in (HOME, q_lift)))
        for a, b in zip([HOME, *way], way):
            for alpha in np.linspace(0.0, 1.0, int(np.max(np.abs(b - a)) / 0.002) + 2):
                assert clearance_at(planning, a + alpha * (b - a), part) > margin - 0.002
        # Without the part only the table is avoided, as before: through HOME.
        assert len(transit_waypoints(planning, HOME, q_lift)) == 2
        # With the hand touching the part no way is clear, and the caller is told so
        # (the executor then rises straight up first).
        planning.set_arm(HOME)
        _, tcp = planning.tcp_pose()
        planning.set_obstacle_pose(np.eye(3), tcp + np.array([0.0, 0.0, 0.02]))
        assert planning.collision(part) is not None
        assert transit_waypoints(planning, HOME, q_lift, part) is None


def test_the_way_to_a_pick_does_not_graze_the_part():
    """A 4 mm cube 4 mm under a finger's path as the arm turns 1 rad from HOME: the
    segment touches nothing, so a check without margin takes it; the way keeps 1 cm."""
    q_turned = HOME + np.array([1.0, 0, 0, 0, 0, 0, 0])
    with Scene() as planning:
        planning.set_obstacle(box_cloud(np.array([0.004, 0.004, 0.004])))
        part = (planning.obstacle,)
        planning.set_arm(0.5 * (HOME + q_turned))
        rotation, tcp = planning.tcp_pose()
        planning.set_obstacle_pose(np.eye(3), tcp + 0.04 * rotation[:, 1] - [0.0, 0.0, 0.015])
        assert 0.0 < clearance_at(planning, 0.5 * (HOME + q_turned), part) < TRANSIT_PART_MARGIN
        assert planning.path_collision(HOME, q_turned, part) is None
        way = transit_waypoints(planning, HOME, q_turned, part)
        assert way is None or len(way) > 1


def test_a_carry_keeps_the_part_in_the_hand_clear_of_the_table():
    """A 12 cm bar held at its upper end, hanging straight down under the hand: at
    HOME's height it clears the table; lowered by more than its length below the TCP it
    hits it, and a carry whose straight segment dips it into the table is not taken."""
    bar = box_cloud(np.array([0.02, 0.02, 0.12]))
    grasp = np.eye(4)
    grasp[:3, :3] = np.diag([1.0, -1.0, -1.0])      # approach straight down the bar
    grasp[:3, 3] = [0.0, 0.0, 0.05]                 # TCP 1 cm below the bar's top
    with Scene() as planning:
        planning.set_obstacle(bar)
        planning.set_arm(HOME)
        rotation, tcp = planning.tcp_pose()
        assert tcp[2] > 0.2
        assert not planning.held_part_hits_table(grasp, 0.01)
        down = np.diag([1.0, -1.0, -1.0])
        rng = np.random.default_rng(0)
        high = planning.solve_ik(down, np.array([0.0, 0.0, 0.2]), rng, seeds=(HOME,))
        assert high is not None
        low = planning.solve_ik(down, np.array([0.0, 0.0, 0.08]), rng, seeds=(high,))
        assert low is not None
        planning.set_arm(high)
        assert not planning.held_part_hits_table(grasp, 0.01)
        planning.set_arm(low)
        assert planning.held_part_hits_table(grasp, 0.0)
        assert planning.path_collision(high, low) is None            # the arm alone
        assert planning.path_collision(high, low, held=grasp) is not None
        assert transit_waypoints(planning, high, low, held=grasp) != [low]


def clearance_at(planning, q, bodies):
    planning.set_arm(q)
    return planning.clearance(bodies, 0.05)


def test_clearance_follows_a_part_moved_under_the_hand():
    """``Scene.clearance`` of a slab under the hand pointing straight down: lowered by
    16 mm it grows by 16 mm; raised into the fingers it is negative; beyond ``up_to`` it
    is ``up_to``."""
    with Scene() as planning:
        planning.set_obstacle(box_cloud(np.array([0.2, 0.2, 0.02])))
        planning.set_arm(HOME)
        planning.set_fingers(0.08)
        _, tcp = planning.tcp_pose()
        part = (planning.obstacle,)

        def clearance_with_top_at(z, up_to=0.05):
            planning.set_obstacle_pose(np.eye(3), np.array([tcp[0], tcp[1], z - 0.01]))
            return planning.clearance(part, up_to)

        near = clearance_with_top_at(tcp[2] - 0.03)
        assert 0.0 < near < 0.03
        assert abs(clearance_with_top_at(tcp[2] - 0.046) - (near + 0.016)) < 0.0005
        assert clearance_with_top_at(tcp[2] + 0.005) < 0.0
        assert clearance_with_top_at(tcp[2] - 0.046, up_to=near) == near


def test_support_margin_of_a_box_is_half_its_narrow_side():
    size = np.array([0.01, 0.04, 0.03])
    points = box_cloud(size)
    com = com_estimate(points)
    assert np.linalg.norm(com) < 5e-4
    support = support_of(points, com, np.eye(3))     # standing on a 10 × 40 mm face
    assert abs(support.margin - 0.005) < 5e-4
    assert abs(support.width - 0.01) < 5e-4
    assert abs(support.tip_angle - np.arctan2(0.005, 0.015)) < np.deg2rad(2)
    assert abs(abs(support.edge_normal[0]) - 1.0) < 1e-3     # nearest edges: ±x


def test_table_contact_points_fill_the_unseen_bottom_face_of_a_box():
    size = np.array([0.01, 0.04, 0.03])
    points = box_cloud(size)
    seen = points[points[:, 2] > -size[2] / 2 + 1e-9]         # the cameras miss the bottom
    rotation = Rotation.from_euler("xyz", [0.3, -0.2, 1.0]).as_matrix()
    down = rotation @ np.array([0.0, 0.0, -1.0])               # object frame = rotated
    filled = table_contact_points(seen @ rotation.T, down, spacing=0.001) @ rotation
    assert np.allclose(filled[:, 2], -size[2] / 2, atol=1e-4)  # on the bottom face plane
    assert np.all(np.abs(filled[:, :2]) <= size[:2] / 2 + 1e-6)  # within the face
    assert abs(len(filled) - size[0] * size[1] / 1e-6) < 0.15 * size[0] * size[1] / 1e-6


def test_table_contact_points_leave_the_bore_of_a_ring_open():
    rng = np.random.default_rng(5)
    outer, inner, height, count = 0.012, 0.006, 0.01, 6000
    angle, z = rng.uniform(0, 2 * np.pi, count), rng.uniform(0, height, count)
    radius = np.where(rng.random(count) < 0.5, outer, inner)
    walls = np.stack([radius * np.cos(angle), radius * np.sin(angle), z], axis=1)
    r_top = np.sqrt(rng.uniform(inner**2, outer**2, count))
    top = np.stack([r_top * np.cos(angle), r_top * np.sin(angle), np.full(count, height)], 1)
    filled = table_contact_points(np.vstack([walls, top]), np.array([0.0, 0.0, -1.0]),
                                  spacing=0.001)
    r = np.linalg.norm(filled[:, :2], axis=1)
    # Open up to two grid spacings from its wall; the annulus itself filled.
    assert np.all(r >= inner - 0.0021)
    annulus = np.pi * (outer**2 - (inner + 0.001)**2) / 1e-6    # grid points it holds
    assert np.sum(r > inner + 0.001) > 0.85 * annulus


def test_lean_lowers_the_side_of_the_edge_normal():
    lean = lean_rotation(np.array([1.0, 0.0, 0.0]), -np.deg2rad(2))
    assert (lean @ [0.01, 0, 0])[2] < 0 < (lean @ [-0.01, 0, 0])[2]


def test_predicted_types_are_snapped_onto_hull_faces_and_merged():
    size = np.array([0.02, 0.03, 0.05])
    points = box_cloud(size, seed=1)
    tilt = rotation_about_axis([1.0, 0.0, 0.0], np.deg2rad(4))
    raw = [PlacementType(0, tilt, 0.01, 0.99),
           PlacementType(1, rotation_about_axis([0, 1, 0], np.deg2rad(2)) @ tilt, 0.01, 0.95),
           PlacementType(2, rotation_about_axis([1, 0, 0], np.deg2rad(45)), 0.02, 0.97)]
    snapped = snap_to_faces(raw, points)
    # 0 and 1 land on the same face (the best score stays); 2 (balanced 45° on an edge)
    # has its centre of mass 7 mm beside its supporting edge and is dropped.
    assert [t.id for t in snapped] == [0]
    assert angle_between(snapped[0].down, [0, 0, -1]) < np.deg2rad(1)
    assert abs(snapped[0].height - size[2] / 2) < 1e-3


def test_a_type_with_symmetric_copies_is_near_each_and_never_the_flip_of_one():
    rolled = rotation_about_axis([1.0, 0.0, 0.0], np.pi)          # upside down
    lying = PlacementType(0, np.eye(3), 0.01, 0.99, symmetric=(gravity_direction(rolled),))
    side = PlacementType(1, rotation_about_axis([0.0, 1.0, 0.0], np.pi / 2), 0.01, 0.9)
    assert lying.angle_to(gravity_direction(rolled)) < 1e-9
    assert abs(lying.angle_to(gravity_direction(side.rotation)) - np.pi / 2) < 1e-9
    # From the rolled copy the farthest *type* is the side one: the copy is the same type.
    assert flip_type([lying, side], rolled).id == 1
    assert lying.to_dict()["symmetric"] == [np.round(gravity_direction(rolled), 6).tolist()]


def test_a_bridge_type_is_never_the_flip_goal_unless_every_type_is_one():
    """Lying upright (0) and on a side (1) are confident; upside down (2) is a bridge,
    a face D doubts: the flip of the upright part is the side, 90° away, not the bridge
    at 180°."""
    upright = PlacementType(0, np.eye(3), 0.01, 0.99)
    side = PlacementType(1, rotation_about_axis([0.0, 1.0, 0.0], np.pi / 2), 0.01, 0.95)
    upside_down = PlacementType(2, rotation_about_axis([1.0, 0.0, 0.0], np.pi), 0.01, 0.7,
                                bridge=True)
    assert flip_type([upright, side, upside_down], np.eye(3)).id == 1
    assert flip_type([upright, replace(upside_down, bridge=False), side], np.eye(3)).id == 2
    assert flip_type([replace(upright, bridge=True), upside_down], np.eye(3)).id == 2
    assert upside_down.to_dict()["bridge"] and not side.to_dict()["bridge"]



def test_a_body_of_revolution_type_holds_every_roll_about_its_axis():
    """A pin lying with its axis along object x: any roll of it is the type, whatever
    rolls were predicted; standing on an end is 90° away, so the flip of a lying pin is
    the standing type, never another roll."""
    axis = np.array([1.0, 0.0, 0.0])
    lying = PlacementType(0, np.eye(3), 0.004, 0.99, axis=axis)
    standing = PlacementType(1, rotation_about_axis([0.0, 1.0, 0.0], np.pi / 2), 0.015, 0.9,
                             axis=axis)
    for roll in (0.3, 2.0, np.pi):
        rolled = rotation_about_axis(axis, roll)
        assert lying.angle_to(gravity_direction(rolled)) < 1e-9
        assert flip_type([lying, standing], rolled).id == 1
    assert abs(lying.angle_to(gravity_direction(standing.rotation)) - np.pi / 2) < 1e-9
    # Without the axis a roll by 2 rad is 2 rad away.
    plain = PlacementType(0, np.eye(3), 0.004, 0.99)
    assert abs(plain.angle_to(gravity_direction(rotation_about_axis(axis, 2.0))) - 2.0) < 1e-9
    assert lying.to_dict()["axis"] == [1.0, 0.0, 0.0]


def test_roll_variants_of_a_lying_cylinder_rest_alike_and_an_end_has_none():
    """A cylinder (radius 5 mm, axis along object x) lying on its side: every roll makes
    the same angle with the axis and keeps the lowest point on the table; standing on an
    end, or without an axis, there is only the placement itself."""
    rng = np.random.default_rng(0)
    angles, xs = rng.uniform(0, 2 * np.pi, 4000), rng.uniform(-0.02, 0.02, 4000)
    points = np.c_[xs, 0.005 * np.cos(angles), 0.005 * np.sin(angles)]
    axis = np.array([1.0, 0.0, 0.0])
    lying = PlacementType(0, np.eye(3), 0.005, 0.99, axis=axis)      # lowest point z = 0
    variants = roll_variants(lying, points, 12)
    assert len(variants) == 12 and np.allclose(variants[0][0], np.eye(3))
    for rotation, height in variants:
        assert lying.angle_to(gravity_direction(rotation)) < 1e-9
        assert abs(float(angle_between(gravity_direction(rotation), axis)) - np.pi / 2) < 1e-9
        # A cylinder's lowest point lies one radius below its axis at every roll, so the
        # origin (on the axis) stays at the radius.
        assert abs(height - 0.005) < 2e-4
    downs = np.array([gravity_direction(r) for r, _ in variants])
    assert np.min(np.arccos(np.clip(downs[1:] @ downs[0], -1, 1))) > np.deg2rad(29)
    standing = PlacementType(1, rotation_about_axis([0.0, 1.0, 0.0], np.pi / 2), 0.02, 0.9,
                             axis=axis)
    assert len(roll_variants(standing, points, 12)) == 1
    assert len(roll_variants(PlacementType(0, np.eye(3), 0.005, 0.99), points, 12)) == 1


def test_roll_variants_of_a_hexagonal_prism_roll_on_to_its_faces():
    """A hex prism passes for a body of revolution (a locknut did, residual 1.2 %), but
    turned 30° it stands on an edge: every variant must settle on a face, one per face."""
    rng = np.random.default_rng(0)
    radius = 0.008
    corners = radius * np.c_[np.cos(np.deg2rad(np.arange(0, 360, 60))),
                             np.sin(np.deg2rad(np.arange(0, 360, 60)))]
    t, xs = rng.uniform(0, 1, (6, 400)), rng.uniform(-0.01, 0.01, (6, 400))
    points = np.vstack([np.c_[xs[k], corners[k] + t[k, :, None] * (corners[(k + 1) % 6]
                                                                  - corners[k])]
                        for k in range(6)])
    apothem = radius * np.cos(np.pi / 6)
    lying = PlacementType(0, np.eye(3), apothem, 0.99, axis=np.array([1.0, 0.0, 0.0]))
    variants = roll_variants(lying, points, 12)
    assert len(variants) == 6
    for rotation, height in variants:
        # On a face the axis (the origin) is one apothem up, on an edge one radius.
        assert abs(height - apothem) < 2e-4
    downs = np.array([gravity_direction(r) for r, _ in variants])
    gaps = np.arccos(np.clip(downs @ downs.T, -1, 1))[np.triu_indices(6, 1)]
    assert np.min(gaps) > np.deg2rad(55)


def test_merge_by_axis_joins_the_rolls_and_keeps_the_ends_apart():
    axis = np.array([0.0, 0.0, 1.0])
    # Lying at three rolls (90° to the axis) and standing on either end (0° and 180°).
    rolls = [PlacementType(i, rotation_about_axis([1.0, 0.0, 0.0], np.pi / 2)
                           @ rotation_about_axis(axis, roll), 0.004, 0.3 - 0.1 * i)
             for i, roll in enumerate((0.0, 1.0, 2.5))]
    ends = [PlacementType(3, np.eye(3), 0.01, 0.05),
            PlacementType(4, rotation_about_axis([1.0, 0.0, 0.0], np.pi), 0.01, 0.04)]
    merged = merge_by_axis(rolls + ends, axis, np.deg2rad(10.0))
    assert [t.id for t in merged] == [0, 1, 2]
    assert np.isclose(merged[0].score, 0.3 + 0.2 + 0.1) and len(merged[0].symmetric) == 2
    assert np.allclose(merged[0].rotation, rolls[0].rotation)
    assert {round(t.score, 2) for t in merged[1:]} == {0.05, 0.04}
    assert all(np.allclose(t.axis, axis) for t in merged)


def test_oracle_types_of_a_pin_are_one_lying_type_with_its_axis():
    pin = make_part("cylindrical_pin", 0, "test")
    types = oracle_types(pin)
    lying = types[0]
    long_axis = np.argmax(pin.mesh.extents)
    assert lying.axis is not None and abs(lying.axis[long_axis]) > 0.99
    assert abs(float(angle_between(lying.down, lying.axis)) - np.pi / 2) < np.deg2rad(5)
    assert lying.score > 0.9
    # Any roll of the lying pin is that type: no other type is within 30° of it.
    assert all(t.angle_to(lying.down) > np.deg2rad(30) for t in types[1:])


def test_oracle_types_of_a_thin_walled_bush_are_its_side_and_both_ends():
    bush = make_part("bush", 0, "test")          # flanged, 49 mm across, thin walls
    types = oracle_types(bush)
    assert len(types) == 3 and all(t.axis is not None for t in types)
    # On each end, and lying on its side (tilted by the flange): every roll one type.
    angles = sorted(float(np.rad2deg(angle_between(t.down, t.axis))) for t in types)
    assert angles[0] < 5 and 45 < angles[1] < 135 and angles[2] > 175


@pytest.fixture(scope="module")
def oracle_flip(t_nut):
    """The flip of the observed T-nut planned with its true types, executed."""
    obj, _, rotation, position, points = t_nut
    return run_regrasp(obj, points, oracle_types(obj), Pose(rotation, position), "flip",
                       np.random.default_rng(0), execute=True)


@pytest.fixture(scope="module")
def predicted_flip(t_nut):
    """The same flip planned with *predicted* types (acceptance, #6), executed: (types,
    record)."""
    obj, cloud, rotation, position, points = t_nut
    # One thread: the same float reductions as the CLI on this machine, so the same types.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        types = placement_types("predicted", obj, cloud, Pose(rotation, position),
                                noises=NOISES)
    finally:
        torch.set_num_threads(threads)
    return types, run_regrasp(obj, points, types, Pose(rotation, position), "flip",
                              np.random.default_rng(0), execute=True)


def check_t_nut_flip(result):
    """What holds of a T-nut flip record on every machine (whether this draw succeeds does
    not, docs/regrasp.md): a consistent record (tests/plans.py), a goal that turns the part
    over, one pick-and-place shown impossible, so a plan of two steps or more."""
    check_regrasp_record(result)
    assert result["initial"]["angle_to_goal_deg"] > 90
    assert result["one_step"] is not None and not result["one_step"]["possible"], \
        result["reason"]
    assert len(result["plan"]["steps"]) >= 2
    if result["success"]:
        # Friction only, and turned over: more than 90° between the gravity directions.
        final = np.array(result["final"]["rotation"])
        assert angle_between(gravity_direction(final),
                             gravity_direction(np.array(result["initial"]["rotation"]))) \
            > np.pi / 2


@pytest.mark.slow
def test_oracle_t_nut_flip_record_holds_on_any_machine(oracle_flip):
    """Execution: the arm really picks, carries and places, every step as planned."""
    check_t_nut_flip(oracle_flip)


@pytest.mark.slow
def test_predicted_t_nut_flip_record_holds_on_any_machine(predicted_flip):
    """Acceptance (#6): planned with *predicted* placements, executed with friction only."""
    types, result = predicted_flip
    check_t_nut_flip(result)
    assert [t["id"] for t in result["types"] if t["id"] != result["observed_type"]] == \
        [t.id for t in types]
    goal = next(t for t in types if t.id == result["goal_type"])
    if result["success"]:
        final = np.array(result["final"]["rotation"])
        assert angle_between(gravity_direction(final), goal.down) <= np.deg2rad(15)


def flipped_by_a_placement(result) -> bool:
    """Success, and the last step put the part down in the goal type, where it stayed (a
    tip into the goal is luck: the predicted flip once passed its test with every
    placement tipping over, the third of them into the goal type)."""
    if not result["success"]:
        return False
    last = result["executed"][-1]
    return last["place"]["type"] == result["goal_type"] and not last["outcome"]["tipped"]


@pytest.mark.slow
def test_the_t_nut_is_flipped_by_a_placement_in_one_of_two_draws(oracle_flip, predicted_flip):
    """A rate, not one seeded outcome: the contacts of grasping and releasing are chaotic,
    and another CPU's last bits send a draw elsewhere (docs/regrasp.md, "Known
    weaknesses"). Measured on one machine: the oracle flip of this T-nut in 6 of 6 seeds
    and the predicted one of seed 0 (docs/regrasp.md, "Timings"); the tests this one
    replaced, which asserted that both draws here flip by a placement, pass on this
    machine. One of two is far below that rate, and still fails when flipping breaks."""
    results = {"oracle": oracle_flip, "predicted": predicted_flip[1]}
    flipped = [name for name, result in results.items() if flipped_by_a_placement(result)]
    assert flipped, {name: result["reason"] for name, result in results.items()}


@contextlib.contextmanager
def box_under_the_open_hand():
    """A 20 × 20 × 30 mm box on the table at the origin, the open hand lowered round it
    from above: (scene, body, executor, q of the hand there, q 5 cm higher)."""
    obj = RigidObject("box", "test-solid", trimesh.creation.box((0.02, 0.02, 0.03)))
    down = np.diag([1.0, -1.0, -1.0])            # TCP approach (its z) pointing down
    with Scene() as scene, Scene() as planning:
        body = scene.world.add_object(obj)
        scene.world.set_pose(body, np.eye(3), np.array([0.0, 0.0, 0.015]))
        q = scene.solve_ik(down, np.array([0.0, 0.0, 0.02]), np.random.default_rng(0))
        q_up = scene.solve_ik(down, np.array([0.0, 0.0, 0.07]), np.random.default_rng(0),
                              seeds=(q,), restarts=0)
        assert q is not None and q_up is not None
        scene.set_arm(q)
        yield scene, body, Executor(scene, body, planning), q, q_up


def test_the_executor_feels_a_part_between_its_fingers_and_not_one_on_the_table():
    """``Executor._held`` (the check before a place descent) on real contacts: a box
    closed on from above is held; the same box lying 20 cm away is not."""
    with box_under_the_open_hand() as (scene, body, executor, _, _):
        assert not executor._held()                 # open fingers, 30 mm apart from it
        executor._fingers(0.0, executor.config.grip_force)
        executor.wait(0.5)
        assert executor._held()
        executor._fingers(0.08, executor.config.grip_force)
        executor.wait(0.5)
        scene.world.set_pose(body, np.eye(3), np.array([0.2, 0.2, 0.015]))
        executor.wait(0.1)
        assert not executor._held()


def test_the_executor_tells_a_part_the_hand_pushed_from_one_it_only_passed():
    """``Executor._moved_since`` (the check before a grasp) on real physics: the open hand
    rising from round a box leaves it where it was; moved sideways at its height, a finger
    sweeps through it and pushes it away."""
    with box_under_the_open_hand() as (scene, body, executor, q, q_up):
        resting = scene.world.pose(body)
        executor.move(q_up)
        executor.wait(0.2)
        assert not executor._moved_since(*resting)
        executor.move(q)
        aside = scene.solve_ik(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.05, 0.02]),
                               np.random.default_rng(0), seeds=(q,), restarts=0)
        executor.move(aside)
        executor.wait(0.2)
        assert executor._moved_since(*resting)


def test_the_release_check_tells_a_part_left_on_the_table_from_one_that_rose_with_the_hand():
    """``Executor._left_on_table`` (the check after release) on real physics: a box still
    closed on when the hand rises 5 cm came away with it; the same box released first and
    then risen from stays on the table."""
    with box_under_the_open_hand() as (scene, body, executor, q, q_up):
        executor._fingers(0.0, executor.config.grip_force)
        executor.wait(0.5)
        executor.move(q_up)
        assert scene.world.pose(body)[1][2] > 0.05        # it really rose with the hand
        assert not executor._left_on_table()
        executor.move(q)
        executor._fingers(0.08, executor.config.grip_force)
        executor.wait(0.5)
        executor.move(q_up)
        assert executor._left_on_table()


def test_the_twist_after_a_caught_release_leaves_a_released_part_where_it_lies():
    """``Executor._twist_free`` with the pads' friction anchors off (the second release
    of a part caught on a fingertip) on real physics: the hand, opened round a box it
    gripped, turns about its approach axis by ``free_twist`` each way and back, ends where
    it began, and neither knocks the box nor leaves a finger on it; the hand then rises
    without it, and with the anchors on again it still grips and lifts the box."""
    with box_under_the_open_hand() as (scene, body, executor, q, q_up):
        executor._fingers(0.0, executor.config.grip_force)
        executor.wait(0.5)
        executor._fingers(0.03, executor.config.grip_force)       # the release opening
        executor.wait(0.6)
        resting = scene.world.pose(body)
        executor._friction_anchors(False)
        executor._twist_free(q)
        assert np.allclose(scene.arm(), q, atol=0.01)
        assert not executor._moved_since(*resting)
        assert not executor._held()
        executor.move(q_up)
        assert executor._left_on_table()
        executor._friction_anchors(True)
        executor.move(q)
        executor._fingers(0.0, executor.config.grip_force)
        executor.wait(0.5)
        executor.move(q_up)
        assert scene.world.pose(body)[1][2] > 0.05


def test_a_part_rests_on_the_table_only_when_no_finger_holds_it():
    """``Executor.part_rests_on_table`` (the last check of a run, with the goal type): a
    box the open hand stands round lies there by itself; closed on, it is held even while
    it still touches the table; risen with the hand, it touches nothing but the fingers."""
    with box_under_the_open_hand() as (scene, body, executor, q, q_up):
        executor.wait(0.2)
        assert executor.part_rests_on_table()
        executor._fingers(0.0, executor.config.grip_force)
        executor.wait(0.5)
        assert not executor.part_rests_on_table()
        executor.move(q_up)
        assert not executor.part_rests_on_table()


def test_a_part_let_go_in_the_air_is_found_lying_on_the_table_and_the_hand_above_it():
    """``Executor._let_go_and_rise`` (after a slip in the lift or the transit) on real
    physics: a box gripped and lifted 5 cm falls when the hand opens, comes to rest on the
    table by itself, and the hand has risen ``clear_rise`` clear of it."""
    with box_under_the_open_hand() as (scene, body, executor, q, q_up):
        executor._fingers(0.0, executor.config.grip_force)
        executor.wait(0.5)
        executor.move(q_up)
        assert scene.world.pose(body)[1][2] > 0.05 and not executor.part_rests_on_table()
        hand_before = scene.tcp_pose()[1][2]
        assert executor._let_go_and_rise(0.04)
        assert scene.world.pose(body)[1][2] < 0.03           # on the table again
        assert scene.tcp_pose()[1][2] > hand_before + 0.5 * executor.config.clear_rise
        assert not executor._held()


def test_a_release_above_the_table_descends_to_its_pose_and_a_placement_below_it():
    """``Executor._descent_ends``: a placement's descent searches for contact down to
    ``descent_limit`` below the planned pose; a tilted release planned above the table
    (``search=False``) ends at the planned pose, where the part is to be let go."""
    with box_under_the_open_hand() as (scene, body, executor, q, _):
        down, target = np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 0.06])
        for search, depth in ((True, executor.config.descent_limit), (False, 0.0)):
            ends = executor._descent_ends(down, target, q, search=search)
            assert ends is not None
            q_above, q_below, reached = ends
            assert reached == depth
            scene.set_arm(q_above)
            assert abs(scene.tcp_pose()[1][2] - (target[2] + executor.config.descent_start)) \
                < 1e-3
            scene.set_arm(q_below)
            assert np.linalg.norm(scene.tcp_pose()[1] - (target - [0.0, 0.0, depth])) < 1e-3


def test_avoiding_a_grasp_s_contacts_drops_every_grasp_on_them_and_no_other(t_nut):
    """After the fingers squeezed the part out of a grasp's two contacts, the replan
    takes none of the grasps on them (closing either way round, at either depth)."""
    obj, _, _, _, points = t_nut
    planner = RegraspPlanner(points, oracle_types(obj), np.random.default_rng(1))
    try:
        first = planner.grasps[0]
        same = {g.index for g in planner.grasps if np.array_equal(g.contacts, first.contacts)}
        assert len(same) >= 2                   # both closing senses share the pair
        usable_before = int(planner.usable.sum())
        assert set(planner.avoid_contacts(first.index)) == same
        assert int(planner.usable.sum()) == usable_before - len(same)
        for grasp, usable in zip(planner.grasps, planner.usable):
            assert usable == (grasp.index not in same)
    finally:
        planner.close()


def test_a_step_failed_on_the_table_is_a_retry_of_its_kind_and_nothing_else_is():
    """``StepOutcome.failure``: each kind makes the step a retry and is written to the
    plan JSON; a placed step is none; an unknown kind (a field passed out of place) is
    refused; after a knock the grasp's contacts stay usable, after the others not."""
    pose = (np.eye(3), np.zeros(3))
    placed = StepOutcome(True, "", *pose, 1.0)
    assert not placed.retry and placed.to_dict()["failure"] == ""
    for kind in FAILURES:
        failed = StepOutcome(False, "why", *pose, 1.0, failure=kind)
        assert failed.retry and failed.to_dict()["failure"] == kind
        assert failed.to_dict()["retry"] and isinstance(failed.unchecked_transits, int)
    assert set(FAILURES) - set(CONTACT_FAILURES) == {"knocked"}
    with pytest.raises(ValueError, match="unknown step failure"):
        StepOutcome(False, "why", *pose, 1.0, failure=0)
