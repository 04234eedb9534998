"""Grasp candidates and their feasibility with the Panda: analytic invariants."""

import numpy as np
import pytest

from stableplace.geometry.pointcloud import estimate_normals
from stableplace.geometry.rotations import geodesic_distance
from stableplace.grasping.candidates import MAX_WIDTH, GraspConfig, antipodal_pairs, sample_grasps
from stableplace.grasping.feasibility import FeasibilityConfig, feasible_grasps, prefilter
from stableplace.sim.robot import Scene, tcp_pose_for

BOX = np.array([0.03, 0.05, 0.04])     # side lengths, metres; 0.05 along y


def box_surface(count: int, rng) -> np.ndarray:
    """Points on the surface of a box centred at the origin."""
    points = rng.uniform(-0.5, 0.5, (count, 3)) * BOX
    axis = rng.integers(0, 3, count)
    points[np.arange(count), axis] = np.sign(rng.standard_normal(count)) * BOX[axis] / 2
    return points


@pytest.fixture(scope="module")
def box_points():
    return box_surface(1500, np.random.default_rng(0))


def test_antipodal_pairs_on_a_box_fit_the_hand_and_oppose(box_points):
    normals = estimate_normals(box_points)
    config = GraspConfig()
    pairs = antipodal_pairs(box_points, normals, np.random.default_rng(1), config)
    assert len(pairs) > 10
    first, second = box_points[pairs[:, 0]], box_points[pairs[:, 1]]
    width = np.linalg.norm(second - first, axis=1)
    assert np.all(width <= MAX_WIDTH + 1e-9)
    direction = (second - first) / width[:, None]
    cone = np.cos(np.deg2rad(config.friction_deg))
    assert np.all(np.abs(np.sum(normals[pairs[:, 0]] * direction, axis=1)) >= cone)
    assert np.all(np.sum(normals[pairs[:, 0]] * normals[pairs[:, 1]], axis=1) <= -np.cos(
        np.deg2rad(2 * config.friction_deg)))
    # On a box, antipodal contacts lie on opposite faces: along its main axis the
    # separation is that side of the box.
    delta = np.abs(second - first)
    axis = np.argmax(delta, axis=1)
    assert np.all(np.abs(delta[np.arange(len(axis)), axis] - BOX[axis]) < 0.004)


def test_grasp_frames_are_right_handed_with_y_through_the_contacts(box_points):
    grasps = sample_grasps(box_points, np.random.default_rng(2), GraspConfig(pairs=12))
    assert grasps
    for grasp in grasps[::7]:
        rotation = grasp.pose[:3, :3]
        assert np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-9)
        assert np.isclose(np.linalg.det(rotation), 1.0)
        line = grasp.contacts[1] - grasp.contacts[0]
        assert abs(abs(line @ grasp.closing) - np.linalg.norm(line)) < 1e-9
        assert abs(grasp.approach @ grasp.closing) < 1e-9


@pytest.fixture(scope="module")
def scene(box_points):
    with Scene() as s:
        s.set_obstacle(box_points)
        yield s


def test_feasible_grasps_reach_their_pose_by_forward_kinematics(scene, box_points):
    rng = np.random.default_rng(3)
    grasps = sample_grasps(box_points, rng, GraspConfig(pairs=16, approaches=8))
    rotation, position = np.eye(3), np.array([0.0, 0.0, BOX[2] / 2])
    config = FeasibilityConfig(grasp_tolerance=0.0005)
    report = feasible_grasps(scene, grasps, rotation, position, rng, config)
    assert report.solutions, report.summary()
    by_index = {g.index: g for g in grasps}
    for index, solution in list(report.solutions.items())[:10]:
        target_rotation, target = tcp_pose_for(rotation, position, by_index[index].pose)
        reached_rotation, reached = scene.forward(solution.q_grasp)
        # Within the asked tolerance (0.5 mm), not IK's 5 mm: refined answers get there.
        assert np.linalg.norm(reached - target) <= config.grasp_tolerance
        assert geodesic_distance(reached_rotation, target_rotation) < np.deg2rad(5)
        assert np.all(solution.q_grasp >= scene.limits.lower - 1e-9)
        assert np.all(solution.q_grasp <= scene.limits.upper + 1e-9)
        # The approach pose is the grasp pose backed off along the approach direction.
        back_rotation, back = scene.forward(solution.q_approach)
        assert np.linalg.norm(back - (target - 0.08 * target_rotation[:, 2])) < 5e-3


