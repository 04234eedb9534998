"""Static stability of a placement estimated from the observed cloud alone.

The planner never sees the mesh or the true centre of mass, so both are estimated from the
cloud: the support is the convex hull (in the table plane) of the cloud points within
``band`` of the lowest one, and the centre of mass is the centroid of the cloud's convex
hull taken as a uniform solid (less biased by where the camera saw the part densely than the
mean of the points). From them:

* ``margin``: distance from the centre of mass's projection to the nearest support edge
  (negative outside), metres;
* ``tip_angle``: atan(margin / height of the centre of mass), the tilt that tips the part
  over its nearest edge, radians. A T-nut on its long side: about 3°; lying flat: 40°+;
* ``edge_normal``: the outward world-xy normal of that nearest edge. Placing the part
  leaned slightly *towards* it (that edge touches first) makes it settle onto its face
  instead of rolling on over the edge (:meth:`stableplace.regrasp.execute.Executor._leaned`).

All poses are object frame → world (z up, table z = 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError, cKDTree

from stableplace.geometry.stable_poses import resting_support


#: Cloud points this close to the lowest one are the part's contact with the table.
SUPPORT_BAND = 0.0012


@dataclass(frozen=True)
class Support:
    margin: float
    tip_angle: float
    edge_normal: np.ndarray        # (3,) world, horizontal, unit
    width: float                   # smallest extent of the support polygon, metres

    def to_dict(self) -> dict:
        return {"margin_mm": round(1000 * self.margin, 2),
                "tip_angle_deg": round(float(np.rad2deg(self.tip_angle)), 2),
                "width_mm": round(1000 * self.width, 2)}


def com_estimate(points: np.ndarray) -> np.ndarray:
    """Centroid of the solid convex hull of an object-frame cloud (uniform density)."""
    try:
        hull = ConvexHull(points)
    except QhullError:
        return points.mean(axis=0)
    centre = points[hull.vertices].mean(axis=0)
    total, moment = 0.0, np.zeros(3)
    for simplex in hull.simplices:           # tetrahedra from an inner point to each facet
        a, b, c = points[simplex]
        volume = abs(np.dot(a - centre, np.cross(b - centre, c - centre))) / 6.0
        total += volume
        moment += volume * (a + b + c + centre) / 4.0
    return moment / total if total > 0 else centre


def support_of(points: np.ndarray, com: np.ndarray, rotation: np.ndarray,
               band: float = SUPPORT_BAND) -> Support:
    """Support polygon and tipping margin of the cloud ``points`` (object frame) placed
    with ``rotation`` (object → world); the xy position does not matter."""
    world = points @ np.asarray(rotation).T
    hull, distances, height = resting_support(world, np.asarray(rotation) @ com, band)
    if hull is None:
        return Support(0.0, 0.0, np.array([1.0, 0.0, 0.0]), 0.0)
    nearest = int(np.argmin(distances))
    margin = float(distances[nearest])
    normal = np.array([*hull.equations[nearest, :2], 0.0])
    xy = hull.points
    widths = [np.ptp(xy @ eq[:2]) for eq in hull.equations]
    return Support(margin, float(np.arctan2(margin, height)), normal, float(min(widths)))


def table_contact_points(points: np.ndarray, down: np.ndarray, band: float = SUPPORT_BAND,
                         spacing: float | None = None) -> np.ndarray:
    """Object-frame points on the face the part rests on in its observed placement.

    The cameras look from above, so the face on the table is never seen, and with it half
    of every antipodal pair across the part's thickness in the placements where that face
    stands upright (a key observed on its edge has no grasp across its width when lying
    flat). The table tells where that face is: the part touches the plane at its lowest
    points. This fills the convex hull (in the table plane) of the cloud points within
    ``band`` of the lowest, at the lowest level, on a grid at ``spacing`` (default: the
    cloud's median nearest-neighbour distance), but only under the part: a grid point is
    kept when some cloud point lies above it within two spacings (seen from above), so the
    bore of a ring standing on its end stays open. The points lie inside the cloud's
    convex hull, so they do not change the centre-of-mass estimate; they close the
    planning obstacle's convex pieces from below.

    Args:
        points: (N, 3) object-frame cloud.
        down: object-frame gravity direction of the observed placement.
    """
    down = np.asarray(down, dtype=float) / np.linalg.norm(down)
    helper = np.eye(3)[int(np.argmin(np.abs(down)))]
    e1 = np.cross(down, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(down, e1)
    depth = points @ down                     # larger = lower on the table
    low = points[depth >= depth.max() - band]
    if spacing is None:
        distances, _ = cKDTree(points).query(points, k=2)
        spacing = float(np.median(distances[:, 1]))
    uv = np.stack([low @ e1, low @ e2], axis=1)
    try:
        hull = ConvexHull(uv)
    except (QhullError, ValueError):
        return np.zeros((0, 3))
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    grid = np.stack(np.meshgrid(np.arange(lo[0], hi[0] + spacing, spacing),
                                np.arange(lo[1], hi[1] + spacing, spacing)), -1).reshape(-1, 2)
    inside = np.all(grid @ hull.equations[:, :2].T + hull.equations[:, 2] <= 1e-9, axis=1)
    grid = grid[inside]
    above, _ = cKDTree(np.stack([points @ e1, points @ e2], axis=1)).query(grid)
    grid = grid[above <= 2.0 * spacing]
    return grid[:, :1] * e1 + grid[:, 1:] * e2 + depth.max() * down


def lean_rotation(edge_normal: np.ndarray, angle: float) -> np.ndarray:
    """World rotation that raises the side of a placement towards ``edge_normal`` by
    ``angle`` (radians): the rotation about the horizontal axis z × n, negated."""
    axis = np.cross(edge_normal, [0.0, 0.0, 1.0])
    axis /= np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)
