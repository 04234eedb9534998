"""Physics of the ground truth: simple solids rest the way mechanics says they must."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from conftest import EXPECTED_TYPES

from stableplace.dataset.types import placement_types, quasi_static_types
from stableplace.geometry.rotations import angle_between, gravity_direction
from stableplace.sim.drops import support_points
from stableplace.sim.stability import check_placement
from stableplace.sim.world import World, resting_position

NAMES = list(EXPECTED_TYPES)


def _types(obj, records):
    return placement_types(obj, records.stable_rotation, records.stable_position,
                           records.contact_points, records.settled, np.random.default_rng(0))


@pytest.mark.parametrize("name", NAMES)
def test_drops_settle_on_the_table(solids, dropped, name):
    records = dropped[name]
    assert records.settled.mean() >= 0.98
    obj = solids[name]
    lowest = [np.min((obj.hull.vertices @ r.T + p)[:, 2])
              for r, p in zip(records.stable_rotation, records.stable_position)]
    # Resting means touching: the lowest point is on the table (within the contact margin).
    assert np.max(np.abs(lowest)) < 1e-3


@pytest.mark.parametrize("name", NAMES)
def test_simple_solids_have_their_known_number_of_types(solids, dropped, name):
    types, drop_type = _types(solids[name], dropped[name])
    assert len(types) == EXPECTED_TYPES[name]
    assert np.isclose(sum(t.frequency for t in types), 1.0, atol=0.02)
    assert np.all(np.diff([t.frequency for t in types]) <= 0)
    assert np.mean(drop_type >= 0) >= 0.97


def test_box_types_are_its_face_pairs(solids, dropped):
    types, _ = _types(solids["box"], dropped["box"])
    for t in types:
        # Each type is one axis, either sign: both opposite faces merged by symmetry.
        axis = np.argmax(np.abs(t.down[0]))
        assert all(np.argmax(np.abs(d)) == axis for d in t.down)
        assert np.allclose(np.abs(t.down).max(axis=1), 1.0, atol=0.02)
    # Largest face (the 30 x 50 mm one, normal along x) is the most frequent resting face.
    assert np.argmax(np.abs(types[0].down[0])) == 0


@pytest.mark.parametrize("name", NAMES)
def test_drop_types_agree_with_quasi_static_analysis(solids, dropped, name):
    obj = solids[name]
    types, _ = _types(obj, dropped[name])
    quasi = quasi_static_types(obj, np.random.default_rng(0))
    assert len(quasi) == len(types)
    for t in types:
        # Every direction of a drop type is close to some direction of one quasi-static type.
        matches = {k for d in t.down for k, (qd, _) in enumerate(quasi)
                   if np.min(angle_between(qd, d)) < np.deg2rad(10)}
        assert len(matches) == 1
    # And the most likely type is the same.
    assert np.min(angle_between(quasi[0][0], types[0].down[0])) < np.deg2rad(10)


@pytest.mark.parametrize("name", NAMES)
def test_every_recorded_stable_pose_is_stable_when_resimulated(solids, dropped, name):
    obj, records = solids[name], dropped[name]
    with World() as world:
        body = world.add_object(obj)
        for rotation, position in zip(records.stable_rotation[records.settled],
                                      records.stable_position[records.settled]):
            assert check_placement(world, body, rotation, position).stable


def test_tilted_box_on_an_edge_is_unstable(solids):
    box = solids["box"]
    tilt = np.array([[1, 0, 0], [0, np.cos(0.6), -np.sin(0.6)], [0, np.sin(0.6), np.cos(0.6)]])
    with World() as world:
        body = world.add_object(box)
        result = check_placement(world, body, tilt, np.zeros(3))
    assert not result.stable and result.angle_change > np.deg2rad(10)


@pytest.mark.parametrize("name", NAMES)
def test_contact_points_lie_on_the_table_and_span_a_plane(solids, dropped, name):
    records = dropped[name]
    for rotation, position, contacts in zip(records.stable_rotation[:50],
                                            records.stable_position[:50],
                                            records.contact_points[:50]):
        world_points = contacts @ rotation.T + position
        assert np.max(np.abs(world_points[:, 2])) < 1.5e-3
        area = np.linalg.norm(np.cross(world_points[1] - world_points[0],
                                       world_points[2] - world_points[0]))
        assert area > 1e-8


def test_support_points_of_edge_and_vertex_contacts_still_fix_the_table(solids):
    box = solids["box"]
    on_edge = Rotation.from_euler("x", 45, degrees=True).as_matrix()
    on_corner = Rotation.from_euler("xy", [45, np.degrees(np.arctan(1 / np.sqrt(2)))],
                                    degrees=True).as_matrix()
    for rotation, expected_kind in [(np.eye(3), 0), (on_edge, 1), (on_corner, 2)]:
        position = resting_position(box, rotation)
        points, kind = support_points(box, rotation, position)
        assert kind == expected_kind
        world_points = points @ rotation.T + position
        assert np.allclose(world_points[:, 2], 0.0, atol=1e-9)
        assert np.linalg.norm(np.cross(world_points[1] - world_points[0],
                                       world_points[2] - world_points[0])) > 1e-6


def test_gravity_directions_of_drops_are_unit(dropped):
    u = gravity_direction(dropped["box"].stable_rotation)
    assert np.allclose(np.linalg.norm(u, axis=1), 1.0)


def test_a_lying_rivet_rests_although_the_solver_reports_speed():
    # Polygonal bodies of revolution sit still while PyBullet keeps reporting ~0.2 rad/s;
    # the speed test alone let some drops of this rivet run out of time "not settled".
    from dataclasses import replace

    from stableplace.objects.catalog import make_part
    from stableplace.sim.drops import DropConfig, drop_object
    # Rates over the 40 drops, not one seeded outcome (contacts go elsewhere on another
    # machine's last bits). Seeds 0-3 of 40 drops: speeds only settled 33-37, poses all 40.
    rivet = make_part("conventional_rivet", 0, "test")
    speeds_only = DropConfig(rest=replace(DropConfig().rest, still_angle=0.0))
    by_speed = drop_object(rivet, 40, np.random.default_rng(0), speeds_only).settled
    records = drop_object(rivet, 40, np.random.default_rng(0), DropConfig())
    assert records.settled.mean() >= 0.95 and by_speed.sum() < records.settled.sum()
    with World() as world:
        body = world.add_object(rivet)
        for rotation, position in zip(records.stable_rotation, records.stable_position):
            assert check_placement(world, body, rotation, position).stable


def test_stillness_is_judged_by_the_poses_not_the_speeds():
    from stableplace.sim.rest import RestConfig, _still
    rest = RestConfig()
    times = np.linspace(0.0, 1.0, 121)
    still = [(t, 0.3, 0.3, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])) for t in times]
    assert _still(still, rest)
    # Turning at 1°/s about z: 1° over the window, twice the tolerance.
    half = np.deg2rad(times) / 2
    turning = [(t, 0.0, 0.0, np.zeros(3), np.array([0.0, 0.0, np.sin(h), np.cos(h)]))
               for t, h in zip(times, half)]
    assert not _still(turning, rest)
    sliding = [(t, 0.0, 0.0, np.array([0.001 * t, 0.0, 0.0]), np.array([0.0, 0.0, 0.0, 1.0]))
               for t in times]
    assert not _still(sliding, rest)
