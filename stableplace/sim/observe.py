"""Observing an object resting on the table: several depth views fused into one cloud.

What a robot's cameras see (paper Sec. III, following VGN's multi-view capture): views
around and above the object, the table's pixels removed by segmentation, the remaining
points fused in the world frame. The underside that touches the table is hidden, as on a
real robot.

Fusion is plain point fusion with a voxel grid, not a TSDF: for parts of 5–120 mm a
TSDF needs voxels well under a millimetre to keep their edges, which costs far more than
the depth images themselves, while averaging points per voxel keeps the surface exactly
where the renderer put it and noise averages out across overlapping views.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stableplace.geometry.pointcloud import (PointCloud, PointCloudError, estimate_normals,
                                             voxel_downsample)
from stableplace.geometry.pose import Pose
from stableplace.objects.rigid import RigidObject
from stableplace.perception.frames import DepthFrame
from stableplace.sim.camera import (CameraPose, DepthNoise, Intrinsics, object_points,
                                    render_frame)
from stableplace.sim.world import Body, PhysicsConfig, World


@dataclass(frozen=True)
class ObservationConfig:
    """Cameras and fusion.

    Views sit on a circle around the object's centre at ``distance``; their elevations
    alternate through ``elevations_deg`` and their azimuths are evenly spaced with a
    random common offset. The voxel size adapts to the object: ``voxel_per_extent`` of its
    largest extent, clipped to [``voxel_min``, ``voxel_max``].
    """

    views: int = 6
    distance: float = 0.4                      # m, within the 0.3–0.6 m of the issue
    elevations_deg: tuple[float, ...] = (30.0, 60.0)
    voxel_per_extent: float = 0.02
    voxel_min: float = 5e-4                    # m
    voxel_max: float = 2.5e-3                  # m
    normal_neighbours: int = 16
    intrinsics: Intrinsics = field(default_factory=Intrinsics)
    noise: DepthNoise = field(default_factory=DepthNoise)

    def voxel_size(self, extent: float) -> float:
        return float(np.clip(self.voxel_per_extent * extent, self.voxel_min, self.voxel_max))


def camera_poses(target: np.ndarray, config: ObservationConfig, rng: np.random.Generator
                 ) -> list[CameraPose]:
    """``config.views`` cameras around and above ``target``, looking at it."""
    offset = rng.uniform(0.0, 2 * np.pi)
    poses = []
    for k in range(config.views):
        azimuth = offset + 2 * np.pi * k / config.views
        elevation = np.deg2rad(config.elevations_deg[k % len(config.elevations_deg)])
        direction = np.array([np.cos(elevation) * np.cos(azimuth),
                              np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
        poses.append(CameraPose.look_at(target + config.distance * direction, target))
    return poses


def observe_body(world: World, body: Body, config: ObservationConfig,
                 rng: np.random.Generator) -> PointCloud:
    """Fuse the views of an object already placed in ``world`` into a world-frame cloud.

    Normals are estimated per view and oriented towards that view's camera (the side a
    camera sees faces it), then averaged per voxel together with the points.
    """
    rotation, position = world.pose(body)
    target = rotation @ body.obj.com + position
    points, normals = [], []
    for pose in camera_poses(target, config, rng):
        view = object_points(world, body, config.intrinsics, pose, config.noise, rng)
        if len(view) < config.normal_neighbours:
            continue
        points.append(view)
        normals.append(estimate_normals(view, k=config.normal_neighbours,
                                        viewpoint=pose.position))
    if not points:
        raise PointCloudError(f"{body.obj.name}: no camera saw the object")
    fused, fused_normals = voxel_downsample(np.concatenate(points),
                                            config.voxel_size(body.obj.extent),
                                            normals=np.concatenate(normals))
    return PointCloud(fused, fused_normals)


def observe_scene(objects: list[tuple[RigidObject, Pose]], config: ObservationConfig,
                  rng: np.random.Generator, physics: PhysicsConfig | None = None
                  ) -> list[DepthFrame]:
    """Depth frames of the whole scene: the table and ``objects`` at their poses (object →
    world), seen by :func:`camera_poses` around the first object's centre of mass.

    The same ``rng`` gives the same cameras as :func:`observe_body` for the first object;
    the frames' world is the table frame (table z = 0).
    """
    with World(physics) as world:
        for obj, pose in objects:
            body = world.add_object(obj, visual=True)
            world.set_pose(body, pose.rotation, pose.translation)
        first, pose = objects[0]
        target = pose.apply(first.com)
        return [render_frame(world, config.intrinsics, camera, config.noise, rng)
                for camera in camera_poses(target, config, rng)]


def observe_placement(obj: RigidObject, pose: Pose, config: ObservationConfig | None = None,
                      rng: np.random.Generator | None = None,
                      physics: PhysicsConfig | None = None) -> PointCloud:
    """Observe ``obj`` resting at ``pose`` (object frame → world) in a fresh world."""
    config = config or ObservationConfig()
    rng = rng if rng is not None else np.random.default_rng(0)
    with World(physics) as world:
        body = world.add_object(obj, visual=True)
        world.set_pose(body, pose.rotation, pose.translation)
        return observe_body(world, body, config, rng)
