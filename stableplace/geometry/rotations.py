"""Rotations and poses as NumPy arrays.

Conventions used throughout stableplace:

* quaternions are ``(x, y, z, w)``, the order of PyBullet and ``scipy.spatial.transform``;
* a pose is ``(R, t)`` or a 4×4 matrix mapping the object frame to the world;
* the world's z axis points up and gravity is −z.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

DOWN = np.array([0.0, 0.0, -1.0])


def random_rotations(count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` rotation matrices drawn uniformly (Haar measure) on SO(3), shape (count, 3, 3)."""
    quats = rng.standard_normal((count, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    return Rotation.from_quat(quats).as_matrix()


def quat_to_matrix(quat) -> np.ndarray:
    """(…, 4) xyzw quaternions to (…, 3, 3) matrices."""
    return Rotation.from_quat(np.asarray(quat, dtype=float)).as_matrix()


def matrix_to_quat(matrix) -> np.ndarray:
    """(…, 3, 3) matrices to (…, 4) xyzw quaternions with w ≥ 0, so that equal rotations store equally."""
    quat = Rotation.from_matrix(np.asarray(matrix, dtype=float)).as_quat()
    return np.where(quat[..., 3:4] < 0, -quat, quat)


def pose_matrix(rotation, translation) -> np.ndarray:
    """4×4 homogeneous matrix from a 3×3 rotation and a translation."""
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = translation
    return pose


def geodesic_distance(r1, r2) -> np.ndarray:
    """Angle in radians of ``r1 · r2ᵀ`` (paper Eq. 1), broadcasting over leading axes."""
    r1 = np.asarray(r1, dtype=float)
    r2 = np.asarray(r2, dtype=float)
    trace = np.einsum("...ij,...ij->...", r1, r2)
    return np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0))


def gravity_direction(rotation) -> np.ndarray:
    """Object-frame direction of gravity, u = Rᵀ·(0, 0, −1), for (…, 3, 3) rotations.

    Two placements differing only by a yaw about world z and an xy shift have the same u;
    it therefore names a placement type (docs/concepts.md).
    """
    rotation = np.asarray(rotation, dtype=float)
    return np.einsum("...ji,j->...i", rotation, DOWN)


def angle_between(u1, u2) -> np.ndarray:
    """Angle in radians between unit vectors, broadcasting over leading axes.

    For gravity directions this equals min over yaw θ of d_geo(Rz(θ)·R1, R2) (docs/concepts.md).
    """
    dot = np.sum(np.asarray(u1, dtype=float) * np.asarray(u2, dtype=float), axis=-1)
    return np.arccos(np.clip(dot, -1.0, 1.0))


def shortest_arc(a, b) -> np.ndarray:
    """Rotation matrix of least angle taking unit vector ``a`` to unit vector ``b``."""
    a = np.asarray(a, dtype=float) / np.linalg.norm(a)
    b = np.asarray(b, dtype=float) / np.linalg.norm(b)
    axis = np.cross(a, b)
    sin = np.linalg.norm(axis)
    cos = float(np.dot(a, b))
    if sin < 1e-12:
        if cos > 0:
            return np.eye(3)
        # Antiparallel: any axis perpendicular to a gives the half turn.
        helper = np.eye(3)[np.argmin(np.abs(a))]
        axis = np.cross(a, helper)
        return Rotation.from_rotvec(np.pi * axis / np.linalg.norm(axis)).as_matrix()
    return Rotation.from_rotvec(axis / sin * np.arctan2(sin, cos)).as_matrix()


def rotation_about_z(angle: float) -> np.ndarray:
    """Rotation about world z by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def placement_rotation(down: np.ndarray, yaw: float = 0.0) -> np.ndarray:
    """A rotation whose gravity direction is ``down`` (object frame), then a yaw about world z."""
    return rotation_about_z(yaw) @ shortest_arc(down, DOWN)
