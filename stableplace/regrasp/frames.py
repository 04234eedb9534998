"""Pictures of the regrasping scene (robot, table, object) for reports.

A frame is rendered kinematically from a recorded state: the object pose, the arm's joint
configuration and the finger opening are set, nothing is simulated. PyBullet's
TinyRenderer needs no display, so this works on a headless machine.

Two kinds of camera: an *overview* of the whole robot beside the part (the setting,
:func:`overview_camera`), and *close-ups* aimed at the part and the hand, at a distance
that makes them fill a good share of the picture: across the hand when it is at the part
(:func:`hand_camera`), else from the side of the part away from the robot base and a
little above (:func:`close_camera`). Frames: world (z up, table z = 0), metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet
from PIL import Image

from stableplace.sim.robot import Scene

_OBJECT_COLOUR = (0.95, 0.5, 0.1, 1.0)      # orange: apart from the table and the robot
#: m: the region a close-up shows is at least this large (the fingers and the hand's
#: lower part), however small the part.
HAND_SIZE = 0.09
#: The region of interest spans this share of the picture's height.
_FILL = 0.75
#: Without the hand near, a close-up looks from the side away from the base, turned this
#: far about the vertical (straight from the front the hand would hide the part).
_AZIMUTH_DEG = 35.0
#: A camera's view rises at least this steeply (the table hides nothing) and at most this
#: (a view straight down shows no heights).
_ELEVATION_DEG = (20.0, 65.0)
#: m: a TCP farther from the part than this is not in the close-up (the arm at HOME).
_TCP_NEAR = 0.15
#: m: the overview's region: the robot (its base 0.5 m from the part, the arm raised).
_ROBOT_SIZE = 0.9


@dataclass(frozen=True)
class Camera:
    """A pinhole camera looking from ``eye`` (3,) at ``target`` (3,), world frame, z up in
    the picture; ``fov``: the vertical field of view in degrees."""

    eye: np.ndarray
    target: np.ndarray
    fov: float = 40.0


def aimed_camera(target, size: float, direction, fov: float = 40.0) -> Camera:
    """A camera on the ray from ``target`` (3,) along ``direction`` (3,, any length; its
    elevation is clamped into ``_ELEVATION_DEG``), far enough that a region of diameter
    ``size`` (m) around ``target`` spans ``_FILL`` of the picture's height."""
    target = np.asarray(target, dtype=float)
    direction = np.asarray(direction, dtype=float)
    azimuth = np.arctan2(direction[1], direction[0])
    elevation = np.clip(np.arctan2(direction[2], np.linalg.norm(direction[:2])),
                        *np.deg2rad(_ELEVATION_DEG))
    unit = np.array([np.cos(elevation) * np.cos(azimuth),
                     np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    distance = 0.5 * size / (_FILL * np.tan(np.deg2rad(fov) / 2.0))
    return Camera(target + distance * unit, target, fov)


def away_from_base(target, base_position, turn_deg: float = _AZIMUTH_DEG,
                   elevation_deg: float = 28.0) -> np.ndarray:
    """(3,) unit direction from ``target`` to a camera on the side away from the robot
    base at ``base_position`` (3,), turned by ``turn_deg`` about the vertical and raised
    by ``elevation_deg``."""
    away = np.asarray(target, dtype=float)[:2] - np.asarray(base_position, dtype=float)[:2]
    azimuth = np.arctan2(away[1], away[0]) + np.deg2rad(turn_deg)
    elevation = np.deg2rad(elevation_deg)
    return np.array([np.cos(elevation) * np.cos(azimuth),
                     np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])


def close_camera(target, size: float, base_position, fov: float = 40.0) -> Camera:
    """A close-up of a region of diameter ``size`` (m) around ``target`` (3,), from the
    side away from the robot base at ``base_position`` (:func:`away_from_base`)."""
    return aimed_camera(target, size, away_from_base(target, base_position), fov)


def hand_direction(tcp_rotation, target, base_position) -> np.ndarray:
    """(3,) unit direction from ``target`` to a camera that sees the hand at work: the
    TCP's x axis (across both the approach and the closing axis, so the part shows between
    the two fingers, not behind the hand), towards its end higher up and farther from the
    base at ``base_position``."""
    side = np.asarray(tcp_rotation, dtype=float)[:, 0]
    away = away_from_base(target, base_position, 0.0, 0.0)
    return side if side @ away + side[2] >= 0 else -side


def hand_camera(target, size: float, tcp_rotation, base_position, fov: float = 40.0) -> Camera:
    """A close-up of a region of diameter ``size`` (m) around ``target`` (3,) seen from
    :func:`hand_direction`."""
    return aimed_camera(target, size, hand_direction(tcp_rotation, target, base_position), fov)


def overview_camera(part, base_position, fov: float = 50.0) -> Camera:
    """The whole robot and the part at ``part`` (3,): from beside the line from the base
    to the part, a little in front of the part, from above."""
    part = np.asarray(part, dtype=float)
    base_position = np.asarray(base_position, dtype=float)
    target = 0.5 * (part + base_position) + [0.0, 0.0, 0.22]
    return aimed_camera(target, _ROBOT_SIZE, away_from_base(part, base_position, -65.0, 30.0),
                        fov)


class FrameRenderer:
    """One scene reused for every frame of an object's plan or recording."""

    def __init__(self, obj, width: int = 480, height: int = 360, base=None):
        self.scene = Scene(base=base)
        client = self.scene.client
        self.body = self.scene.world.add_object(obj, visual=True)
        client.changeVisualShape(self.body.uid, -1, rgbaColor=_OBJECT_COLOUR)
        self.width, self.height = width, height
        bounds = np.asarray(obj.mesh.bounds, dtype=float)
        self._centre = bounds.mean(axis=0)                  # mesh frame
        #: m: the diagonal of the part's bounding box.
        self.part_size = float(np.linalg.norm(bounds[1] - bounds[0]))

    def close(self) -> None:
        self.scene.close()

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def set_state(self, object_rotation, object_position, joints, opening: float) -> None:
        """The object pose (mesh frame → world), the arm's 7 joints (None: as they are)
        and the finger opening (m)."""
        self.scene.world.set_pose(self.body, np.asarray(object_rotation),
                                  np.asarray(object_position))
        if joints is not None:
            self.scene.set_arm(joints)
        self.scene.set_fingers(opening)

    def part_centre(self) -> np.ndarray:
        """(3,) world: the centre of the part's bounding box, as it is set now."""
        rotation, position = self.scene.world.pose(self.body)
        return rotation @ self._centre + position

    def close_up(self) -> Camera:
        """The close-up of the part and, when it is near, the hand, as they are set now:
        aimed between the part's centre and the TCP."""
        centre = self.part_centre()
        tcp_rotation, tcp = self.scene.tcp_pose()
        size = max(self.part_size, HAND_SIZE)
        if self.hand_at_part():
            return hand_camera(0.5 * (centre + tcp), size + float(np.linalg.norm(tcp - centre)),
                               tcp_rotation, self.scene.base_position)
        return close_camera(centre, size, self.scene.base_position)

    def hand_at_part(self) -> bool:
        """Whether the TCP is within ``_TCP_NEAR`` of the part's centre, as they are set
        now (then a close-up shows the hand too)."""
        _, tcp = self.scene.tcp_pose()
        return bool(np.linalg.norm(tcp - self.part_centre()) <= _TCP_NEAR)

    def image(self, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        """(H, W, 3) uint8 colours and the (H, W) bool mask of the part's pixels."""
        client = self.scene.client
        view = client.computeViewMatrix(cameraEyePosition=list(map(float, camera.eye)),
                                        cameraTargetPosition=list(map(float, camera.target)),
                                        cameraUpVector=[0, 0, 1])
        projection = client.computeProjectionMatrixFOV(fov=camera.fov,
                                                       aspect=self.width / self.height,
                                                       nearVal=0.02, farVal=5.0)
        _, _, rgba, _, segmentation = client.getCameraImage(
            self.width, self.height, view, projection, renderer=pybullet.ER_TINY_RENDERER,
            lightDirection=[0.4, -0.6, 1.0])
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(self.height, self.width, 4)[..., :3]
        mask = np.asarray(segmentation).reshape(self.height, self.width) == self.body.uid
        return rgb, mask

    def render(self, object_rotation, object_position, joints, opening: float, path: Path,
               close: bool = True) -> Path:
        """Set the state (:meth:`set_state`) and write a PNG: the close-up, or with
        ``close=False`` the overview of the robot."""
        self.set_state(object_rotation, object_position, joints, opening)
        camera = self.close_up() if close else \
            overview_camera(self.part_centre(), self.scene.base_position)
        rgb, _ = self.image(camera)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(rgb).save(path)
        return path
