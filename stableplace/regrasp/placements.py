"""Placement types for regrasping, in the object frame, from the predictor or an oracle.

A :class:`PlacementType` is one pose (R, t) of the object resting on the table; every yaw
about world z and every xy shift of it is the same type (DESIGN §1). Its object-frame
gravity direction ``down`` = Rᵀ·(0, 0, −1) names it.

Object frame: the frame in which the observation pose (R_in, t_in) is given. A real robot
that knows nothing but the cloud passes R_in = I, t_in = 0, and the object frame is then the
world frame at the moment of observation; in simulation it is the mesh's frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stableplace.geometry.rotations import angle_between, gravity_direction
from stableplace.predict import Prediction, placed_object_pose


@dataclass(frozen=True)
class PlacementType:
    id: int
    rotation: np.ndarray      # object → world, resting on z = 0
    height: float             # z of the object origin when resting
    score: float

    @property
    def down(self) -> np.ndarray:
        return gravity_direction(self.rotation)

    def to_dict(self) -> dict:
        return {"id": self.id, "score": round(self.score, 6),
                "down": np.round(self.down, 6).tolist(),
                "rotation": np.round(self.rotation, 8).tolist(), "height": round(self.height, 6)}


def predicted_types(prediction: Prediction, rotation_in: np.ndarray, position_in: np.ndarray
                    ) -> list[PlacementType]:
    """The best-scored placement of every predicted type (the paper's choice, Sec. V-B)."""
    best: dict[int, PlacementType] = {}
    for placement in prediction.placements:      # sorted by decreasing score
        if placement.type in best:
            continue
        rotation, position = placed_object_pose(placement, prediction.centroid,
                                                rotation_in, position_in)
        best[placement.type] = PlacementType(placement.type, rotation, float(position[2]),
                                             float(placement.score))
    return [best[key] for key in sorted(best)]


def oracle_types(obj, min_probability: float = 0.02) -> list[PlacementType]:
    """Types from the true mesh (quasi-static stable poses of the hull with the mesh's centre
    of mass, trimesh): for comparison and debugging, never for the experiments."""
    import trimesh
    transforms, probabilities = trimesh.poses.compute_stable_poses(
        obj.hull, center_mass=obj.com, threshold=min_probability)
    return [PlacementType(index, t[:3, :3], float(t[2, 3]), float(p))
            for index, (t, p) in enumerate(zip(transforms, probabilities))]


def closest_type(types: list[PlacementType], rotation: np.ndarray) -> tuple[int, float]:
    """(type id, angle in radians) of the type whose gravity direction is nearest to that of
    an object rotation."""
    down = gravity_direction(rotation)
    angles = [float(angle_between(down, t.down)) for t in types]
    best = int(np.argmin(angles))
    return types[best].id, angles[best]


def flip_type(types: list[PlacementType], rotation: np.ndarray) -> PlacementType:
    """The type whose gravity direction is farthest from that of ``rotation``."""
    down = gravity_direction(rotation)
    return max(types, key=lambda t: float(angle_between(down, t.down)))
