"""Axis of revolution of a cloud (geometry.revolution): analytic shapes, a naive twin."""

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from stableplace.geometry.pointcloud import estimate_normals
from stableplace.geometry.revolution import (axis_residuals, fit_axis_to_lines, normal_lines,
                                             revolution_axis)


def _seen_from_above(mesh: trimesh.Trimesh, rotation: np.ndarray, shift, count: int = 4000,
                     seed: int = 0) -> np.ndarray:
    """Surface points of the turned, shifted mesh whose normals face up or sideways: what
    cameras around and above a part on a table see (the underside stays hidden)."""
    points, faces = trimesh.sample.sample_surface(mesh, count, seed=seed)
    normals = mesh.face_normals[faces] @ rotation.T
    points = points @ rotation.T + shift
    return points[normals[:, 2] > -0.2]


def _stepped_pin() -> trimesh.Trimesh:
    """A rivet-like body of revolution: a head (r 6 mm) on a shank (r 3 mm), along z."""
    head = trimesh.creation.cylinder(radius=0.006, height=0.004, sections=64)
    head.apply_translation([0, 0, 0.018])
    shank = trimesh.creation.cylinder(radius=0.003, height=0.036, sections=64)
    return trimesh.util.concatenate([head, shank])


def _angle_deg(a, b) -> float:
    return float(np.degrees(np.arccos(min(1.0, abs(float(np.dot(a, b)))))))


@pytest.mark.parametrize("mesh", [trimesh.creation.cylinder(radius=0.004, height=0.03,
                                                            sections=64), _stepped_pin()],
                         ids=["pin", "rivet"])
def test_a_half_seen_body_of_revolution_has_its_axis_found(mesh):
    rotation = Rotation.from_euler("xyz", [85, 10, 30], degrees=True).as_matrix()
    shift = np.array([0.2, -0.1, 0.004])
    points = _seen_from_above(mesh, rotation, shift)
    axis = revolution_axis(points, np.random.default_rng(0))
    assert axis is not None
    assert _angle_deg(axis.direction, rotation[:, 2]) < 2.0
    # The fitted point lies on the true axis (through ``shift`` along rotation z), although
    # the visible half's centroid does not.
    offset = axis.point - shift
    assert np.linalg.norm(offset - (offset @ rotation[:, 2]) * rotation[:, 2]) < 3e-4


@pytest.mark.parametrize("mesh", [trimesh.creation.box((0.02, 0.02, 0.01)),
                                  trimesh.creation.cylinder(radius=0.01, height=0.01,
                                                            sections=6),
                                  trimesh.creation.box((0.06, 0.02, 0.01))],
                         ids=["square_nut", "hex_prism", "bar"])
def test_prisms_are_not_bodies_of_revolution(mesh):
    rotation = Rotation.from_euler("xyz", [5, 80, 20], degrees=True).as_matrix()
    points = _seen_from_above(mesh, rotation, np.zeros(3))
    assert revolution_axis(points, np.random.default_rng(0)) is None


def test_the_closed_form_axis_agrees_with_a_search_over_directions():
    """Naive twin of fit_axis_to_lines: every direction of a fine sphere grid, each with
    its best moment by least squares; the best grid direction lies within the grid's
    spacing of the closed form's."""
    rng = np.random.default_rng(1)
    rotation = Rotation.from_euler("xyz", [60, 25, 10], degrees=True).as_matrix()
    points = _seen_from_above(_stepped_pin(), rotation, np.zeros(3), count=1500) / 0.04
    points += rng.normal(0.0, 0.003, points.shape)
    lines = normal_lines(points, estimate_normals(points))
    direction, moment = fit_axis_to_lines(lines)
    count = 20000
    k = np.arange(count) + 0.5
    polar, azimuth = np.arccos(1 - 2 * k / count), np.pi * (1 + 5 ** 0.5) * k
    grid = np.stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar),
                     np.cos(polar)], axis=1)
    costs = []
    for a in grid:
        # Minimise |L[:, 3:] m + L[:, :3] a|² over m, with m ⊥ a.
        basis = np.linalg.svd(a[None])[2][1:]                     # (2, 3) ⊥ a
        coefficients = np.linalg.lstsq(lines[:, 3:] @ basis.T, -lines[:, :3] @ a,
                                       rcond=None)[0]
        costs.append(np.sum((lines[:, :3] @ a + lines[:, 3:] @ basis.T @ coefficients) ** 2))
    best = grid[int(np.argmin(costs))]
    assert _angle_deg(best, direction) < 2.0
    closed_cost = np.sum(axis_residuals(lines, direction, moment) ** 2)
    assert closed_cost <= min(costs) * 1.0001


def test_residuals_vanish_for_lines_that_meet_the_axis():
    rng = np.random.default_rng(2)
    direction = np.array([0.0, 0.6, 0.8])
    through = np.array([0.1, -0.2, 0.3])
    moment = np.cross(through, direction)
    feet = through + rng.normal(size=(50, 1)) * direction          # points on the axis
    others = rng.normal(size=(50, 3))
    lines = normal_lines(others, (feet - others) / np.linalg.norm(feet - others, axis=1,
                                                                  keepdims=True))
    assert np.max(axis_residuals(lines, direction, moment)) < 1e-12
    assert np.max(axis_residuals(lines, direction, moment + [0.05, 0, 0])) > 1e-3


def test_tiny_or_degenerate_clouds_have_no_axis():
    rng = np.random.default_rng(3)
    assert revolution_axis(rng.normal(size=(10, 3)), rng) is None
    assert revolution_axis(np.zeros((100, 3)), rng) is None
