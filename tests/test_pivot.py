"""Pivoting on the table: the rolling geometry against analytic answers and naive twins,
and a key that no pick-and-place sequence flips, flipped by a pivot in PyBullet."""

import numpy as np
import pytest
from clouds import box_cloud
from scipy.spatial.transform import Rotation

from stableplace.geometry.pose import Pose
from stableplace.geometry.rotations import angle_between, gravity_direction, rotation_about_z
from stableplace.grasping.hand import hand_lowest_height
from stableplace.objects.catalog import make_part
from stableplace.observation import observe
from stableplace.regrasp.execute import Executor
from stableplace.regrasp.graph import PlanningError
from stableplace.regrasp.pivot import (
    PAD_TORSION,
    PivotError,
    axis_rotation,
    candidate_pivots,
    contact_edge,
    grip_force_window,
    lift_force_limit,
    plan_pivot,
    plan_tip,
    roll_contacts,
    roll_poses,
    roll_poses_naive,
)
from stableplace.regrasp.pivot_execute import execute_pivot, joint_path, table_motion, turn_about
from stableplace.regrasp.pivot_plan import plan_with_pivot
from stableplace.regrasp.placements import flip_type, oracle_types
from stableplace.regrasp.planner import RegraspPlanner
from stableplace.regrasp.support import com_estimate, table_contact_points
from stableplace.regrasp.task import run_regrasp
from stableplace.sim.rest import RestConfig, settle
from stableplace.sim.robot import FINGER_JOINTS, Scene

BOX = (0.075, 0.010, 0.008)


def _box():
    points = box_cloud(BOX, count=4000, seed=1)
    return points, com_estimate(points)


def test_first_pivot_of_a_box_is_its_analytic_edge():
    points, com = _box()
    # About +x the side t = x × z = −y goes down: the pivot is the bottom edge at y = −5 mm.
    contacts = roll_contacts(points, com, np.eye(3), np.array([1.0, 0.0, 0.0]), np.pi / 2)
    first = contacts[0]
    assert first.vertex[1] == pytest.approx(-BOX[1] / 2, abs=1e-4)     # a sampled corner
    assert first.vertex[2] == pytest.approx(-BOX[2] / 2, abs=3e-4)
    # The next face (the 8 mm side) comes down at 90°; the centre of mass passes over the
    # edge where the diagonal of the 10 × 8 mm section stands vertical.
    assert contacts[-1].end == pytest.approx(np.pi / 2)
    balance = [c.balance for c in contacts if c.balance is not None][0]
    assert balance == pytest.approx(np.arctan2(BOX[1] / 2, BOX[2] / 2), abs=np.deg2rad(2.0))
    edge = contact_edge(points, np.eye(4), first, np.array([1.0, 0.0, 0.0]))
    assert np.allclose(edge[:, 1:], [[-BOX[1] / 2, -BOX[2] / 2]] * 2, atol=3e-4)
    assert edge[0, 0] == pytest.approx(-BOX[0] / 2, abs=2e-3)
    assert edge[1, 0] == pytest.approx(BOX[0] / 2, abs=2e-3)


def test_arc_keeps_the_grasp_line_at_its_distance_from_the_pivot_edge():
    points, com = _box()
    axis = np.array([0.0, 1.0, 0.0])
    plan = plan_pivot(points, com, np.eye(3), BOX[2] / 2, axis, np.pi)
    first = plan.contacts[0]
    pivot = plan.start_pose[:3, :3] @ first.vertex + plan.start_pose[:3, 3]
    line = plan.grasp.contacts.mean(axis=0)           # the closing line the part turns about
    inside = plan.angles <= first.end
    world = np.einsum("kij,j->ki", plan.poses[inside, :3, :3], line) + plan.poses[inside, :3, 3]
    offsets = world - pivot
    distance = np.linalg.norm(offsets - np.outer(offsets @ axis, axis), axis=1)
    assert np.ptp(distance) < 1e-9
    assert distance[0] > 0.055                        # gripped near the far end of 75 mm
    # The TCP keeps its offset from that line in the hand: the hand turns about it.
    tcp = plan.tcp_path[:, :3, 3]
    for k in np.flatnonzero(inside):
        line_world = plan.poses[k, :3, :3] @ line + plan.poses[k, :3, 3]
        expected = axis_rotation(axis, plan.hand_angles[k]) @ (tcp[0] - world[0])
        assert np.allclose(tcp[k] - line_world, expected, atol=1e-9)
    # Flipped: the part ends turned by 180° about the axis, lying on its other face.
    assert gravity_direction(plan.end_pose[:3, :3]) @ [0, 0, 1.0] == pytest.approx(1.0)


