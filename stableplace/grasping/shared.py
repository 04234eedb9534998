"""Shared grasps: one grasp (object frame) feasible in two object poses.

While the hand holds the object, the grasp — the TCP pose relative to the object — cannot
change. A grasp feasible both where the object is and where it should go therefore lets
the robot pick in one placement and place in the other (paper Sec. III-D).
"""

from __future__ import annotations

import numpy as np

from stableplace.grasping.feasibility import GraspSolution


def shared_grasps(first: dict[int, GraspSolution], second: dict[int, GraspSolution]
                  ) -> list[int]:
    """Grasp indices feasible in both, best first: the steepest worst-case approach (the
    larger of the two tilts is smallest), which leaves the most room for pose errors."""
    common = set(first) & set(second)
    return sorted(common, key=lambda g: (max(first[g].tilt, second[g].tilt), g))


def worst_tilt_deg(first: dict[int, GraspSolution], second: dict[int, GraspSolution],
                   grasp: int) -> float:
    return float(np.rad2deg(max(first[grasp].tilt, second[grasp].tilt)))
