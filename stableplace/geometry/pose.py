"""Rigid poses: one value type for a rotation and a translation.

A :class:`Pose` maps points of a child frame into a parent frame, ``p ↦ R·p + t``. Poses
compose like the 4×4 matrices they stand for (``a @ b`` applies ``b`` first), and they are
what the layers hand each other where a ``(rotation, position)`` pair used to travel.
Quaternions are ``(x, y, z, w)``, PyBullet's and SciPy's order.

>>> import numpy as np
>>> turn = Pose.from_rotvec([0.0, 0.0, np.pi / 2], [1.0, 0.0, 0.0])
>>> np.round(turn.apply([1.0, 0.0, 0.0]), 6).tolist()
[1.0, 1.0, 0.0]
>>> np.allclose((turn @ turn.inverse()).matrix, np.eye(4))
True
>>> Pose.from_dict(turn.to_dict()) == turn
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation


@dataclass(frozen=True, eq=False)
class Pose:
    """``rotation`` (3, 3) and ``translation`` (3,), float64, copied on construction."""

    rotation: np.ndarray
    translation: np.ndarray

    def __post_init__(self):
        rotation = np.array(self.rotation, dtype=float).reshape(3, 3)
        translation = np.array(self.translation, dtype=float).reshape(3)
        rotation.flags.writeable = translation.flags.writeable = False
        object.__setattr__(self, "rotation", rotation)
        object.__setattr__(self, "translation", translation)

    @classmethod
    def identity(cls) -> Pose:
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_matrix(cls, matrix) -> Pose:
        """From a 4×4 homogeneous transform (its last row is not checked)."""
        matrix = np.asarray(matrix, dtype=float).reshape(4, 4)
        return cls(matrix[:3, :3], matrix[:3, 3])

    @classmethod
    def from_quaternion(cls, xyzw, translation) -> Pose:
        return cls(Rotation.from_quat(xyzw).as_matrix(), translation)

    @classmethod
    def from_rotvec(cls, rotvec, translation=(0.0, 0.0, 0.0)) -> Pose:
        return cls(Rotation.from_rotvec(rotvec).as_matrix(), translation)

    @classmethod
    def from_dict(cls, data: dict) -> Pose:
        """Inverse of :meth:`to_dict`; also takes ``{"matrix": 4×4}``."""
        if "matrix" in data:
            return cls.from_matrix(data["matrix"])
        return cls.from_quaternion(data["quaternion_xyzw"], data["translation"])

    @property
    def matrix(self) -> np.ndarray:
        """(4, 4) homogeneous transform."""
        out = np.eye(4)
        out[:3, :3] = self.rotation
        out[:3, 3] = self.translation
        return out

    @property
    def quaternion_xyzw(self) -> np.ndarray:
        """(4,) unit quaternion with w ≥ 0."""
        quat = Rotation.from_matrix(self.rotation).as_quat()
        return -quat if quat[3] < 0 else quat

    def __matmul__(self, other: Pose) -> Pose:
        """``self ∘ other``: the pose of ``other``'s child frame in ``self``'s parent."""
        return Pose(self.rotation @ other.rotation,
                    self.rotation @ other.translation + self.translation)

    def __eq__(self, other) -> bool:
        """Equal up to 1e-9 in every entry (poses come from floats)."""
        return isinstance(other, Pose) and bool(np.allclose(self.matrix, other.matrix,
                                                            rtol=0.0, atol=1e-9))

    def inverse(self) -> Pose:
        return Pose(self.rotation.T, -self.rotation.T @ self.translation)

    def apply(self, points) -> np.ndarray:
        """Points (..., 3) of the child frame in the parent frame."""
        return np.asarray(points, dtype=float) @ self.rotation.T + self.translation

    def to_local(self, points) -> np.ndarray:
        """Points (..., 3) of the parent frame in the child frame: ``(p − t) @ R``, the
        inverse of :meth:`apply` (e.g. a world-frame cloud into the object's frame)."""
        return (np.asarray(points, dtype=float) - self.translation) @ self.rotation

    def to_dict(self, digits: int = 9) -> dict:
        """JSON-able: ``quaternion_xyzw``, ``translation`` (metres) and the 4×4 ``matrix``."""
        return {"quaternion_xyzw": np.round(self.quaternion_xyzw, digits).tolist(),
                "translation": np.round(self.translation, digits).tolist(),
                "matrix": np.round(self.matrix, digits).tolist()}
