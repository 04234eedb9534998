"""What the predictor returns: placements of the observed object and their types.

Every placement is a rigid motion of the *observed* configuration: a world point p of the
input goes to ``rotation @ (p − c) + position`` with c the input cloud's centroid, so the
cloud (and the object it shows) rests on the table z = 0 and keeps its centroid's xy.
:attr:`Placement.motion` is that motion as a world-frame :class:`Pose`; with the object's
pose at observation, :meth:`Placement.object_pose` is where the object rests.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stableplace.geometry.pose import Pose
from stableplace.geometry.revolution import RevolutionAxis

#: Paper Sec. III-C: placements scored above this by D are kept.
SCORE_THRESHOLD = 0.92


@dataclass
class Placement:
    rotation: np.ndarray     # (3, 3) about the input cloud's centroid
    position: np.ndarray     # (3,) where the centroid goes
    score: float             # s_D
    type: int                # −1 for placements below the threshold
    generated: np.ndarray = field(repr=False)  # G's rotation before refinement
    cluster: int = -1        # gravity-direction cluster; a type holds one or more
    origin: str = "generator"   # or "hull": a stable pose of the cloud's hull D scored
    #: (3,) the input cloud's centroid, which ``rotation`` turns about.
    centroid: np.ndarray | None = field(default=None, repr=False)

    @property
    def down(self) -> np.ndarray:
        """Gravity direction in the input cloud's frame."""
        return self.rotation.T @ np.array([0.0, 0.0, -1.0])

    @property
    def motion(self) -> Pose:
        """The world-frame motion that takes the observed object to this placement."""
        if self.centroid is None:
            raise ValueError("this placement was made without the input cloud's centroid")
        return Pose(self.rotation, self.position - self.rotation @ self.centroid)

    def object_pose(self, pose_in: Pose) -> Pose:
        """The object's pose in this placement, given its pose ``pose_in`` at observation:
        ``motion @ pose_in``, evaluated about the centroid."""
        if self.centroid is None:
            raise ValueError("this placement was made without the input cloud's centroid")
        rotation = np.asarray(self.rotation, dtype=float)
        return Pose(rotation @ pose_in.rotation,
                    rotation @ (pose_in.translation - self.centroid) + self.position)

    def to_dict(self) -> dict:
        return {"rotation": np.round(self.rotation, 8).tolist(),
                "position": np.round(self.position, 8).tolist(),
                "score": round(float(self.score), 6), "type": int(self.type),
                "origin": self.origin}


@dataclass
class Prediction:
    placements: list[Placement]          # kept placements, by decreasing score
    rejected: list[Placement]            # below the threshold or off the hull; best first
    centroid: np.ndarray
    timings: dict[str, float]
    input_points: np.ndarray | None = field(default=None, repr=False)  # the world-frame cloud
    #: The cloud's axis of revolution (input frame) when it is a body of revolution.
    axis: RevolutionAxis | None = None

    def types(self) -> list[dict]:
        """Per type: id, count, best score, gravity direction (input frame) of its best
        cluster, and ``downs``: one per gravity-direction cluster it holds (several when
        the cloud shows the placements are one shape turned, e.g. the rolls of a pin)."""
        out = []
        for type_id in sorted({p.type for p in self.placements}):
            members = [p for p in self.placements if p.type == type_id]
            downs = []
            for cluster in dict.fromkeys(p.cluster for p in members):   # best first
                down = np.mean([p.down for p in members if p.cluster == cluster], axis=0)
                downs.append(np.round(down / np.linalg.norm(down), 6).tolist())
            out.append({"id": type_id, "count": len(members),
                        "score": round(max(p.score for p in members), 6),
                        "down": downs[0], "downs": downs})
        return out
