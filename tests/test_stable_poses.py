"""Quasi-static stable poses of a hull: their tipping angles against closed forms."""

import numpy as np
import trimesh

from stableplace.geometry.stable_poses import hull_poses, resting_support


def test_a_boxs_poses_tip_at_atan_of_half_its_narrower_side_over_its_half_height():
    extents = np.array([0.04, 0.03, 0.02])
    box = trimesh.creation.box(extents)
    poses = hull_poses(box, np.zeros(3), np.zeros(3))
    assert len(poses) == 6
    for pose in poses:
        vertical = int(np.argmax(np.abs(pose.down)))      # the axis the box stands on
        sides = np.delete(extents, vertical)
        expected = np.arctan2(sides.min() / 2, extents[vertical] / 2)
        assert abs(pose.tip_angle - expected) < 1e-6


def test_a_centre_of_mass_near_an_edge_leaves_a_small_tipping_angle():
    """A 2 cm cube whose centre of mass lies 0.9 of the way to one side: resting on its
    bottom it tips about that side at atan(0.1); the same shape uniform tips at 45°."""
    cube = trimesh.creation.box([0.02, 0.02, 0.02])
    shifted = hull_poses(cube, np.array([0.009, 0.0, 0.0]), np.zeros(3))
    uniform = hull_poses(cube, np.zeros(3), np.zeros(3))

    def bottom(poses):
        return next(p for p in poses if p.down @ [0, 0, -1] > 0.999)

    assert abs(bottom(shifted).tip_angle - np.arctan(0.1)) < 1e-6
    assert abs(bottom(uniform).tip_angle - np.pi / 4) < 1e-6


def test_resting_support_measures_from_the_lowest_band_only():
    # A 4 × 2 cm rectangle at z = 0 under a point 5 cm up: the point is not support.
    points = np.array([[0, 0, 0], [0.04, 0, 0], [0, 0.02, 0], [0.04, 0.02, 0],
                       [0.5, 0.5, 0.05]], dtype=float)
    hull, distances, height = resting_support(points, np.array([0.01, 0.01, 0.01]), 1e-4)
    assert hull is not None and len(hull.points) == 4
    assert abs(distances.min() - 0.01) < 1e-9 and abs(height - 0.01) < 1e-9
    # A centre of mass outside the support: a negative distance.
    _, distances, _ = resting_support(points, np.array([0.05, 0.01, 0.01]), 1e-4)
    assert distances.min() < 0
    # Points on a line span no area.
    line = np.array([[0, 0, 0], [0.01, 0, 0], [0.02, 0, 0], [0, 0, 0.03]], dtype=float)
    assert resting_support(line, np.zeros(3), 1e-4)[0] is None
