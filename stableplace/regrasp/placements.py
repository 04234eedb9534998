"""Placement types for regrasping, in the object frame, from the predictor or an oracle.

A :class:`PlacementType` is one pose (R, t) of the object resting on the table; every yaw
about world z and every xy shift of it is the same type (docs/concepts.md). Its object-frame
gravity direction ``down`` = Rᵀ·(0, 0, −1) names it; a predicted type whose clusters the
cloud shows to be one shape turned (a pin's rolls) also lists the others' directions
(``symmetric``): the part rests alike in any of them. When the cloud is a body of
revolution its axis (object frame) comes along (``axis``): then every direction at the
same angle to it is the type as well, the rolls of a pin the predictor never proposed
included.

Object frame: the frame in which the observation pose (R_in, t_in) is given. A real robot
that knows nothing but the cloud passes R_in = I, t_in = 0, and the object frame is then the
world frame at the moment of observation; in simulation it is the mesh's frame.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from stableplace.geometry.pose import Pose
from stableplace.geometry.rotations import angle_between, gravity_direction
from stableplace.predict import Prediction


@dataclass(frozen=True)
class PlacementType:
    id: int
    rotation: np.ndarray      # object → world, resting on z = 0
    height: float             # z of the object origin when resting
    score: float
    symmetric: tuple = ()     # object-frame gravity directions of its symmetric copies
    axis: np.ndarray | None = None   # object-frame axis of revolution of the part, if any
    #: A placement D doubts (a rescued hull face): a plan may pass through it, it is never
    #: a flip goal (:func:`flip_type`).
    bridge: bool = False

    @property
    def down(self) -> np.ndarray:
        return gravity_direction(self.rotation)

    def angle_to(self, down: np.ndarray) -> float:
        """Angle (radians) from an object-frame gravity direction to this type: to the
        nearest of its directions, or, for a body of revolution, to the nearest direction
        the part turned about its axis gives (the difference of the angles to the axis)."""
        nearest = min(float(angle_between(down, d)) for d in (self.down, *self.symmetric))
        if self.axis is None:
            return nearest
        about_axis = abs(float(angle_between(down, self.axis))
                         - float(angle_between(self.down, self.axis)))
        return min(nearest, about_axis)

    def to_dict(self) -> dict:
        return {"id": self.id, "score": round(self.score, 6),
                "down": np.round(self.down, 6).tolist(),
                "symmetric": [np.round(d, 6).tolist() for d in self.symmetric],
                "axis": None if self.axis is None else np.round(self.axis, 6).tolist(),
                "rotation": np.round(self.rotation, 8).tolist(), "height": round(self.height, 6),
                "bridge": self.bridge}


def roll_variants(placement_type: PlacementType, points: np.ndarray, count: int,
                  min_tilt_deg: float = 20.0) -> list[tuple[np.ndarray, float]]:
    """(rotation, height) of a placement turned about the part's axis of revolution by
    ``count`` evenly spaced angles, the placement itself first; only itself for a part
    without an axis, or when it stands on an end (within ``min_tilt_deg`` of the axis:
    there a roll is a yaw).

    A body of revolution lying on its side rests alike at every roll, but the hand meets
    other grasps at each: on a collar test part the predicted roll shared no grasp with
    one of its flat faces, rolls 30–60° further shared 24–39. A part the axis test takes
    for one but that has flats (a hex locknut) does not rest at every roll: each turned
    pose rolls on downhill to the nearest rest of the cloud's centre of mass
    (:func:`settle_roll`), and rolls that end within 5° of an earlier one are dropped.
    The height puts the turned cloud's lowest point (``points``: the object-frame
    cloud) where the placement's own lowest point is. (The turn is about the axis
    direction through the object origin; a node puts the cloud's centroid at its xy, so
    where that line passes does not matter.)
    """
    from stableplace.regrasp.support import com_estimate
    own = [(placement_type.rotation, placement_type.height)]
    axis = placement_type.axis
    if axis is None or count < 2:
        return own
    tilt = np.rad2deg(float(angle_between(placement_type.down, axis)))
    if min(tilt, 180.0 - tilt) < min_tilt_deg:
        return own
    points = np.asarray(points, dtype=float)
    axis = axis / np.linalg.norm(axis)
    com = com_estimate(points)

    def lowest(rotation: np.ndarray) -> float:
        return float(np.min(points @ rotation.T, axis=0)[2])

    out, angles = list(own), [0.0]
    for k in range(1, count):
        angle = settle_roll(placement_type.rotation, axis, points, com, 2 * np.pi * k / count)
        gaps = np.abs((np.asarray(angles) - angle + np.pi) % (2 * np.pi) - np.pi)
        if np.min(gaps) < np.deg2rad(5.0):
            continue
        angles.append(angle)
        rotation = placement_type.rotation @ _about(axis, angle)
        out.append((rotation, placement_type.height + lowest(placement_type.rotation)
                    - lowest(rotation)))
    return out


def _about(axis: np.ndarray, angle: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation
    return Rotation.from_rotvec(axis * angle).as_matrix()


def settle_roll(rotation: np.ndarray, axis: np.ndarray, points: np.ndarray, com: np.ndarray,
                angle: float, step_deg: float = 2.5, reach_deg: float = 45.0,
                tolerance: float = 5e-5) -> float:
    """The roll about ``axis`` (object frame, unit) at which a part released at ``angle``
    comes to rest: downhill, in ``step_deg`` steps (at most ``reach_deg``), in the height
    of the centre of mass ``com`` above the cloud's lowest point, to the nearest minimum;
    kept only if that lowers the centre of mass by more than ``tolerance`` metres, else
    the roll stays. Every downhill step counts, however small: on an edge the height is
    at a maximum and flat to first order. A hexagonal prism turned onto an edge rolls 30°
    onto a face; a polygonal ring rolls onto its nearest facet (a few degrees); the
    sampling of a round cloud stays below the tolerance and keeps its roll.
    """
    step = np.deg2rad(step_deg)
    heights: dict[float, float] = {}     # the first step downhill was already measured

    def height(a: float) -> float:
        if a not in heights:
            turned = np.asarray(rotation) @ _about(axis, a)
            heights[a] = float((turned @ com)[2] - np.min(points @ turned.T, axis=0)[2])
        return heights[a]

    start = height(angle)
    direction = -1.0 if height(angle - step) < height(angle + step) else 1.0
    here, rolled = start, angle
    for _ in range(int(round(reach_deg / step_deg))):
        ahead = height(rolled + direction * step)
        if ahead >= here:
            break
        here, rolled = ahead, rolled + direction * step
    return float((rolled if start - here > tolerance else angle) % (2 * np.pi))


#: A predicted type, and a place target at execution, is turned onto the nearest resting
#: face of the cloud's hull within this angle (:func:`snap_to_faces`, :func:`turn_onto_face`).
SNAP_DEG = 8.0


def predicted_types(prediction: Prediction, pose_in: Pose) -> list[PlacementType]:
    """The best-scored placement of every predicted type (the paper's choice, Sec. V-B),
    with the directions of the type's other clusters as its symmetric copies and the
    cloud's axis of revolution, if any, turned into the object frame."""
    axis = None if prediction.axis is None else \
        pose_in.rotation.T @ prediction.axis.direction
    best: dict[int, PlacementType] = {}
    copies: dict[int, dict[int, np.ndarray]] = {}
    for placement in prediction.placements:      # sorted by decreasing score
        placed = placement.object_pose(pose_in)
        rotation, position = placed.rotation, placed.translation
        if placement.type not in best:
            best[placement.type] = PlacementType(placement.type, rotation,
                                                 float(position[2]), float(placement.score))
            copies[placement.type] = {placement.cluster: best[placement.type].down}
        else:
            copies[placement.type].setdefault(placement.cluster, gravity_direction(rotation))
    return [replace(best[key], symmetric=tuple(list(copies[key].values())[1:]), axis=axis)
            for key in sorted(best)]


def snap_to_faces(types: list[PlacementType], points: np.ndarray, max_deg: float = SNAP_DEG,
                  merge_deg: float = 5.0, drop_unsupported: bool = True
                  ) -> list[PlacementType]:
    """Turn each type onto the nearest resting face of the cloud's convex hull, and merge
    types that land on the same face (the best score stays).

    Why: the predictor's orientations are a few degrees off the faces (R's error; e.g.
    3.3° for a T-nut on its long side), harmless for a placement dropped by a person but
    not for a robot that places a part on a 4.6 mm face whose centre of mass is 3° from
    tipping. The faces come from the *cloud* (object frame), never the mesh: quasi-static
    stable poses of its hull (trimesh) with the hull's solid centroid as centre of mass
    (:func:`stableplace.regrasp.support.com_estimate`). A type with no face within
    ``max_deg`` keeps its predicted rotation (round parts: the hull of a cloud of a curved
    surface has thin facets on which trimesh finds no stable pose). With
    ``drop_unsupported``, a type is dropped when the cloud's centre of mass estimate lies
    outside its support (:mod:`stableplace.regrasp.support`): the part cannot rest so,
    e.g. a T-nut propped 14° up on an edge, and the robot must not try to put it down so
    (unless that would drop every type).
    """
    from stableplace.regrasp.support import com_estimate, support_of
    points = np.asarray(points, dtype=float)
    com = com_estimate(points)
    faces = resting_faces(points, com)
    snapped: list[PlacementType] = []
    unsupported: list[PlacementType] = []
    for placement_type in sorted(types, key=lambda t: -t.score):
        rotation = turn_onto_face(placement_type.rotation, faces, max_deg)
        down = gravity_direction(rotation)
        if any(kept.angle_to(down) <= np.deg2rad(merge_deg) for kept in snapped):
            continue
        height = -float(np.min(np.asarray(points) @ rotation.T, axis=0)[2])
        turned = replace(placement_type, rotation=rotation, height=height)
        if drop_unsupported and support_of(points, com, rotation).margin <= 0.0:
            unsupported.append(turned)
            continue
        snapped.append(turned)
    # Where the estimate rejects every type, it is the estimate that is off (a hollow
    # part whose solid hull centroid is not its centre of mass): keep them all.
    kept = snapped or unsupported
    return sorted(kept, key=lambda t: t.id)


def resting_faces(points: np.ndarray, com: np.ndarray) -> np.ndarray:
    """(F, 3) object-frame gravity directions of the quasi-static stable poses of the
    cloud's convex hull with centre of mass ``com`` (trimesh)."""
    return hull_rests(points, com)[0]


def hull_rests(points: np.ndarray, com: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((F, 3) object-frame gravity directions, (F,) probabilities) of the quasi-static
    stable poses of the cloud's convex hull with centre of mass ``com`` (trimesh; the
    probabilities sum to 1 over the hull's stable poses)."""
    import trimesh
    hull = trimesh.convex.convex_hull(np.asarray(points, dtype=float))
    transforms, probabilities = trimesh.poses.compute_stable_poses(hull, center_mass=com,
                                                                  threshold=0.0)
    if not len(transforms):
        return np.zeros((0, 3)), np.zeros(0)
    return (np.array([gravity_direction(t[:3, :3]) for t in transforms]),
            np.asarray(probabilities, dtype=float))


def hull_bridges(types: list[PlacementType], points: np.ndarray, tolerance_deg: float,
                 min_probability: float = 0.02) -> list[PlacementType]:
    """Bridge types from the cloud itself: the stable poses of its convex hull
    (:func:`hull_rests`, the hull's solid centroid as centre of mass) that no type of
    ``types`` lies within ``tolerance_deg`` of, with a quasi-static probability of at
    least ``min_probability`` (most probable first; each one's score), as new types
    (ids after the largest of ``types``) that a plan may pass through but never aims at.

    Why: the predictor can leave out a narrow rest that a flip needs as its
    intermediate placement. The demo T-nut lying on its flange shares stage 1–2 grasps
    with its two long sides only (its 4.8 mm flange leaves the fingertips no room for a
    grasp steep enough both lying and standing on an end), and the prediction of some
    observations keeps neither side (docs/regrasp.md, "Bridges from the cloud's hull").
    ``points``: the object-frame cloud; the rotations are object → world, the smallest
    turn from the identity (from a half turn about x for a face that points up), the
    heights put the cloud's lowest point on the table."""
    from stableplace.regrasp.support import com_estimate
    points = np.asarray(points, dtype=float)
    directions, probabilities = hull_rests(points, com_estimate(points))
    tolerance = np.deg2rad(tolerance_deg)
    axis = types[0].axis if types else None
    next_id = max((t.id for t in types), default=-1) + 1
    bridges: list[PlacementType] = []
    for k in np.argsort(-probabilities, kind="stable"):
        if probabilities[k] < min_probability:
            break
        if any(t.angle_to(directions[k]) <= tolerance for t in [*types, *bridges]):
            continue
        # From upside down where the face points up: the turn from the identity would
        # be a half turn about no defined axis.
        start = np.diag([1.0, -1.0, -1.0]) if directions[k][2] > 0 else np.eye(3)
        rotation = _turn_down_to(start, directions[k])
        height = -float(np.min(points @ rotation.T, axis=0)[2])
        bridges.append(PlacementType(next_id + len(bridges), rotation, height,
                                     float(probabilities[k]), axis=axis, bridge=True))
    return bridges


def turn_onto_face(rotation: np.ndarray, faces: np.ndarray, max_deg: float) -> np.ndarray:
    """``rotation`` turned (smallest world rotation) so that its gravity direction is the
    nearest of ``faces``, if one lies within ``max_deg``; else unchanged."""
    if not len(faces):
        return rotation
    angles = np.arccos(np.clip(faces @ gravity_direction(rotation), -1.0, 1.0))
    best = int(np.argmin(angles))
    return _turn_down_to(rotation, faces[best]) if angles[best] <= np.deg2rad(max_deg) \
        else rotation


def _turn_down_to(rotation: np.ndarray, down: np.ndarray) -> np.ndarray:
    """The rotation nearest to ``rotation`` whose gravity direction is ``down`` (object
    frame): ``rotation`` followed by the smallest world rotation taking R·down to −z."""
    current = rotation @ down
    target = np.array([0.0, 0.0, -1.0])
    axis = np.cross(current, target)
    sine, cosine = np.linalg.norm(axis), float(current @ target)
    if sine < 1e-12:
        return rotation
    axis /= sine
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    turn = np.eye(3) + sine * k + (1 - cosine) * (k @ k)
    return turn @ rotation


#: Mesh surface samples the axis of a body of revolution is searched on (oracle types).
ORACLE_AXIS_SAMPLES = 6000


def oracle_types(obj, min_probability: float = 0.02, axis_merge_deg: float = 10.0
                 ) -> list[PlacementType]:
    """Types from the true mesh (quasi-static stable poses of the hull with the mesh's centre
    of mass, trimesh): for comparison and debugging, never for the experiments.

    Like the predicted types, a body of revolution (its axis found on surface samples of
    the mesh, :func:`stableplace.geometry.revolution.revolution_axis`) gets its axis, and
    poses at the same angle to it (within ``axis_merge_deg``: the facets of a polygonal
    cylinder, its rolls) are one type; otherwise a pin would have as many types as its
    side has facets, and its flip goal would be its own roll.
    """
    import trimesh

    from stableplace.geometry.revolution import revolution_axis
    # The threshold applies to the merged types: each facet of a round side alone is
    # below it.
    transforms, probabilities = trimesh.poses.compute_stable_poses(
        obj.hull, center_mass=obj.com, threshold=0.0)
    types = [PlacementType(index, t[:3, :3], float(t[2, 3]), float(p))
             for index, (t, p) in enumerate(zip(transforms, probabilities))]
    # Dense samples: PCA normals need neighbourhoods within one wall, and a thin-walled
    # bush's walls are a few mm apart (with 2000 points its axis went unfound and its
    # round side stayed split into facets, each below the threshold).
    samples, _ = trimesh.sample.sample_surface(obj.mesh, ORACLE_AXIS_SAMPLES, seed=0)
    found = revolution_axis(np.asarray(samples), np.random.default_rng(0),
                            max_points=ORACLE_AXIS_SAMPLES)
    if found is not None and axis_merge_deg > 0:
        types = merge_by_axis(types, found.direction, np.deg2rad(axis_merge_deg))
    kept = sorted((t for t in types if t.score >= min_probability), key=lambda t: -t.score)
    return [replace(t, id=index) for index, t in enumerate(kept)]


def merge_by_axis(types: list[PlacementType], axis: np.ndarray, tolerance: float
                  ) -> list[PlacementType]:
    """Types (by decreasing score) whose gravity directions make the same angle with the
    object-frame ``axis`` (within ``tolerance``, radians) become one: the best keeps its
    pose, takes the others' directions as symmetric copies, the summed score, the axis."""
    groups: list[list[PlacementType]] = []
    for placement_type in sorted(types, key=lambda t: -t.score):
        angle = float(angle_between(placement_type.down, axis))
        for group in groups:
            if abs(float(angle_between(group[0].down, axis)) - angle) <= tolerance:
                group.append(placement_type)
                break
        else:
            groups.append([placement_type])
    return [replace(group[0], id=index, score=float(sum(t.score for t in group)),
                    symmetric=tuple(t.down for t in group[1:]), axis=np.asarray(axis, float))
            for index, group in enumerate(groups)]


def closest_type(types: list[PlacementType], rotation: np.ndarray) -> tuple[int, float]:
    """(type id, angle in radians) of the type whose gravity direction is nearest to that of
    an object rotation."""
    down = gravity_direction(rotation)
    angles = [t.angle_to(down) for t in types]
    best = int(np.argmin(angles))
    return types[best].id, angles[best]


def flip_type(types: list[PlacementType], rotation: np.ndarray) -> PlacementType:
    """The type whose gravity directions are farthest from that of ``rotation``, among
    those that are not bridges (all of them when every one is)."""
    down = gravity_direction(rotation)
    goals = [t for t in types if not t.bridge] or types
    return max(goals, key=lambda t: t.angle_to(down))
