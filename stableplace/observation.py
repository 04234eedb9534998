"""``stableplace.observe``: the point cloud a robot would see of an object on the table."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from stableplace.errors import StableplaceError
from stableplace.geometry.pointcloud import PointCloud
from stableplace.geometry.pose import Pose
from stableplace.objects.rigid import RigidObject
from stableplace.objects.spec import resolve_object
from stableplace.sim.drops import DropConfig, drop_object
from stableplace.sim.observe import ObservationConfig, observe_placement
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
    if placement == "initial":
        pose = initial_placement(obj, place_rng)
    else:
        try:
            type_id = int(placement)
        except ValueError:
            raise StableplaceError(f"placement must be 'initial' or a type id, got "
                                   f"{placement!r}") from None
        pose = type_placement(obj, type_id, place_rng)
    base = config or ObservationConfig()
    config = replace(base, views=views, noise=replace(base.noise, enabled=noise))
    return observe_placement(obj, pose, config, camera_rng), pose
