"""Accuracy, diversity and d_to (paper Sec. V-A, docs/concepts.md).

All comparisons are between object-frame gravity directions u = Rᵀ·(0, 0, −1): the angle
between two placements' u is their yaw-invariant geodesic distance (docs/concepts.md).
"""

from __future__ import annotations

import numpy as np

#: A verified placement shows a ground-truth type when its gravity direction is this close.
TYPE_MATCH_DEG = 15.0


def _angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a), len(b)) angles in radians between unit vectors."""
    return np.arccos(np.clip(np.asarray(a) @ np.asarray(b).T, -1.0, 1.0))


def matched_types(down: np.ndarray, type_down: np.ndarray, type_owner: np.ndarray,
                  max_deg: float = TYPE_MATCH_DEG) -> list[int]:
    """Ground-truth type of each gravity direction in ``down`` (−1: none within ``max_deg``).

    ``type_down``/``type_owner`` list every direction a type is seen in (a symmetric part
    rests on several faces of one type), so a match to any of them counts.
    """
    down = np.atleast_2d(down)
    if len(down) == 0:
        return []
    angles = _angles(down, type_down)
    nearest = angles.argmin(axis=1)
    ok = angles[np.arange(len(down)), nearest] <= np.deg2rad(max_deg)
    return [int(type_owner[k]) if good else -1 for k, good in zip(nearest, ok)]


def accuracy(stable: list[bool]) -> float:
    """Share of the selected placements that verify stable; 0 when nothing was selected
    (a method that proposes nothing has failed on that object)."""
    return float(np.mean(stable)) if len(stable) else 0.0


def diversity(found_types: list[int], initial_type: int, type_count: int) -> float | None:
    """m / (n − 1), docs/concepts.md: n ground-truth types, m of them other than the initial one
    that a verified placement shows. None for an object with a single type (n − 1 = 0)."""
    if type_count < 2:
        return None
    others = {t for t in found_types if t >= 0 and t != initial_type}
    return len(others) / (type_count - 1)


def d_to(generated_down: np.ndarray, truth_down: np.ndarray) -> np.ndarray:
    """d_to(R_T) = min over generated R_g of the yaw-invariant distance to R_T, paper
    Sec. V-A, for every ground-truth direction (radians)."""
    return _angles(truth_down, generated_down).min(axis=1)