def test_prefilter_rejects_approaches_from_below_the_table(box_points):
    grasps = sample_grasps(box_points, np.random.default_rng(4), GraspConfig(pairs=16))
    rotation, position = np.eye(3), np.array([0.0, 0.0, BOX[2] / 2])
    passed, _ = prefilter(grasps, rotation, position)
    upward = np.array([g.approach[2] > 0.2 for g in grasps])   # approach pointing up
    assert passed.any()
    assert not np.any(passed & upward)


def test_the_hand_model_finds_the_fingers_lowest_point_like_pybullet(scene):
    """The pre-filter's finger hulls against PyBullet's own finger collision shapes: for
    random arm configurations, the lowest finger point the model predicts from the TCP
    pose is the height PyBullet measures between the fingers and the table plane."""
    from stableplace.grasping.hand import finger_points
    from stableplace.sim.robot import FINGER_JOINTS, HOME
    rng = np.random.default_rng(7)
    for _ in range(12):
        q = HOME + rng.uniform(-0.6, 0.6, 7)
        opening = float(rng.uniform(0.01, 0.08))
        scene.set_fingers(opening)
        rotation, origin = scene.forward(q)
        model = float(np.min(finger_points(opening) @ rotation[2] + origin[2]))
        measured = min(point[8] for link in FINGER_JOINTS
                       for point in scene.client.getClosestPoints(
                           scene.robot, scene.world.plane, 1.0, linkIndexA=link))
        assert abs(model - measured) < 1.5e-3, (q, model, measured)


def test_points_inside_hand_agrees_with_a_plain_half_space_test():
    """The bounding-box shortcut of the finger test against every plane for every point."""
    from stableplace.grasping.hand import (
        TCP_OFFSET,
        finger_hull,
        finger_points,
        hand_boxes,
        points_inside_hand,
    )
    rng = np.random.default_rng(8)
    opening, margin = 0.03, 0.001
    points = rng.uniform([-0.03, -0.06, -0.14], [0.03, 0.06, 0.02], (20000, 3))
    _, normals, offsets = finger_hull()
    expected = np.zeros(len(points), dtype=bool)
    for low, high in hand_boxes():
        expected |= np.all((points >= low - margin) & (points <= high + margin), axis=1)
    for sign in (1.0, -1.0):         # left finger, and the right one turned 180° about z
        flip = np.diag([sign, sign, 1.0])
        origin = np.array([0.0, sign * opening / 2, 0.0584 - TCP_OFFSET])
        local = (points - origin) @ flip
        expected |= np.all(local @ normals.T <= offsets + margin, axis=1)
    found = points_inside_hand(points, opening, margin)
    assert np.array_equal(found, expected)
    assert 100 < found.sum() < len(points)
    # The fingers' hull vertices are inside (on the boundary of) the model.
    assert points_inside_hand(finger_points(opening), opening, 1e-9).all()


def _outermost_naive(points, pairs, reach_ahead, reach_behind, half_width, thickness,
                     margin, approaches):
    """One pair, one approach, one point at a time."""
    keep = []
    for i, j in pairs:
        a, b = points[i], points[j]
        centre, half = (a + b) / 2, np.linalg.norm(b - a) / 2
        axis = (b - a) / (2 * half)
        helper = np.eye(3)[np.argmin(np.abs(axis))]
        e1 = np.cross(axis, helper) / np.linalg.norm(np.cross(axis, helper))
        e2 = np.cross(axis, e1)
        reachable = False
        for angle in 2 * np.pi * np.arange(approaches) / approaches:
            approach = np.cos(angle) * e1 + np.sin(angle) * e2
            side = np.cross(axis, approach)
            blocked = False
            for point in points:
                rel = point - centre
                along = abs(rel @ axis)
                if half + margin < along < half + thickness and \
                        -reach_behind <= rel @ approach <= reach_ahead and \
                        abs(rel @ side) <= half_width:
                    blocked = True
                    break
            reachable |= not blocked
        keep.append(reachable)
    return np.array(keep)


