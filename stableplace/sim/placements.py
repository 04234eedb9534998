"""Placements that touch the table, labelled stable or unstable by simulation.

The discriminator learns from these (paper Sec. IV-A: "unstable placements that make
contact with the extrinsic supporting plane"). Half start from uniformly random
orientations, which are mostly clearly unstable; the other half are resting poses tilted
by a few degrees, the hard cases near the boundary between stable and unstable.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from stableplace.geometry.pose import Pose
from stableplace.geometry.rotations import random_rotations
from stableplace.objects.rigid import RigidObject
from stableplace.sim.rest import RestConfig
from stableplace.sim.stability import check_placements
from stableplace.sim.world import PhysicsConfig, resting_position

ORIGIN_RANDOM = 0
ORIGIN_PERTURBED = 1
#: Tilts applied to resting poses for the hard half, degrees.
PERTURBATION_DEG = (2.0, 25.0)


def perturb(rotations: np.ndarray, rng: np.random.Generator,
            degrees: tuple[float, float] = PERTURBATION_DEG) -> np.ndarray:
    """Tilt each rotation about a random horizontal axis by an angle in ``degrees``."""
    count = len(rotations)
    heading = rng.uniform(0.0, 2 * np.pi, count)
    axes = np.stack([np.cos(heading), np.sin(heading), np.zeros(count)], axis=1)
    angles = np.deg2rad(rng.uniform(*degrees, count))
    return Rotation.from_rotvec(axes * angles[:, None]).as_matrix() @ rotations


def sample_touching_placements(obj: RigidObject, count: int, resting: np.ndarray,
                               rng: np.random.Generator, physics: PhysicsConfig | None = None,
                               rest: RestConfig | None = None) -> dict[str, np.ndarray]:
    """``count`` placements touching the table, each labelled by :func:`check_placements`.

    Args:
        resting: (M, 3, 3) resting orientations to perturb (may be empty: all random then).

    Returns:
        Arrays ``rotation`` (P, 3, 3), ``position`` (P, 3), ``stable`` (P,),
        ``angle_change`` (P,), ``height_change`` (P,), ``origin`` (P,).
    """
    perturbed_count = count // 2 if len(resting) else 0
    random_part = random_rotations(count - perturbed_count, rng)
    picks = rng.integers(0, max(len(resting), 1), perturbed_count)
    perturbed_part = perturb(resting[picks], rng) if perturbed_count else np.empty((0, 3, 3))
    rotations = np.concatenate([random_part, perturbed_part])
    origin = np.r_[np.full(len(random_part), ORIGIN_RANDOM),
                   np.full(perturbed_count, ORIGIN_PERTURBED)]
    positions = [resting_position(obj, rotation) for rotation in rotations]
    results = check_placements(obj, [Pose(r, t) for r, t in zip(rotations, positions)],
                               physics, rest)
    out = {"rotation": rotations, "position": positions,
           "stable": [r.stable for r in results],
           "angle_change": [r.angle_change for r in results],
           "height_change": [r.height_change for r in results]}
    arrays = {key: np.asarray(value) for key, value in out.items()}
    arrays["rotation"] = arrays["rotation"].reshape(-1, 3, 3)
    arrays["position"] = arrays["position"].reshape(-1, 3)
    arrays["origin"] = origin
    return arrays
