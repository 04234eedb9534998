"""Is an observed cloud a body of revolution, and about which axis?

A part turned about its axis of revolution is the same part: every placement whose gravity
direction makes the same angle with that axis is the same placement up to a yaw. A
partial cloud hides half of such a part (a pin lying on the table shows its top), so the
placed-shape comparison of :mod:`stableplace.dataset.types` cannot see that a pin rolled
by 130° is the pin again; the axis can.

Test (line geometry): every surface normal of a body of revolution meets its axis. A line
through p with direction n and the axis (unit direction a, moment m = c × a) meet when
their reciprocal product (p × n)·a + n·m vanishes, which is linear in (a, m): the axis is
the least-squares solution over the cloud's normal lines, found in closed form (a 3 × 3
eigenproblem), and the residuals say how well the cloud fits one. A prism's flat sides
do not fit: the parallel normals of a flat face fill a slab that no line meets. The residual of a
normal line is its distance from the axis times the sine of the angle between them, in
metres; the cloud is a body of revolution when their median is below
:data:`REVOLUTION_RESIDUAL` × its extent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stableplace.geometry.pointcloud import estimate_normals

#: Median normal-line residual, as a share of the cloud's extent, below which a cloud is a
#: body of revolution. Chosen on 162 observed clouds of the training split (3 parts × 2
#: observations of each of the 27 categories): 76 of the 84 clouds of bodies of revolution
#: (pins, rivets, bushes, …; misses: flat washers seen from above, some thumb screws and
#: pulleys) lie below it, none of the 78 others (lowest: a split retaining ring, 0.0154).
REVOLUTION_RESIDUAL = 0.013
#: Share of the normal lines kept for the second fit (edges give the worst normals).
INLIER_SHARE = 0.8
#: Normal lines within this angle of the axis are parallel to it and meet it at infinity
#: whatever the shape (a flat face's normals meet any line along them): they do not count
#: as evidence, and at least MIN_EVIDENCE_SHARE of the lines must be left.
PARALLEL_DEG = 15.0
MIN_EVIDENCE_SHARE = 0.1


@dataclass(frozen=True)
class RevolutionAxis:
    """An axis of revolution of a cloud: a point on it, its unit direction, and the
    median residual (share of the cloud's extent) that made it one."""

    point: np.ndarray
    direction: np.ndarray
    residual: float

    def angle_to(self, down: np.ndarray) -> float:
        """Angle (radians) between a unit direction and the axis, in [0, π]."""
        return float(np.arccos(np.clip(np.dot(down, self.direction), -1.0, 1.0)))

    def to_dict(self) -> dict:
        return {"point": np.round(self.point, 8).tolist(),
                "direction": np.round(self.direction, 8).tolist(),
                "residual": round(self.residual, 6)}


def normal_lines(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(N, 6) Plücker coordinates (p × n, n) of the normal lines, arranged so that their
    dot product with (a, m) is the reciprocal product with the axis."""
    return np.concatenate([np.cross(points, normals), normals], axis=1)


def fit_axis_to_lines(lines: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit direction a and moment m (a · m = 0) of the line that best meets the given
    lines: minimise Σ (l_i · (a, m))² with |a| = 1. For fixed a the best m solves a 3 × 3
    linear system; what is left is the smallest eigenvector of a Schur complement. The
    unconstrained optimum may be a screw (a · m ≠ 0, e.g. a thread); its pitch is dropped."""
    matrix = lines.T @ lines
    top, cross, bottom = matrix[:3, :3], matrix[:3, 3:], matrix[3:, 3:]
    # pinv: when every normal is perpendicular to one direction (a plain cylinder) the
    # moment is undetermined along it, and any solution will do.
    to_moment = -np.linalg.pinv(bottom) @ cross.T
    schur = top + cross @ to_moment
    direction = np.linalg.eigh(schur)[1][:, 0]
    moment = to_moment @ direction
    moment -= np.dot(direction, moment) * direction
    return direction, moment


def axis_residuals(lines: np.ndarray, direction: np.ndarray, moment: np.ndarray) -> np.ndarray:
    """(N,) |reciprocal product| of each line with the axis (metres)."""
    return np.abs(lines @ np.concatenate([direction, moment]))


def revolution_axis(points: np.ndarray, rng: np.random.Generator, max_points: int = 2000,
                    threshold: float = REVOLUTION_RESIDUAL) -> RevolutionAxis | None:
    """The cloud's axis of revolution, or None when it is not a body of revolution.

    Two fits: all normal lines, then the :data:`INLIER_SHARE` that fit best (normals at
    edges and corners are poor). The measure is the median residual of *all* lines against
    the second fit, divided by the cloud's extent, over the lines not parallel to the axis
    (:data:`PARALLEL_DEG`: an axis along the normal of a big flat face "meets" all of that
    face's normals; without this, a hexagonal nut seen from above passed).
    """
    points = np.asarray(points, float)
    if len(points) < 32:
        return None
    if len(points) > max_points:
        points = points[rng.choice(len(points), max_points, replace=False)]
    centre = points.mean(axis=0)
    extent = float(np.max(np.ptp(points, axis=0)))
    if extent <= 0.0:
        return None
    local = (points - centre) / extent          # unit scale: a well-conditioned system
    normals = estimate_normals(local)
    lines = normal_lines(local, normals)
    direction, moment = fit_axis_to_lines(lines)
    residuals = axis_residuals(lines, direction, moment)
    inliers = residuals <= np.quantile(residuals, INLIER_SHARE)
    direction, moment = fit_axis_to_lines(lines[inliers])
    evidence = np.abs(normals @ direction) < np.cos(np.deg2rad(PARALLEL_DEG))
    if np.sum(evidence) < max(16, MIN_EVIDENCE_SHARE * len(lines)):
        return None
    residual = float(np.median(axis_residuals(lines[evidence], direction, moment)))
    if residual >= threshold:
        return None
    point = centre + extent * np.cross(direction, moment)
    return RevolutionAxis(point, direction, residual)
