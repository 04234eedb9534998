"""Pictures of the regrasping scene (robot, table, object) for reports.

A frame is rendered kinematically from a plan's recorded state: the object pose and the
arm's joint configuration are set, nothing is simulated. PyBullet's TinyRenderer needs no
display, so this works on a headless machine.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet

from stableplace.sim.robot import Scene

_OBJECT_COLOUR = (0.25, 0.45, 0.85, 1.0)


class FrameRenderer:
    """One scene reused for every frame of an object's plan."""

    def __init__(self, obj, width: int = 480, height: int = 360, base=None):
        self.scene = Scene(base=base)
        client = self.scene.client
        self.body = self.scene.world.add_object(obj, visual=True)
        client.changeVisualShape(self.body.uid, -1, rgbaColor=_OBJECT_COLOUR)
        self.width, self.height = width, height

    def close(self) -> None:
        self.scene.close()

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def render(self, object_rotation, object_position, joints, opening: float, path: Path,
               target=None) -> Path:
        """Set the object pose, the arm (7 joints) and the finger opening; write a PNG."""
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        self.scene.world.set_pose(self.body, np.asarray(object_rotation),
                                  np.asarray(object_position))
        if joints is not None:
            self.scene.set_arm(joints)
        self.scene.set_fingers(opening)
        client = self.scene.client
        target = np.asarray(object_position) if target is None else np.asarray(target)
        view = client.computeViewMatrix(cameraEyePosition=list(target + [0.30, -0.38, 0.24]),
                                        cameraTargetPosition=list(target + [-0.04, 0, 0.04]),
                                        cameraUpVector=[0, 0, 1])
        projection = client.computeProjectionMatrixFOV(fov=50, aspect=self.width / self.height,
                                                       nearVal=0.05, farVal=5.0)
        _, _, rgba, _, _ = client.getCameraImage(self.width, self.height, view, projection,
                                                 renderer=pybullet.ER_TINY_RENDERER,
                                                 lightDirection=[0.4, -0.6, 1.0])
        image = np.asarray(rgba, dtype=np.uint8).reshape(self.height, self.width, 4)[..., :3]
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        plt.imsave(path, image)
        return path
