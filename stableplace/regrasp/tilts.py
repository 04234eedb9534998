"""Tilted releases: put the part down leaned on one edge of a placement and let it fall.

A part lying flat on its face can be grasped only from above, and turning it over takes
the hand from above to below: a flat part with two resting faces (a key, a washer-like
random object) has no intermediate placement to regrasp through, and no pick-and-place
flips it. Held leaned on an edge of the face it is to rest on, tilted by φ about that
edge, the same part offers the hand other grasps; let go there it turns about the edge
onto the face, as long as φ stays below the edge's tipping angle: the tilt at which its
centre of mass passes over the edge, atan(d / h), with d the distance of the centre of
mass's projection to the edge and h its height, both estimated from the cloud
(:mod:`stableplace.regrasp.support`).

The planner uses tilted poses of the *goal* type only (:class:`TiltConfig`): the part
falls onto the goal's face somewhere near the place, which is all a goal asks; in an
intermediate placement the next pick would need the pose it fell to. The fall is a
placement that "tips" by design: the executor measures it against the placement it
falls to, not the leaned pose (:attr:`stableplace.regrasp.graph.Node.settles_to`).
When no lean touching the table links the goal, the same leans are let go a little
above it (``TiltConfig.drop_heights``): a small part's touching lean puts the fingers
below the table's surface.

All poses are object frame → world (z up, table z = 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stableplace.geometry.stable_poses import resting_support
from stableplace.regrasp.support import SUPPORT_BAND, lean_rotation, support_of


@dataclass(frozen=True)
class TiltConfig:
    tilts_deg: tuple = (20.0, 35.0, 50.0, 65.0)     # leans tried per support edge
    #: A lean is kept only this far below the edge's estimated tipping angle: the cloud's
    #: centre of mass is an estimate, and a fall from near the balance point is slow and
    #: long enough for the opening fingers to drag the part.
    margin_deg: float = 12.0
    max_edges: int = 8                 # support edges, longest first, ...
    edge_spread_deg: float = 25.0      # ... whose normals differ at least this much
    #: Only placements whose own support tips at no less than this (estimated from the
    #: cloud) are fallen onto: the part lands with the energy of its fall, and a narrow
    #: face (a T-nut's long side) lets it roll on over its far edge.
    min_support_tip_deg: float = 15.0
    kept: int = 3                      # tilted poses that get nodes (the most useful)
    #: Heights (m) of the part's lowest point above the table at which it is let go
    #: when no lean touching the table links the goal: a small part's lean puts the
    #: hand below the table, and from a little higher it falls onto its edge and over
    #: onto the face all the same (`clamp-test-0000`, 70 × 17 × 8.6 mm). Tried one
    #: height at a time, the lowest first (:meth:`RegraspPlanner.plan`).
    drop_heights: tuple = (0.015, 0.03)


@dataclass(frozen=True)
class TiltedPose:
    rotation: np.ndarray               # object → world, leaned on the edge
    height: float                      # z of the object origin in that pose
    tilt: float                        # radians about the edge
    tip_angle: float                   # radians: the edge's estimated tipping angle
    axis: np.ndarray                   # world unit, along the edge: the fall is −tilt about it
    drop: float                        # m of its lowest point above the table (0: touching)

    def fall_clears_the_hand(self, grasp_poses: np.ndarray,
                             max_closing_deg: float = 35.0) -> np.ndarray:
        """(G,) mask of the grasps (TCP poses in the object frame) the part can fall out
        of when the fingers open: it turns about the edge, so the grasped region moves
        round it, perpendicular to the edge. That motion must run between the pads, not
        into one: the closing axis within ``max_closing_deg`` of the edge. (Whether it
        runs towards the palm or the fingertips did not tell the releases of the random
        objects that fell from those that stayed on the hand apart: both kinds fell.)"""
        poses = np.asarray(grasp_poses, float)
        if len(poses) == 0:
            return np.zeros(0, dtype=bool)
        closing = poses[:, :3, 1] @ self.rotation.T
        return np.abs(closing @ self.axis) >= np.cos(np.deg2rad(max_closing_deg))


def edge_tip_angles(rotation: np.ndarray, points: np.ndarray, com: np.ndarray,
                    band: float = SUPPORT_BAND):
    """Per edge of the support polygon of the cloud ``points`` (object frame) resting with
    ``rotation``: (length, outward xy normal, a point of the edge (xy), tipping angle in
    radians). The support is the convex hull of the points within ``band`` of the lowest."""
    world = np.asarray(points, float) @ np.asarray(rotation).T
    hull, distances, height = resting_support(world, np.asarray(rotation) @ com, band)
    if hull is None:
        return []
    edges = []
    for simplex, equation, inside in zip(hull.simplices, hull.equations, distances):
        a, b = hull.points[simplex]
        edges.append((float(np.linalg.norm(b - a)), equation[:2], a,
                      float(np.arctan2(inside, height))))
    return edges


def tilted_poses(rotation: np.ndarray, height: float, points: np.ndarray, com: np.ndarray,
                 config: TiltConfig | None = None, drop: float = 0.0) -> list[TiltedPose]:
    """Leaned poses of the placement (``rotation``, origin at ``height``) that fall back
    onto it when let go: on each of its longest support edges (normals at least
    ``edge_spread_deg`` apart), tilted by each of ``tilts_deg`` that stays ``margin_deg``
    below the edge's tipping angle, each lifted until its lowest point is ``drop`` above
    the table (0: touches it). None when the placement's own support is narrower than
    ``min_support_tip_deg``."""
    config = config or TiltConfig()
    rotation = np.asarray(rotation, float)
    points = np.asarray(points, float)
    if support_of(points, com, rotation).tip_angle < np.deg2rad(config.min_support_tip_deg):
        return []
    edges = sorted(edge_tip_angles(rotation, points, com), key=lambda e: -e[0])
    kept = []
    for edge in edges:
        if all(edge[1] @ other[1] < np.cos(np.deg2rad(config.edge_spread_deg))
               for other in kept):
            kept.append(edge)
        if len(kept) >= config.max_edges:
            break
    world = points @ rotation.T + np.array([0.0, 0.0, height])
    origin = np.array([0.0, 0.0, height])
    poses = []
    for _, normal, point, tip_angle in kept:
        pivot = np.array([point[0], point[1], world[:, 2].min()])
        outward = np.array([normal[0], normal[1], 0.0])
        for tilt in np.deg2rad(config.tilts_deg):
            if tilt > tip_angle - np.deg2rad(config.margin_deg):
                break
            # Raise the side away from the edge: the edge stays on the table.
            lean = lean_rotation(-outward, tilt)
            leaned = (world - pivot) @ lean.T + pivot
            moved_origin = lean @ (origin - pivot) + pivot
            axis = np.cross(-outward, [0.0, 0.0, 1.0])
            # Where the part overhangs its support, the overhang meets the table before
            # the edge does: it leans on that, further out, and falls back all the same.
            poses.append(TiltedPose(lean @ rotation,
                                    float(moved_origin[2] - leaned[:, 2].min()) + drop,
                                    float(tilt), tip_angle, axis / np.linalg.norm(axis),
                                    float(drop)))
    return poses