def test_roll_poses_agree_with_their_naive_twin():
    points, com = _box()
    axis = np.array([0.6, 0.8, 0.0])
    rotation = Rotation.from_euler("z", 53, degrees=True).as_matrix()
    contacts = roll_contacts(points, com, rotation, axis, np.pi)
    angles = np.linspace(0.0, np.pi, 19)
    start = np.eye(4)
    start[:3, :3] = rotation
    fast = roll_poses(start, contacts, axis, angles)
    slow = roll_poses_naive(start, contacts, axis, angles)
    assert np.allclose(fast, slow, atol=1e-6)
    # Each pose rests on the table: its lowest point at the start's lowest level.
    lowest = [np.min(points @ p[:3, :3].T + p[:3, 3], axis=0)[2] for p in fast]
    assert np.allclose(lowest, lowest[0], atol=1e-6)


def test_turn_about_reads_back_the_turn_and_its_axis():
    rng = np.random.default_rng(3)
    for _ in range(20):
        start = Rotation.random(random_state=int(rng.integers(2**31))).as_matrix()
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(-np.pi + 0.01, np.pi - 0.01)
        turned, off = turn_about(start, axis_rotation(axis, angle) @ start, axis)
        assert turned == pytest.approx(angle)
        assert off == pytest.approx(0.0, abs=1e-6)
        # About a perpendicular axis: the turn's own axis is 90° off.
        other = np.cross(axis, rng.normal(size=3))
        other /= np.linalg.norm(other)
        assert turn_about(start, axis_rotation(other, angle) @ start, axis)[1] == \
            pytest.approx(np.pi / 2, abs=1e-6)


def test_grip_force_window_formula():
    low, high = grip_force_window(mass=0.04, lever=0.06, reach=0.035)
    weight = 0.04 * 9.81
    assert low == pytest.approx(weight * 0.035 / (2 * 1.0 * 0.06))
    assert high == pytest.approx(0.25 * weight * 0.06 / (2 * PAD_TORSION))
    # Lifting with the hand kept top-down: the key's 0.23 N stalls it at 37° (measured 36°).
    limit = lift_force_limit(mass=0.0365, lever=0.0247)
    assert np.rad2deg(np.arccos(0.23 / limit)) == pytest.approx(37.0, abs=1.5)
    # Too short a lever for the pads' torsion: the window closes.
    low, high = grip_force_window(mass=0.04, lever=0.01, reach=0.035)
    assert low > high


def test_plan_pivot_refuses_a_vertical_axis():
    points, com = _box()
    with pytest.raises(PivotError, match="horizontal"):
        plan_pivot(points, com, np.eye(3), BOX[2] / 2, np.array([0.0, 0.0, 1.0]), np.pi)


def test_the_hand_opens_to_the_widest_part_under_its_fingers():
    # A bar with 2 mm lips at its ends, 4 mm wider than the bar: the grasp's closing line
    # lies 10 mm from an end, the pads' strip misses the lip, the fingers do not.
    bar = box_cloud(BOX, count=4000, seed=1)
    lips = [box_cloud((0.002, 0.014, BOX[2]), count=400, seed=2 + k) + [x, 0.0, 0.0]
            for k, x in enumerate((-0.0365, 0.0365))]
    points = np.vstack([bar, *lips])
    plan = plan_pivot(points, com_estimate(points), np.eye(3), BOX[2] / 2,
                      np.array([0.0, 1.0, 0.0]), np.pi)
    assert plan.grasp.width == pytest.approx(0.014, abs=5e-4)
    # Without the lips the same grasp closes on the bar's own 10 mm.
    plain = plan_pivot(bar, com_estimate(bar), np.eye(3), BOX[2] / 2,
                       np.array([0.0, 1.0, 0.0]), np.pi)
    assert plain.grasp.width == pytest.approx(BOX[1], abs=5e-4)