def test_outermost_agrees_with_a_pair_by_pair_loop():
    from stableplace.grasping.candidates import outermost
    rng = np.random.default_rng(3)
    points = rng.uniform(-0.03, 0.03, (150, 3))
    pairs = rng.choice(len(points), (60, 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    args = dict(reach_ahead=0.003, reach_behind=0.008, half_width=0.008,
                finger_thickness=0.025, margin=0.002, approaches=8)
    fast = outermost(points, pairs, chunk=7, **args)
    naive = _outermost_naive(points, pairs, *args.values())
    assert np.array_equal(fast, naive)
    assert 0 < fast.sum() < len(fast)


def _all_round_naive(points, pairs, pad_radius, thickness, margin):
    """One pair, one point at a time."""
    keep = []
    for i, j in pairs:
        a, b = points[i], points[j]
        centre, half = (a + b) / 2, np.linalg.norm(b - a) / 2
        axis = (b - a) / (2 * half)
        blocked = False
        for point in points:
            rel = point - centre
            along = rel @ axis
            if half + margin < abs(along) < half + thickness and \
                    np.linalg.norm(rel - along * axis) < pad_radius:
                blocked = True
        keep.append(not blocked)
    return np.array(keep)


def test_reachable_all_round_agrees_with_a_pair_by_pair_loop():
    from stableplace.grasping.candidates import reachable_all_round
    rng = np.random.default_rng(4)
    points = rng.uniform(-0.03, 0.03, (200, 3))
    pairs = rng.choice(len(points), (80, 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    args = dict(pad_radius=0.008, finger_thickness=0.025, margin=0.002)
    fast = reachable_all_round(points, pairs, chunk=7, **args)
    naive = _all_round_naive(points, pairs, *args.values())
    assert np.array_equal(fast, naive)
    assert 0 < fast.sum() < len(fast)


def _boss_on_plate(rng, contact_height):
    """A 30 mm cube standing on a 70 × 70 × 5 mm plate (top at z = 2.5 mm), and the index
    pair of two points on opposite side walls of the cube at ``contact_height``."""
    plate = box_surface(3000, rng) * np.array([70, 70, 5]) / BOX / 1000
    cube = box_surface(2000, rng) * 0.030 / BOX
    cube[:, 2] += 0.0025 + 0.015
    contacts = np.array([[-0.015, 0.0, contact_height], [0.015, 0.0, contact_height]])
    points = np.vstack([plate, cube[cube[:, 2] > 0.0026], contacts])
    return points, np.array([[len(points) - 2, len(points) - 1]])


def test_fingers_from_above_reach_a_boss_standing_on_a_plate_but_none_reach_a_bore():
    """Per approach, not a disc round the closing line: fingers coming down beside the
    cube end above the plate, 5.5 mm below the contacts; fingertips reaching 6 mm hit it,
    and from every other side a pad has the plate or the cube under it. Across the inside
    of a ring the fingers meet the wall from every side."""
    from stableplace.grasping.candidates import outermost
    rng = np.random.default_rng(5)
    points, pairs = _boss_on_plate(rng, 0.008)
    assert outermost(points, pairs, reach_ahead=0.002).all()
    assert not outermost(points, pairs, reach_ahead=0.006).any()
    angle = rng.uniform(0, 2 * np.pi, 4000)
    radius = rng.choice([0.010, 0.014], 4000)          # bore 20 mm, wall 4 mm
    ring = np.stack([radius * np.cos(angle), radius * np.sin(angle),
                     rng.uniform(-0.01, 0.01, 4000)], axis=1)
    ring = np.vstack([ring, [[0.010, 0.0, 0.0], [-0.010, 0.0, 0.0]]])
    assert not outermost(ring, np.array([[len(ring) - 2, len(ring) - 1]]),
                         reach_ahead=0.002).any()


def test_a_low_boss_on_a_plate_gets_pairs_across_it_only_from_the_partial_ones():
    """An 8 mm cube on a 5 mm plate: a pair across the cube has the plate within a pad's
    disc beyond its contacts (but where the sparse cloud leaves a gap), so it is
    :func:`outermost`'s per-approach check (fingers from above end above the plate) that
    keeps them."""
    rng = np.random.default_rng(2)
    plate = box_surface(900, rng) * np.array([60, 60, 5]) / BOX / 1000
    cube = box_surface(700, rng) * np.array([30, 30, 8]) / BOX / 1000
    cube[:, 2] += 0.0025 + 0.004
    points = np.vstack([plate, cube[cube[:, 2] > 0.0026]])
    normals = estimate_normals(points)

    def across_cube(config):
        pairs = antipodal_pairs(points, normals, np.random.default_rng(4), config)
        first, second = points[pairs[:, 0]], points[pairs[:, 1]]
        horizontal = np.abs(first[:, 2] - second[:, 2]) < 0.002
        narrow = np.linalg.norm(second - first, axis=1) < 0.035     # not across the plate
        return int(np.sum(horizontal & narrow & (first[:, 2] > 0.003)))

    only_all_round, with_partial = across_cube(GraspConfig(partial_pairs=0)), \
        across_cube(GraspConfig(partial_pairs=80))
    assert with_partial >= only_all_round + 5


def _patches_naive(poses, points, band, half_width):
    from stableplace.grasping.hand import FINGER_LENGTH, FINGER_START, TCP_OFFSET
    z_low, z_tip = FINGER_START - TCP_OFFSET, FINGER_START + FINGER_LENGTH - TCP_OFFSET
    out = []
    for pose in poses:
        local = (points - pose[:3, 3]) @ pose[:3, :3]
        widths = []
        for side in (1.0, -1.0):
            under = [p for p in local if abs(p[0]) <= half_width and z_low <= p[2] <= z_tip
                     and side * p[1] > 0]
            if not under:
                widths.append(0.0)
                continue
            top = max(side * p[1] for p in under)
            patch = np.array([[p[0], p[2]] for p in under if side * p[1] >= top - band])
            if len(patch) < 3:
                widths.append(0.0)
                continue
            smallest = np.linalg.eigvalsh(np.cov(patch.T, bias=True))[0]
            widths.append(float(np.sqrt(12 * max(smallest, 0.0))))
        out.append(min(widths))
    return np.array(out)


def test_contact_patches_agree_with_a_grasp_by_grasp_loop(box_points):
    from stableplace.grasping.candidates import contact_patches
    grasps = sample_grasps(box_points, np.random.default_rng(6))[:12]
    poses = np.array([g.pose for g in grasps])
    fast = contact_patches(poses, box_points, chunk=7)
    assert np.allclose(fast, _patches_naive(poses, box_points, 0.0015, 0.007), atol=1e-9)


def test_a_pad_on_a_face_has_a_wide_patch_and_one_on_an_edge_a_narrow_one():
    """Across a 30 mm cube from above: the pads lie on the faces, the patch is the
    footprint's 14 mm. The cube turned 45° about the approach: each pad meets an edge."""
    from stableplace.geometry.rotations import rotation_about_z
    from stableplace.grasping.candidates import contact_patches, grasp_frames
    cube = box_surface(20000, np.random.default_rng(7)) * 0.03 / BOX
    down = np.array([[0.0, 0.0, -1.0]])
    on_faces = grasp_frames(np.zeros(3), np.array([0.0, 1.0, 0.0]), down)
    face = contact_patches(on_faces, cube)[0]
    assert 0.012 <= face <= 0.0145
    turned = cube @ rotation_about_z(np.pi / 4).T
    on_edges = contact_patches(on_faces, turned)[0]
    assert on_edges < 0.004


def test_hand_lowest_height_agrees_with_every_corner_of_the_hand_model():
    """The per-finger shortcut of the pre-filter against the plain minimum over all of
    :func:`hand_corners` (boxes and both fingers' hull vertices) of each grasp's opening."""
    from scipy.spatial.transform import Rotation

    from stableplace.grasping.hand import hand_corners, hand_lowest_height
    rng = np.random.default_rng(9)
    poses = np.tile(np.eye(4), (40, 1, 1))
    poses[:, :3, :3] = Rotation.random(40, random_state=3).as_matrix()
    poses[:, :3, 3] = rng.uniform(-0.03, 0.03, (40, 3))
    openings = rng.uniform(0.0, 0.08, 40)
    rotation, position = Rotation.random(random_state=4).as_matrix(), np.array([0.1, 0.2, 0.03])
    naive = [min((pose[:3, :3] @ corner + pose[:3, 3]) @ rotation[2] + position[2]
                 for corner in hand_corners(float(opening)))
             for pose, opening in zip(poses, openings)]
    assert np.allclose(hand_lowest_height(poses, rotation, position, openings), naive,
                       atol=1e-12)


def test_points_in_frames_agree_with_a_pose_by_pose_transform(box_points):
    from scipy.spatial.transform import Rotation

    from stableplace.grasping.hand import points_in_frames
    poses = np.tile(np.eye(4), (9, 1, 1))
    poses[:, :3, :3] = Rotation.random(9, random_state=5).as_matrix()
    poses[:, :3, 3] = np.random.default_rng(10).uniform(-0.05, 0.05, (9, 3))
    naive = np.array([(box_points - pose[:3, 3]) @ pose[:3, :3] for pose in poses])
    assert np.allclose(points_in_frames(poses, box_points), naive.transpose(2, 0, 1),
                       atol=1e-15)
    assert np.allclose(points_in_frames(poses, box_points, axes=(2, 0)),
                       naive.transpose(2, 0, 1)[[2, 0]], atol=1e-15)


def test_hand_clear_of_cloud_agrees_with_a_grasp_by_grasp_check(box_points):
    """The chunked, per-opening batch against points_inside_hand on each grasp alone."""
    from stableplace.grasping.hand import hand_clear_of_cloud, points_inside_hand
    rng = np.random.default_rng(11)
    grasps = sample_grasps(box_points, rng, GraspConfig(pairs=8, approaches=6))
    poses = np.array([g.pose for g in grasps])
    # Shifted and turned a little, so that some hands do hold points.
    poses[:, :3, 3] += rng.normal(0.0, 0.01, (len(poses), 3))
    openings = rng.choice([0.02, 0.05, 0.08], len(poses))
    probe = box_points[:300]
    naive = [not points_inside_hand((probe - pose[:3, 3]) @ pose[:3, :3], opening,
                                    0.001).any()
             for pose, opening in zip(poses, openings)]
    found = hand_clear_of_cloud(poses, probe, openings, chunk=5)
    assert np.array_equal(found, naive)
    assert 0 < found.sum() < len(found)


def _t_nut_cloud():
    """A 10 mm T-nut's outline standing on its flange (metres, z up from the table): the
    flange 10 × 10 × 4.76 mm, the stem 10 × 6.9 mm across y on top of it up to 10.31 mm."""
    from clouds import box_cloud
    flange = box_cloud((0.010, 0.010, 0.00476), count=3000, seed=3) + [0, 0, 0.00238]
    stem = box_cloud((0.010, 0.0069, 0.00555), count=3000, seed=4) + [0, 0, 0.00476 + 0.002775]
    return np.vstack([flange, stem])


def _top_down(height):
    """A top-down TCP pose over the origin, closing along y, the TCP ``height`` up."""
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]
    pose[2, 3] = height
    return pose


def test_closed_fingers_that_sit_on_the_flange_beside_a_stem_are_refused():
    """Gripped across the 6.9 mm stem, the fingertips pass 0.3 mm above the flange,
    which sticks out 1.5 mm on either side: the closed hand's check refuses it; 3 mm
    above the flange it passes, and a part's own gripped faces never count."""
    from stableplace.grasping.hand import (
        FINGER_LENGTH,
        FINGER_START,
        TCP_OFFSET,
        fingers_clear_when_closed,
    )
    points = _t_nut_cloud()
    tip = FINGER_START + FINGER_LENGTH - TCP_OFFSET
    width = 0.0069
    low = _top_down(0.00476 + tip + 0.0003)[None]
    high = _top_down(0.00476 + tip + 0.003)[None]
    assert not fingers_clear_when_closed(low, points, width, margin=0.001)[0]
    assert fingers_clear_when_closed(high, points, width, margin=0.001)[0]
    # A plain 6.9 mm block gripped across at mid-height: only its pressed faces are near.
    from clouds import box_cloud
    block = box_cloud((0.010, width, 0.020), count=4000, seed=5)
    assert fingers_clear_when_closed(_top_down(0.004)[None], block, width, margin=0.001)[0]
