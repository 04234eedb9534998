"""``stableplace.observe``: the point cloud a robot would see of an object on the table;
``observe_frames``: the depth frames its cameras take of the whole scene."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from stableplace.errors import StableplaceError
from stableplace.geometry.pointcloud import PointCloud
from stableplace.geometry.pose import Pose
from stableplace.objects.rigid import RigidObject
from stableplace.objects.spec import resolve_object
from stableplace.sim.drops import DropConfig, drop_object
from stableplace.perception.frames import DepthFrame, write_frames
from stableplace.sim.observe import ObservationConfig, observe_placement, observe_scene
from stableplace.sim.world import resting_position

#: Drops used to find an object's placement types when a type is asked for by id.
TYPE_DROPS = 300


def initial_placement(obj: RigidObject, rng: np.random.Generator) -> Pose:
    """A realistic initial placement: where one drop from a random orientation comes to rest.

    The object is then moved back so that its centre of mass is above x = y = 0 (see
    :func:`centred_rest`). Using a drop, rather than the most likely type, gives rare
    placements their natural share.
    """
    records = drop_object(obj, 1, rng, DropConfig())
    rotation = records.stable_rotation[0]
    return Pose(rotation, centred_rest(obj, rotation))


def centred_rest(obj: RigidObject, rotation: np.ndarray) -> np.ndarray:
    """Object-frame origin that rests the rotated object on the table with its centre of
    mass above x = y = 0, where the cameras and the robot expect the part: a mesh's frame
    can lie far from the part (a CAD export in its assembly's frame)."""
    return resting_position(obj, rotation, xy=-(rotation @ obj.com)[:2])


def type_placement(obj: RigidObject, type_id: int, rng: np.random.Generator) -> Pose:
    """The representative pose of placement type ``type_id`` (found by ``TYPE_DROPS`` drops)."""
    from stableplace.dataset.types import placement_types
    drop_rng, type_rng = (np.random.default_rng(s) for s in
                          np.random.SeedSequence(int(rng.integers(2**32))).spawn(2))
    records = drop_object(obj, TYPE_DROPS, drop_rng)
    types, _ = placement_types(obj, records.stable_rotation, records.stable_position,
                               records.contact_points, records.settled, type_rng)
    if not 0 <= type_id < len(types):
        raise StableplaceError(f"{obj.name} has {len(types)} placement types (0–"
                               f"{len(types) - 1}); there is no type {type_id}")
    rotation = types[type_id].rotation
    return Pose(rotation, centred_rest(obj, rotation))


def observe(source: RigidObject | str | Path, placement: str | int = "initial",
            views: int = 6, noise: bool = False, seed: int = 0, scale: float = 1.0,
            config: ObservationConfig | None = None
            ) -> tuple[PointCloud, Pose]:
    """Observe a mesh, URDF or object resting on the table with simulated depth cameras.

    Args:
        source: a :class:`RigidObject` or an object spec, a mesh/URDF path or
            ``category[:seed]`` (:mod:`stableplace.objects.spec`; ``scale`` applies).
        placement: ``"initial"`` (where a random drop rests) or a placement type id.
        views: number of depth cameras around and above the object.
        noise: apply the depth-noise model of :class:`~stableplace.sim.camera.DepthNoise`.
        seed: seeds the placement, the camera azimuths and the noise.

    Returns:
        The fused world-frame cloud and the object's pose it shows (object → world).
    """
    if views < 1:
        raise StableplaceError(f"views must be at least 1, got {views}")
    obj = resolve_object(source, scale)
    place_rng, camera_rng = (np.random.default_rng(s)
                             for s in np.random.SeedSequence(seed).spawn(2))
    pose = chosen_placement(obj, placement, place_rng)
    return observe_placement(obj, pose, _config(config, views, noise), camera_rng), pose


def chosen_placement(obj: RigidObject, placement: str | int, rng: np.random.Generator) -> Pose:
    """The pose ``placement`` names: ``"initial"`` or a placement type id (see :func:`observe`)."""
    if placement == "initial":
        return initial_placement(obj, rng)
    try:
        type_id = int(placement)
    except ValueError:
        raise StableplaceError(f"placement must be 'initial' or a type id, got "
                               f"{placement!r}") from None
    return type_placement(obj, type_id, rng)


def _config(config: ObservationConfig | None, views: int, noise: bool) -> ObservationConfig:
    base = config or ObservationConfig()
    return replace(base, views=views, noise=replace(base.noise, enabled=noise))


#: Depth unit (m) of simulated frames: 0.1 mm, the finest a 16-bit PNG allows up to 6.5 m.
FRAMES_DEPTH_SCALE = 1e-4
#: Default distance (m) between the two objects' centres of mass, and the least gap (m)
#: between their footprints' bounding circles.
BESIDE_DISTANCE = 0.10
BESIDE_GAP = 0.02


def observe_frames(source: RigidObject | str | Path, folder, placement: str | int = "initial",
                   views: int = 6, noise: bool = False, seed: int = 0, scale: float = 1.0,
                   beside: RigidObject | str | Path | None = None,
                   beside_offset: tuple[float, float] | None = None,
                   table_pose: Pose | None = None, config: ObservationConfig | None = None
                   ) -> tuple[list[DepthFrame], Pose]:
    """Write the depth frames simulated cameras take of the whole scene as a camera folder.

    The scene is the table, the object (placed as :func:`observe` places it: the same
    ``seed`` gives the same pose and the same cameras) and optionally a second object
    ``beside``, resting where one of its drops came to rest, at ``beside_offset`` (x, y in
    metres, table frame, from the first object's centre of mass to the second's; default:
    a seeded direction, 10 cm away or farther if the two would touch). The frames follow
    :mod:`stableplace.perception.frames`: 16-bit PNG depth in units of
    ``FRAMES_DEPTH_SCALE``, 0 where nothing is within the cameras' 2 m. With ``noise``
    they carry :class:`~stableplace.sim.camera.DepthNoise` and holes at depth edges.

    Args:
        table_pose: the table frame's pose in the written world frame (default identity:
            the table is z = 0); every camera_to_world and the returned pose are in that
            world frame.

    Returns:
        The frames as written, and the first object's pose (object → written world).

    Raises:
        StableplaceError: bad ``source``, ``beside`` or ``placement``, ``views`` < 1, a
            ``beside_offset`` that makes the two objects overlap.
    """
    if views < 1:
        raise StableplaceError(f"views must be at least 1, got {views}")
    obj = resolve_object(source, scale)
    place_rng, camera_rng, beside_rng = (np.random.default_rng(s)
                                         for s in np.random.SeedSequence(seed).spawn(3))
    pose = chosen_placement(obj, placement, place_rng)
    objects = [(obj, pose)]
    if beside is not None:
        second = resolve_object(beside, scale)
        objects.append((second, beside_placement(obj, pose, second, beside_offset,
                                                 beside_rng)))
    table_pose = table_pose or Pose.identity()
    frames = [replace(frame, camera_to_world=table_pose @ frame.camera_to_world)
              for frame in observe_scene(objects, _config(config, views, noise), camera_rng)]
    write_frames(folder, frames, depth_scale=FRAMES_DEPTH_SCALE)
    return frames, table_pose @ pose


def beside_placement(first: RigidObject, first_pose: Pose, second: RigidObject,
                     offset: tuple[float, float] | None, rng: np.random.Generator) -> Pose:
    """A resting pose of ``second`` at ``offset`` (x, y, m) from ``first``'s centre of mass.

    Raises:
        StableplaceError: the objects' footprints (bounding circles about their centres
            of mass) would overlap.
    """
    resting = initial_placement(second, rng)
    reach = _footprint_radius(first, first_pose) + _footprint_radius(second, resting)
    if offset is None:
        angle = rng.uniform(0.0, 2 * np.pi)
        distance = max(BESIDE_DISTANCE, reach + BESIDE_GAP)
        offset = (distance * np.cos(angle), distance * np.sin(angle))
    offset = np.asarray(offset, dtype=float)
    if np.linalg.norm(offset) <= reach:
        raise StableplaceError(f"--beside-offset {offset[0]:g},{offset[1]:g}: the objects "
                               f"would overlap; put them at least {reach:.3f} m apart")
    centre = first_pose.apply(first.com)[:2] + offset
    return Pose(resting.rotation, resting.translation + [centre[0], centre[1], 0.0])


def _footprint_radius(obj: RigidObject, pose: Pose) -> float:
    """Largest horizontal distance of the posed mesh from its centre of mass."""
    vertices = pose.apply(obj.mesh.vertices)
    return float(np.linalg.norm(vertices[:, :2] - pose.apply(obj.com)[:2], axis=1).max())


def pose_from_xyz_rpy(values) -> Pose:
    """A pose from ``(x, y, z, roll, pitch, yaw)``: metres, and degrees about the fixed x,
    y and z axes in that order (rotation = Rz(yaw) · Ry(pitch) · Rx(roll), as in ROS)."""
    values = np.asarray(values, dtype=float)
    if values.shape != (6,) or not np.isfinite(values).all():
        raise StableplaceError(f"a pose needs six numbers X,Y,Z,ROLL,PITCH,YAW, got "
                               f"{values.size}")
    return Pose(Rotation.from_euler("xyz", values[3:], degrees=True).as_matrix(), values[:3])