def test_a_pivot_grip_wider_than_the_hand_opens_is_refused():
    points = box_cloud((0.075, 0.085, 0.008), count=4000, seed=1)
    with pytest.raises(PivotError, match="wider than the hand opens"):
        plan_pivot(points, com_estimate(points), np.eye(3), 0.004,
                   np.array([0.0, 1.0, 0.0]), np.pi)


@pytest.fixture(scope="module")
def key():
    """A test key observed lying flat, yawed so that its length runs along world y (the
    pivot axis across its width then lies along x, where the arm reaches the arc)."""
    obj = make_part("key", 0, "test")
    cloud, pose = observe(obj, seed=0)
    points = pose.to_local(cloud.points)
    points = np.vstack([points, table_contact_points(points, gravity_direction(pose.rotation))])
    world = points @ pose.rotation.T
    low = world[world[:, 2] <= world[:, 2].min() + 1e-3]
    direction = np.linalg.svd(low[:, :2] - low[:, :2].mean(axis=0))[2][0]
    yaw = rotation_about_z(np.pi / 2 - np.arctan2(direction[1], direction[0]))
    return obj, points, yaw @ pose.rotation, float(pose.translation[2])


def test_pick_and_place_cannot_flip_the_key(key):
    obj, points, rotation, height = key
    types = oracle_types(obj)
    planner = RegraspPlanner(points, types, np.random.default_rng(0))
    try:
        goal = flip_type(types, rotation).id
        with pytest.raises(PlanningError):
            planner.plan(rotation, np.array([0.0, 0.0, height]), goal)
    finally:
        planner.close()


def test_a_pivot_flips_the_key_in_pybullet(key):
    obj, points, rotation, height = key
    com = com_estimate(points)
    types = oracle_types(obj)
    goal = flip_type(types, rotation)
    with Scene() as scene, Scene() as planning:
        rng = np.random.default_rng(0)
        flips = [p for p in candidate_pivots(points, com, rotation, height)
                 if goal.angle_to(gravity_direction(p.end_pose[:3, :3])) < np.deg2rad(10)]
        plans = [p for p in flips if joint_path(planning, p, rng) is not None]
        assert plans, "no reachable pivot onto the flipped face"
        plan = plans[0]
        low, high = plan.force_window
        assert low * (1 - 1e-9) <= plan.grip_force < high
        body = scene.world.add_object(obj, collision="pieces")
        scene.world.set_pose(body, rotation, [0.0, 0.0, height])
        settle(scene.world, body, RestConfig(max_time=1.0))
        executor = Executor(scene, body, planning, points=points, rng=rng)
        start, _ = executor.object_pose()
        outcome = execute_pivot(executor, plan)
        final, _ = executor.object_pose()
        assert outcome.ok, outcome.reason
        # Turned by ~180° about an axis parallel to the closing axis (the pivot axis).
        turned, off = turn_about(start, final, plan.axis)
        assert abs(abs(turned) - np.pi) < np.deg2rad(8)
        assert outcome.axis_error < np.deg2rad(8)
        # The part followed the plan's turn and kept its edge on the table throughout.
        # Where the pads slip (the loose part) the edge never leaves the table; in the firm
        # part the cloud's profile is a little off the mesh's and the end lifts off for a
        # while before the balance (measured: 78 of 588 records, 64°-86°).
        record = outcome.turn
        loose = record[:, 0] > plan.angles[np.argmax(plan.grip_forces < plan.grip_forces[0])]
        assert record[loose, 2].all(), "the part left the table while turning in the fingers"
        assert record[:, 2].mean() > 0.9
        assert record[:, 3].all(), "the part left the fingers during the pivot"
        lag = np.abs(np.unwrap(record[:, 1]) - record[:, 0])
        assert lag.max() < np.deg2rad(15)
        # It rests on its other face, clear of the fingers; the hand never hit the table.
        assert goal.angle_to(gravity_direction(final)) < np.deg2rad(5)
        assert not any(point[4] in FINGER_JOINTS for point in
                       scene.client.getContactPoints(body.uid, scene.robot))
        assert not outcome.hand_touched_table


