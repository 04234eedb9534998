"""Simulated depth cameras and their fusion into one object cloud (paper Sec. III).

Cameras follow the OpenCV convention (x right, y down, z forward, pinhole intrinsics);
PyBullet's OpenGL matrices are derived from them here and nowhere else. Depth is rendered
by PyBullet's software renderer from the object's *visual* mesh, so the cloud shows the
real (non-convex) surface. Back-projection is the plain pinhole model of
:mod:`stableplace.perception.frames`; :meth:`Intrinsics.pinhole` gives the intrinsics that
the rendered images actually follow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stableplace.geometry.pose import Pose
from stableplace.perception.frames import (DepthFrame, PinholeIntrinsics, back_project,
                                           depth_edges)
# Through world.py, which silences what PyBullet prints when it is first imported.
from stableplace.sim.world import Body, World, pybullet

#: OpenCV camera axes expressed in OpenGL camera axes (and back): y and z flip.
_CV_TO_GL = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics; defaults are close to an Intel RealSense D435 at 640×480."""

    width: int = 640
    height: int = 480
    fx: float = 615.0
    fy: float = 615.0
    cx: float = 320.0
    cy: float = 240.0
    near: float = 0.05
    far: float = 2.0

    def opengl_projection(self) -> list[float]:
        """PyBullet projection matrix (column-major) that reproduces these intrinsics."""
        w, h, n, f = self.width, self.height, self.near, self.far
        proj = np.array([
            [2 * self.fx / w, 0.0, 1.0 - 2 * self.cx / w, 0.0],
            [0.0, 2 * self.fy / h, 2 * self.cy / h - 1.0, 0.0],
            [0.0, 0.0, -(f + n) / (f - n), -2 * f * n / (f - n)],
            [0.0, 0.0, -1.0, 0.0],
        ])
        return proj.T.ravel().tolist()

    def pinhole(self) -> PinholeIntrinsics:
        """The plain pinhole intrinsics that PyBullet's rendered images follow.

        Measured, not guessed: PyBullet's TinyRenderer samples pixel (u, v) at image
        coordinates (u, v + 1) of the model of :meth:`opengl_projection`, i.e. at (u, v) of
        a pinhole whose cy is one pixel less. With that cy a rendered box back-projects
        onto its faces to within 1 µm (tests/test_observe.py, tests/test_frames.py), so
        written frames need no offset, as a real camera's do not.
        """
        return PinholeIntrinsics(self.width, self.height, self.fx, self.fy, self.cx,
                                 self.cy - 1.0)

    def linear_depth(self, buffer: np.ndarray) -> np.ndarray:
        """Metric depth along the optical axis from OpenGL's non-linear depth buffer."""
        n, f = self.near, self.far
        return f * n / (f - (f - n) * buffer)


@dataclass(frozen=True)
class DepthNoise:
    """A simple structured-light noise model, off unless ``enabled``.

    Gaussian noise whose standard deviation grows with the square of the depth
    (σ = sigma_base + sigma_quadratic · z²), quantisation of depth to ``quantum`` metres,
    and a share ``dropout`` of pixels lost at random. Whole frames
    (:func:`render_frame`) also lose the pixels next to a depth step larger than
    ``edge_jump`` × the depth, as structured-light sensors do at object edges.
    """

    enabled: bool = False
    sigma_base: float = 3e-4        # m
    sigma_quadratic: float = 2e-3   # 1/m, i.e. 0.3 mm + 0.3 mm at 0.4 m
    quantum: float = 1e-4           # m
    dropout: float = 0.02
    edge_jump: float = 0.02

    def apply(self, depth: np.ndarray, valid: np.ndarray, rng: np.random.Generator
              ) -> tuple[np.ndarray, np.ndarray]:
        if not self.enabled:
            return depth, valid
        sigma = self.sigma_base + self.sigma_quadratic * depth ** 2
        noisy = depth + rng.standard_normal(depth.shape) * sigma
        if self.quantum > 0:
            noisy = np.round(noisy / self.quantum) * self.quantum
        kept = valid & (rng.random(depth.shape) >= self.dropout)
        return noisy, kept


@dataclass(frozen=True)
class CameraPose:
    """Camera-to-world pose in the OpenCV convention."""

    rotation: np.ndarray   # (3, 3) columns: camera x, y, z axes in the world
    position: np.ndarray   # (3,)

    @classmethod
    def look_at(cls, eye, target, up=(0.0, 0.0, 1.0)) -> CameraPose:
        eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
        forward = target - eye
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, up)
        if np.linalg.norm(right) < 1e-9:  # looking straight down: any horizontal x axis
            right = np.cross(forward, [0.0, 1.0, 0.0])
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        return cls(np.stack([right, down, forward], axis=1), eye)

    def as_pose(self) -> Pose:
        """The camera → world :class:`Pose`."""
        return Pose(self.rotation, self.position)

    def opengl_view(self) -> list[float]:
        """PyBullet view matrix (column-major world → OpenGL camera)."""
        rotation_gl = self.rotation @ _CV_TO_GL
        view = np.eye(4)
        view[:3, :3] = rotation_gl.T
        view[:3, 3] = -rotation_gl.T @ self.position
        return view.T.ravel().tolist()


def render_depth(world: World, intrinsics: Intrinsics, pose: CameraPose
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Metric depth image (H, W) and segmentation mask (H, W) of body ids (−1: nothing)."""
    _, _, _, depth_buffer, segmentation = world.client.getCameraImage(
        intrinsics.width, intrinsics.height, viewMatrix=pose.opengl_view(),
        projectionMatrix=intrinsics.opengl_projection(), renderer=pybullet.ER_TINY_RENDERER)
    depth_buffer = np.asarray(depth_buffer, dtype=float).reshape(intrinsics.height,
                                                                 intrinsics.width)
    body_ids = np.asarray(segmentation).reshape(intrinsics.height, intrinsics.width)
    return intrinsics.linear_depth(depth_buffer), body_ids


def object_points(world: World, body: Body, intrinsics: Intrinsics, pose: CameraPose,
                  noise: DepthNoise, rng: np.random.Generator) -> np.ndarray:
    """Points of ``body`` seen by one camera, in the world frame (table pixels removed)."""
    depth, body_ids = render_depth(world, intrinsics, pose)
    valid = (body_ids == body.uid) & (depth < intrinsics.far * 0.999)
    depth, valid = noise.apply(depth, valid, rng)
    return pose.as_pose().apply(back_project(depth, intrinsics.pinhole(), valid))


def render_frame(world: World, intrinsics: Intrinsics, pose: CameraPose, noise: DepthNoise,
                 rng: np.random.Generator) -> DepthFrame:
    """One camera's depth frame of the whole scene (table and every body), as a real
    sensor would give it: depth 0 where nothing is within ``intrinsics.far``, and with
    ``noise`` enabled its artefacts plus holes at depth edges."""
    depth, _ = render_depth(world, intrinsics, pose)
    valid = depth < intrinsics.far * 0.999
    edges = depth_edges(np.where(valid, depth, 0.0), noise.edge_jump)
    depth, valid = noise.apply(depth, valid, rng)
    if noise.enabled:
        valid &= ~edges
    return DepthFrame(np.where(valid, depth, 0.0), intrinsics.pinhole(), pose.as_pose())
