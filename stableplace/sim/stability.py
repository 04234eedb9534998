"""The stability criterion of the evaluation protocol (docs/concepts.md).

A placement is stable when the object, loaded at that pose on the table and simulated
until it settles, turns by at most 10° and its centre of mass moves up or down by at most
2 cm. The same criterion labels the discriminator's training placements.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stableplace.geometry.pose import Pose
from stableplace.geometry.rotations import geodesic_distance
from stableplace.objects.rigid import RigidObject
from stableplace.sim.rest import RestConfig, settle
from stableplace.sim.world import Body, PhysicsConfig, World, lowest_point_height

MAX_ANGLE_CHANGE = np.deg2rad(10.0)
MAX_HEIGHT_CHANGE = 0.02
#: Placements are released this far above the table so that they start without penetration.
RELEASE_CLEARANCE = 5e-4


@dataclass(frozen=True)
class StabilityResult:
    stable: bool
    angle_change: float      # radians
    height_change: float     # metres, centre of mass
    rotation: np.ndarray     # final object pose
    position: np.ndarray
    settled: bool


def check_placement(world: World, body: Body, rotation: np.ndarray, position: np.ndarray,
                    rest: RestConfig | None = None) -> StabilityResult:
    """Simulate ``body`` released at (rotation, position) and apply the 10° / 2 cm criterion.

    The pose is first lifted or lowered so that its lowest point sits just above the
    table: a predicted placement a millimetre inside the table or above it is still judged
    by how it rests, not by the impulse of the penetration.
    """
    rest = rest or RestConfig()
    rotation = np.asarray(rotation, dtype=float)
    position = np.array(position, dtype=float)
    position[2] = RELEASE_CLEARANCE - lowest_point_height(body.obj, rotation)
    world.set_pose(body, rotation, position)
    com_before = world.com_position(body)
    settled, _ = settle(world, body, rest)
    final_rotation, final_position = world.pose(body)
    angle = float(geodesic_distance(final_rotation, rotation))
    height = float(abs(world.com_position(body)[2] - com_before[2]))
    stable = settled and angle <= MAX_ANGLE_CHANGE and height <= MAX_HEIGHT_CHANGE
    return StabilityResult(stable, angle, height, final_rotation, final_position, settled)


def check_placements(obj: RigidObject, poses: list[Pose], physics: PhysicsConfig | None = None,
                     rest: RestConfig | None = None) -> list[StabilityResult]:
    """:func:`check_placement` of each object pose of ``obj``, in one world of its own."""
    with World(physics) as world:
        body = world.add_object(obj)
        return [check_placement(world, body, pose.rotation, pose.translation, rest)
                for pose in poses]
