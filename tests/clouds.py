"""Clouds of simple solids for tests: exact shapes, seeded."""

import numpy as np


def box_cloud(size, count=3000, seed=0):
    """``count`` points spread uniformly over the surface of an axis-aligned box of
    ``size`` (3,) centred at the origin (each point pushed onto one face)."""
    size = np.asarray(size, dtype=float)
    rng = np.random.default_rng(seed)
    points = rng.uniform(-0.5, 0.5, (count, 3)) * size
    axis = rng.integers(0, 3, count)
    points[np.arange(count), axis] = np.sign(rng.standard_normal(count)) * size[axis] / 2
    return points
