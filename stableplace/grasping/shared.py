"""Shared grasps: one grasp (object frame) feasible in two object poses.

While the hand holds the object, the grasp — the TCP pose relative to the object — cannot
change. A grasp feasible both where the object is and where it should go therefore lets
the robot pick in one placement and place in the other (paper Sec. III-D).
"""

from __future__ import annotations

import numpy as np

from stableplace.grasping.feasibility import GraspSolution


#: m: grasps whose narrower contact patch is at least this wide come first
#: (:func:`stableplace.grasping.candidates.contact_patches`).
MIN_PATCH = 0.004


def shared_grasps(first: dict[int, GraspSolution], second: dict[int, GraspSolution],
                  patches: dict[int, float] | None = None) -> list[int]:
    """Grasp indices feasible in both, best first: those whose pads both touch a face
    (``patches``: grasp index → patch width, at least :data:`MIN_PATCH`; a part held at
    a point or an edge pivots out of the hand when it turns), then the steepest
    worst-case approach (the larger of the two tilts is smallest), which leaves the most
    room for pose errors."""
    common = set(first) & set(second)
    patches = patches or {}
    return sorted(common, key=lambda g: (patches.get(g, MIN_PATCH) < MIN_PATCH,
                                         max(first[g].tilt, second[g].tilt), g))


def worst_tilt_deg(first: dict[int, GraspSolution], second: dict[int, GraspSolution],
                   grasp: int) -> float:
    return float(np.rad2deg(max(first[grasp].tilt, second[grasp].tilt)))