def test_regrasp_plans_and_runs_a_pivot_where_pick_and_place_has_none(key):
    obj, points, rotation, height = key
    result = run_regrasp(obj, points, oracle_types(obj),
                         Pose(rotation, np.array([0.0, 0.0, height])), "flip",
                         np.random.default_rng(0), execute=True, trajectories=False)
    # The pivot alone: no pick-and-place step planned or run.
    assert result["plan"]["steps"] == [] and result["executed"] == []
    pivot = result["plan"]["pivot"]
    assert pivot is not None and result["one_step"]["possible"] is False
    assert pivot["end_type"] == result["goal_type"]
    assert result["plan"]["before_pivot"] is None      # the key's pivot is in reach
    assert len(pivot["joint_path"]) == len(pivot["tcp_path"])
    assert result["pivot_outcome"]["ok"], result["pivot_outcome"]["reason"]
    assert result["success"], result["reason"]
    assert result["final"]["angle_to_goal_deg"] < 15.0


def test_a_pivot_out_of_reach_where_the_part_lies_comes_after_a_move_within_its_type():
    # The test clamp lying as observed: no pivot from its pose passes; from placements of
    # its type one pick-and-place away (other yaws and table positions), one does.
    obj = make_part("clamp", 0, "test")
    cloud, pose = observe(obj, seed=0)
    points = pose.to_local(cloud.points)
    points = np.vstack([points, table_contact_points(points, gravity_direction(pose.rotation))])
    types = oracle_types(obj)
    planner = RegraspPlanner(points, types, np.random.default_rng(0))
    try:
        goal = flip_type(types, pose.rotation).id
        with pytest.raises(PlanningError, match="pivot"):
            plan_with_pivot(planner, pose.rotation, pose.translation, goal,
                            np.random.default_rng(1), max_moves=0)
        found = plan_with_pivot(planner, pose.rotation, pose.translation, goal,
                                np.random.default_rng(1))
        [move] = found.before.steps
        start_type, _ = planner.type_of(pose.rotation)
        assert move.pick.type == move.place.type == start_type
        assert move.grasp.index in move.pick.feasible and move.grasp.index in move.place.feasible
        # The pivot starts where the move leaves the part, and the actions run in order.
        assert np.allclose(found.pivot.start_pose[:3, :3], move.place.rotation, atol=1e-9)
        assert np.allclose(found.pivot.start_pose[:3, 3], move.place.position, atol=1e-9)
        assert found.actions() == [move, found.pivot, *found.then.steps]
        assert found.steps == 2 + len(found.then.steps)
    finally:
        planner.close()


def test_a_moved_plan_keeps_the_hand_path_on_the_part():
    points, com = _box()
    plan = plan_pivot(points, com, np.eye(3), BOX[2] / 2, np.array([0.0, 1.0, 0.0]), np.pi)
    tracked = plan.start_pose.copy()
    tracked[:3, :3] = rotation_about_z(0.3)
    tracked[:3, 3] += [0.01, -0.02, 0.0]
    motion = table_motion(plan.start_pose, tracked)
    assert np.allclose(motion @ plan.start_pose, tracked, atol=1e-12)
    moved = plan.moved(motion)
    relative = np.linalg.inv(plan.poses) @ plan.tcp_path
    assert np.allclose(np.linalg.inv(moved.poses) @ moved.tcp_path, relative, atol=1e-9)
    assert np.allclose(moved.axis, rotation_about_z(0.3) @ plan.axis)
    # A tracker's tilt is left out: the motion stays a yaw and a shift along the table.
    tilted = tracked.copy()
    tilted[:3, :3] = axis_rotation([1.0, 0.0, 0.0], 0.02) @ tracked[:3, :3]
    assert np.allclose(table_motion(plan.start_pose, tilted)[2], [0, 0, 1, 0])


