"""Random drops: the ground truth of how an object comes to rest (paper Sec. IV-A)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stableplace.geometry.rotations import random_rotations
from stableplace.objects.rigid import RigidObject
from stableplace.sim.rest import RestConfig, settle
from stableplace.sim.world import Body, PhysicsConfig, World, resting_position

#: Hull vertices closer to the table than this count as touching it: a few times the
#: collision margin, well below the facet sag of a finely tessellated cylinder.
CONTACT_TOLERANCE = 3e-4


@dataclass(frozen=True)
class DropConfig:
    """How objects are dropped.

    The drop height is measured from the table to the object's lowest point; it is a
    multiple of the object's size plus an absolute part so that small and large parts
    tumble alike.
    """

    height_min: float = 0.02      # m
    height_max: float = 0.10      # m
    height_per_size: float = 0.5  # extra height range per metre of object extent
    rest: RestConfig = RestConfig()
    physics: PhysicsConfig = PhysicsConfig()


@dataclass
class DropRecords:
    """Everything recorded by ``count`` drops of one object; arrays have ``count`` rows."""

    start_rotation: np.ndarray     # (N, 3, 3) orientation at release
    start_position: np.ndarray     # (N, 3)
    stable_rotation: np.ndarray    # (N, 3, 3) resting pose, object frame → world
    stable_position: np.ndarray    # (N, 3)
    midair_rotation: np.ndarray    # (N, 3, 3) last airborne pose before resting
    midair_position: np.ndarray    # (N, 3)
    contact_points: np.ndarray     # (N, 3, 3) three non-collinear support points, object frame
    contact_kind: np.ndarray       # (N,) 0 face, 1 edge, 2 vertex contact (see below)
    settled: np.ndarray            # (N,) bool
    sim_time: np.ndarray           # (N,) simulated seconds until rest


def support_points(obj: RigidObject, rotation: np.ndarray, position: np.ndarray,
                   tolerance: float = CONTACT_TOLERANCE) -> tuple[np.ndarray, int]:
    """Three non-collinear points of the support plane touching the object, object frame.

    Takes the hull vertices within ``tolerance`` of the table and keeps the triangle of
    largest area. When the object touches along an edge (a cylinder on its side) or at a
    vertex, the contact alone does not span a plane; the missing points are then taken on
    the table itself beside the contact, so the three points still fix the support plane.

    Returns:
        (3, 3) points in the object frame and the contact kind: 0 face, 1 edge, 2 vertex.
    """
    world_vertices = obj.hull.vertices @ rotation.T + position
    lowest = world_vertices[:, 2].min()
    touching = world_vertices[world_vertices[:, 2] <= lowest + tolerance]
    touching = touching.copy()
    touching[:, 2] = lowest
    scale = max(obj.extent, 1e-3)
    a = touching[0]
    far = touching[np.argmax(np.linalg.norm(touching - a, axis=1))]
    kind = 2
    if np.linalg.norm(far - a) > 1e-3 * scale:
        a, b = far, touching[np.argmax(np.linalg.norm(touching - far, axis=1))]
        line = (b - a) / np.linalg.norm(b - a)
        offsets = touching - a
        perpendicular = offsets - np.outer(offsets @ line, line)
        c = touching[np.argmax(np.linalg.norm(perpendicular, axis=1))]
        if np.linalg.norm(np.cross(b - a, c - a)) > 1e-4 * scale * scale:
            kind = 0
            chosen = np.stack([a, b, c])
        else:
            kind = 1
            side = np.cross([0.0, 0.0, 1.0], line)
            chosen = np.stack([a, b, a + 0.25 * scale * side])
    else:
        chosen = np.stack([a, a + [0.25 * scale, 0, 0], a + [0, 0.25 * scale, 0]])
    return (chosen - position) @ rotation, kind


def drop_height(obj: RigidObject, config: DropConfig, rng: np.random.Generator) -> float:
    high = config.height_max + config.height_per_size * obj.extent
    return float(rng.uniform(config.height_min, high))


def drop_object(obj: RigidObject, count: int, rng: np.random.Generator,
                config: DropConfig | None = None, progress=None) -> DropRecords:
    """Drop ``obj`` ``count`` times from random orientations and heights onto the table.

    Each drop starts from rest at a uniformly random orientation, falls, and is simulated
    until it settles (:func:`~stableplace.sim.rest.settle`). A drop that does not settle
    within the maximum time is kept with ``settled = False`` so that callers can see it.

    Args:
        progress: optional callable invoked with 1 after each drop.
    """
    config = config or DropConfig()
    records = {name: [] for name in DropRecords.__dataclass_fields__}
    rotations = random_rotations(count, rng)
    heights = [drop_height(obj, config, rng) for _ in range(count)]
    with World(config.physics) as world:
        body = world.add_object(obj)
        for rotation, height in zip(rotations, heights):
            result = _one_drop(world, body, rotation, height, config.rest)
            for name, value in result.items():
                records[name].append(value)
            if progress is not None:
                progress(1)
    return DropRecords(**{name: np.asarray(values) for name, values in records.items()})


def _one_drop(world: World, body: Body, rotation: np.ndarray, height: float,
              rest: RestConfig) -> dict:
    obj = body.obj
    position = resting_position(obj, rotation, clearance=height)
    world.set_pose(body, rotation, position)
    airborne = {"state": world.com_state(body)}

    def remember_airborne(w: World, b: Body) -> None:
        if not w.touches_table(b):
            airborne["state"] = w.com_state(b)

    settled, seconds = settle(world, body, rest, on_step=remember_airborne)
    midair_rotation, midair_position = world.object_pose(body, *airborne["state"])
    stable_rotation, stable_position = world.pose(body)
    contacts, kind = support_points(obj, stable_rotation, stable_position)
    return {
        "start_rotation": rotation, "start_position": position,
        "stable_rotation": stable_rotation, "stable_position": stable_position,
        "midair_rotation": midair_rotation, "midair_position": midair_position,
        "contact_points": contacts, "contact_kind": kind,
        "settled": settled, "sim_time": seconds,
    }
