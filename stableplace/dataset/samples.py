"""Training samples of the three stages, built from one object's record (paper Sec. IV-A).

Every network sees clouds centred on their centroid and divided by their radius (largest
distance from the centroid), because orientation, support plane and stability depend on
an object's proportions, not its size; ball-query radii are then the same for a 5 mm key
and a 120 mm pulley. ``scale`` is returned wherever a prediction must be mapped back.

Frames: an observation k is a world-frame cloud P of the object at pose (R_obs, t_obs);
its object-frame cloud is Q = (P − t_obs)·R_obs. A generated rotation R_g acts on the
centred input, P_g = R_g·(P_in − c) (docs/concepts.md), so with the input's object orientation
R_in the placed orientation is R_g·R_in, and the ground-truth set is
{Rz(θ)·R_s·R_inᵀ : R_s resting, θ yaw}.
"""

from __future__ import annotations

import numpy as np

from stableplace.dataset.storage import ObjectRecord
from stableplace.geometry.rotations import quat_to_matrix, rotation_about_z
from stableplace.sim.placements import perturb


def choose_points(count: int, available: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` indices out of ``available``, in increasing order (points keep their order)."""
    replace = available < count
    return np.sort(rng.choice(available, size=count, replace=replace))


def normalise(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Centre on the centroid and divide by the radius: (normalised, centroid, radius)."""
    centroid = points.mean(axis=0)
    radius = float(np.linalg.norm(points - centroid, axis=1).max())
    return (points - centroid) / radius, centroid, radius


def plane_vector(p1: np.ndarray, p2: np.ndarray, p3: np.ndarray) -> np.ndarray:
    """v with the plane through three points = {x : x·v = |v|²} (paper Eq. 4), NumPy."""
    normal = np.cross(p2 - p1, p3 - p1)
    normal /= np.linalg.norm(normal)
    return normal * float(normal @ p1)


def object_cloud(record: ObjectRecord, index: int, count: int, rng: np.random.Generator,
                 jitter: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``count`` points of observation ``index`` in the object frame, and R_obs."""
    cloud, pose = record.observation(index)
    chosen = choose_points(count, len(cloud), rng)
    points, rotation = pose.to_local(cloud.points[chosen]), pose.rotation
    if jitter > 0:
        points = points + rng.normal(0.0, jitter * record.obj.extent, points.shape)
    return points, rotation


def resting_rotations(record: ObjectRecord, count: int, rng: np.random.Generator
                      ) -> tuple[np.ndarray, np.ndarray]:
    """``count`` resting orientations balanced across types, and their drop indices."""
    drop_type = record.drops["type"]
    types = np.unique(drop_type[drop_type >= 0])
    picked_types = rng.choice(types, size=count)
    drops = np.array([rng.choice(np.flatnonzero(drop_type == t)) for t in picked_types])
    return quat_to_matrix(record.drops["stable_quat"][drops]).reshape(-1, 3, 3), drops


def generator_sample(record: ObjectRecord, rng: np.random.Generator, points: int = 1024,
                     targets: int = 64, jitter: float = 0.0) -> dict[str, np.ndarray]:
    """Input cloud and ground-truth rotation set for G (balanced across types, random yaws).

    The observation is turned by a random yaw first: the table does not care.
    """
    index = int(rng.integers(record.observation_count))
    local, observed_rotation = object_cloud(record, index, points, rng, jitter)
    input_rotation = rotation_about_z(rng.uniform(0, 2 * np.pi)) @ observed_rotation
    cloud, _, _ = normalise(local @ input_rotation.T)
    resting, _ = resting_rotations(record, targets, rng)
    yaws = np.stack([rotation_about_z(a) for a in rng.uniform(0, 2 * np.pi, targets)])
    return {"points": cloud.astype(np.float32),
            "rotations": (yaws @ resting @ input_rotation.T).astype(np.float32),
            "input_rotation": input_rotation.astype(np.float32)}


def refiner_sample(record: ObjectRecord, rng: np.random.Generator, points: int = 1024,
                   max_tilt_deg: float = 15.0, midair_share: float = 0.5,
                   jitter: float = 0.0) -> dict[str, np.ndarray]:
    """A cloud in a near-resting orientation and the support plane v_GT it should rest on.

    Half the samples use a drop's last airborne orientation, half its resting orientation
    tilted by up to ``max_tilt_deg`` (like G's imprecise outputs). v_GT is the plane through
    the drop's three support points carried into that orientation (Sec. IV-A).
    """
    index = int(rng.integers(record.observation_count))
    local, _ = object_cloud(record, index, points, rng, jitter)
    _, drops = resting_rotations(record, 1, rng)
    drop = drops[0]
    if rng.random() < midair_share:
        rotation = quat_to_matrix(record.drops["midair_quat"][drop])
    else:
        resting = quat_to_matrix(record.drops["stable_quat"][drop])[None]
        rotation = perturb(resting, rng, (0.0, max_tilt_deg))[0]
    rotation = rotation_about_z(rng.uniform(0, 2 * np.pi)) @ rotation
    cloud, centroid, radius = normalise(local @ rotation.T)
    contacts = (record.drops["contact_points"][drop] @ rotation.T - centroid) / radius
    return {"points": cloud.astype(np.float32),
            "plane": plane_vector(*contacts).astype(np.float32)}


#: D's table grid extends the object's footprint by this share of its larger side.
TABLE_MARGIN = 0.2


def table_points(cloud_xy: np.ndarray, side: int = 16, margin: float = TABLE_MARGIN
                 ) -> np.ndarray:
    """A ``side``×``side`` grid on z = 0 under the object's footprint, grown by ``margin``."""
    low, high = cloud_xy.min(axis=0), cloud_xy.max(axis=0)
    pad = margin * (high - low).max()
    xs = np.linspace(low[0] - pad, high[0] + pad, side)
    ys = np.linspace(low[1] - pad, high[1] + pad, side)
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
    return np.c_[grid, np.zeros(len(grid))]


def placed_input(object_points: np.ndarray, plane_side: int = 16) -> np.ndarray:
    """D's input: object points on the table (z ≥ 0 world frame) plus table points.

    Returns (N + side², 4): x, y, z normalised (xy centred on the object's centroid, z
    measured from the table, both divided by the object's radius) and an indicator that is
    1 for object points and 0 for table points.
    """
    centroid = object_points.mean(axis=0)
    radius = float(np.linalg.norm(object_points - centroid, axis=1).max())
    shifted = object_points - [centroid[0], centroid[1], 0.0]
    table = table_points(shifted[:, :2], plane_side)
    xyz = np.concatenate([shifted, table]) / radius
    indicator = np.r_[np.ones(len(shifted)), np.zeros(len(table))]
    return np.c_[xyz, indicator]


def placed_inputs(object_points: np.ndarray, plane_side: int = 16) -> np.ndarray:
    """:func:`placed_input` of M clouds at once: (M, N, 3) → (M, N + side², 4) float64.

    The same operations in the same order, batched, so the result equals
    :func:`placed_input` of each cloud bit for bit (tests/test_predict_batched.py). That
    matters: D's farthest point sampling over the regular table grid meets near-ties that
    a change in the last bit of the input can break the other way, and D's score moves
    with the sample (docs/experiments/2026-12-25-prediction-speed.md).
    """
    if object_points.ndim != 3 or object_points.shape[-1] != 3:
        raise ValueError(f"object_points must have shape (M, N, 3), got "
                         f"{object_points.shape}")
    count, points, _ = object_points.shape
    centroid = object_points.mean(axis=1, keepdims=True)                        # (M, 1, 3)
    radius = np.linalg.norm(object_points - centroid, axis=2).max(axis=1)       # (M,)
    # The reference subtracts a list of Python floats: float64 from here on.
    offset = np.concatenate([centroid[..., :2].astype(np.float64), np.zeros((count, 1, 1))],
                            axis=-1)
    shifted = object_points - offset
    low, high = shifted[..., :2].min(axis=1), shifted[..., :2].max(axis=1)      # (M, 2)
    pad = TABLE_MARGIN * (high - low).max(axis=1)
    xs = np.linspace(low[:, 0] - pad, high[:, 0] + pad, plane_side, axis=-1)   # (M, side)
    ys = np.linspace(low[:, 1] - pad, high[:, 1] + pad, plane_side, axis=-1)
    table = np.zeros((count, plane_side, plane_side, 3))
    table[..., 0] = xs[:, :, None]          # x along the grid's first index, as meshgrid "ij"
    table[..., 1] = ys[:, None, :]
    xyz = np.concatenate([shifted, table.reshape(count, -1, 3)], axis=1) / radius[:, None, None]
    indicator = np.zeros((count, xyz.shape[1], 1))
    indicator[:, :points] = 1.0
    return np.concatenate([xyz, indicator], axis=-1)


def labelled_pick(record: ObjectRecord, rng: np.random.Generator, refined_share: float,
                  hull_share: float, hull_balanced: bool = False
                  ) -> tuple[np.ndarray, int] | None:
    """(orientation, label) of a stored labelled candidate, or None for a balanced sample.

    One uniform draw picks the source: [0, refined_share) refined, then hull_share hull.
    No draw is made when no source can be picked, so data without hull labels give the
    samples they gave before hull labels existed. ``hull_balanced``: a hull sample draws
    its label first, stable or not with even odds (most hull poses rest: 90 % on the
    training parts), then a pose of that label.
    """
    def usable(arrays) -> bool:
        return arrays is not None and len(arrays["stable"]) > 0
    refined = record.refined if usable(record.refined) else None
    hull = record.hull if usable(record.hull) and hull_share > 0 else None
    if refined is None and hull is None:
        return None
    draw = rng.random()
    if refined is not None and draw < refined_share:
        arrays = refined
    elif hull is not None and refined_share <= draw < refined_share + hull_share:
        arrays = hull
    else:
        return None
    if arrays is hull and hull_balanced and 0 < arrays["stable"].sum() < len(arrays["stable"]):
        pool = np.flatnonzero(arrays["stable"] == (rng.random() < 0.5))
        pick = int(pool[rng.integers(len(pool))])
        return arrays["quat"][pick], int(arrays["stable"][pick])
    pick = int(rng.integers(len(arrays["stable"])))
    return arrays["quat"][pick], int(arrays["stable"][pick])


def discriminator_sample(record: ObjectRecord, rng: np.random.Generator, points: int = 1024,
                         plane_side: int = 16, jitter: float = 0.0, refined_share: float = 0.0,
                         hull_share: float = 0.0, hull_balanced: bool = False
                         ) -> dict[str, np.ndarray]:
    """A placed cloud and its label.

    With probability ``refined_share`` (when the record has them) one of R's own labelled
    outputs, with probability ``hull_share`` one of the cloud hull's labelled stable poses:
    the hard cases (:mod:`stableplace.dataset.refined`); otherwise balanced: half resting
    drops with a random yaw (stable), half the simulator's unstable touching placements
    (``placements/``).
    """
    index = int(rng.integers(record.observation_count))
    local, _ = object_cloud(record, index, points, rng, jitter)
    placements = record.placements
    labelled = labelled_pick(record, rng, refined_share, hull_share, hull_balanced)
    if labelled is not None:
        quat, label = labelled
        rotation = rotation_about_z(rng.uniform(0, 2 * np.pi)) @ quat_to_matrix(quat)
    elif rng.random() < 0.5 or len(placements["stable"]) == 0:
        rotation = resting_rotations(record, 1, rng)[0][0]
        rotation = rotation_about_z(rng.uniform(0, 2 * np.pi)) @ rotation
        label = 1
    else:
        unstable = np.flatnonzero(~placements["stable"])
        pool = unstable if len(unstable) else np.arange(len(placements["stable"]))
        pick = int(rng.choice(pool))
        rotation = quat_to_matrix(placements["quat"][pick])
        label = int(placements["stable"][pick])
    hull_lowest = float(np.min(record.obj.hull.vertices @ rotation.T, axis=0)[2])
    placed = local @ rotation.T - [0.0, 0.0, hull_lowest]
    return {"points": placed_input(placed, plane_side).astype(np.float32),
            "label": np.int64(label)}