CUBE = (0.010, 0.010, 0.010)


def test_a_small_part_is_tipped_over_where_the_turned_hand_would_reach_the_table():
    """A 10 mm cube about a bottom edge: its centre of mass passes over the edge at 45°
    and it lands on its side at 90°, but the hand turned with it reaches the table
    first; the tip-over lets go past the balance, and its plan keeps the hand above the
    table all the way to the release."""
    points = box_cloud(CUBE, count=3000, seed=2)
    com = com_estimate(points)
    axis, height = np.array([1.0, 0.0, 0.0]), CUBE[2] / 2
    with pytest.raises(PivotError, match="reaches the table"):
        plan_pivot(points, com, np.eye(3), height, axis, np.pi / 2)
    plan = plan_tip(points, com, np.eye(3), height, axis, np.pi / 2)
    balance = next(c.balance for c in plan.contacts if c.balance is not None)
    assert balance == pytest.approx(np.pi / 4, abs=np.deg2rad(3))
    assert plan.release_angle == pytest.approx(balance + np.deg2rad(15), abs=1e-9)
    assert plan.angles[-1] == pytest.approx(plan.release_angle)
    assert plan.angle == pytest.approx(np.pi / 2)
    # Firm to the release; the hand turns with the part.
    assert np.all(plan.grip_forces == plan.grip_forces[0])
    assert np.allclose(plan.hand_angles, plan.angles)
    # The planned end: the part turned by 90° about the axis, on its side.
    assert angle_between(gravity_direction(plan.end_pose[:3, :3]),
                         gravity_direction(axis_rotation(axis, np.pi / 2))) < 1e-6
    in_hand = np.linalg.inv(plan.poses) @ plan.tcp_path
    lowest = [hand_lowest_height(in_hand[k:k + 1], plan.poses[k, :3, :3],
                                 plan.poses[k, :3, 3], plan.grasp.width)[0]
              for k in range(len(plan.poses))]
    assert min(lowest) >= 0.001 - 1e-9
    # The closing line lies within the part, a quarter of its length from the far end.
    line = (plan.start_pose @ plan.grasp.pose)[:3, 3]
    assert -CUBE[1] / 2 < line[1] < CUBE[1] / 2
    # candidate_pivots offers tip-overs only where the hand cannot follow the turn.
    tips = [p for p in candidate_pivots(points, com, np.eye(3), height)
            if p.release_angle is not None]
    assert tips and all(p.angles[-1] < p.angle for p in tips)


def test_a_tip_over_lays_the_10_mm_t_nut_on_its_planned_face_in_pybullet():
    """The 10 mm T-nut (4.7 g) lying on its side: a tip-over from the cloud puts it on
    the face it was planned for, clear of the fingers."""
    obj = make_part("t_nut", 0, "train")
    cloud, pose = observe(obj, seed=0)
    points = pose.to_local(cloud.points)
    points = np.vstack([points, table_contact_points(points, gravity_direction(pose.rotation))])
    com = com_estimate(points)
    rotation, position = pose.rotation, pose.translation
    with Scene() as scene, Scene() as planning:
        rng = np.random.default_rng(0)
        tips = [p for p in candidate_pivots(points, com, rotation, float(position[2]),
                                            xy=position[:2]) if p.release_angle is not None]
        reachable = [p for p in tips if joint_path(planning, p, rng) is not None]
        assert reachable, "no reachable tip-over"
        plan = reachable[0]
        body = scene.world.add_object(obj, collision="pieces")
        scene.world.set_pose(body, rotation, position)
        settle(scene.world, body, RestConfig(max_time=1.0))
        executor = Executor(scene, body, planning, points=points, rng=rng)
        start, _ = executor.object_pose()
        outcome = execute_pivot(executor, plan)
        final, _ = executor.object_pose()
        assert outcome.face_error < np.deg2rad(5), outcome.reason
        turned, _ = turn_about(start, final, plan.axis)
        assert abs(turned - plan.angle) < np.deg2rad(8)
        assert executor.part_rests_on_table()
