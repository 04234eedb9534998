"""The Panda's arm as a kinematic chain in numpy: forward kinematics, Jacobians and a
damped-least-squares IK, each for a whole batch of configurations at once.

Read from the same URDF PyBullet loads (:data:`stableplace.sim.robot.PANDA_URDF`): the
fixed origins of the joints from ``panda_link0`` (the robot base) to the TCP link
``panda_grasptarget``, and the axes of its seven revolute joints. Poses are 4×4 in the
base frame, metres and radians.

Why: the planner's feasibility checks solve IK for hundreds of grasps per placement,
one PyBullet call after another (3 calls of 100 iterations each per try). The batch here
solves all of a placement's grasps in one loop of numpy steps
(:meth:`stableplace.sim.robot.Scene.solve_ik_batch`). Its forward kinematics agrees with
PyBullet's to 1e-7 m (tests/test_kinematics.py); the planner checks each configuration it
keeps in PyBullet (collisions, and the grasp's TCP against its target).
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from stableplace.errors import StableplaceError


def _origin_matrix(element) -> np.ndarray:
    """4×4 of a URDF ``<origin xyz rpy>`` (absent: identity); rpy is fixed-axis x, y, z."""
    matrix = np.eye(4)
    if element is None:
        return matrix
    xyz = [float(v) for v in element.get("xyz", "0 0 0").split()]
    rpy = [float(v) for v in element.get("rpy", "0 0 0").split()]
    matrix[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    matrix[:3, 3] = xyz
    return matrix


@dataclass(frozen=True)
class Chain:
    """A serial chain: before each revolute joint k a fixed transform ``origins[k]``
    (4×4), then a turn by q_k about ``axes[k]`` (unit, in the joint frame), and after the
    last one the fixed ``tip`` transform to the end link. ``lower``/``upper``: the
    joints' limits (radians)."""

    origins: np.ndarray        # (J, 4, 4)
    axes: np.ndarray           # (J, 3)
    tip: np.ndarray            # (4, 4)
    lower: np.ndarray          # (J,)
    upper: np.ndarray          # (J,)

    @classmethod
    def from_urdf(cls, path: str, root: str, end: str) -> Chain:
        """The chain of joints from link ``root`` to link ``end`` of a URDF file; fixed
        joints fold into the neighbouring transforms."""
        joints = {j.find("child").get("link"): j
                  for j in ElementTree.parse(path).getroot().iter("joint")}
        path_joints = []
        link = end
        while link != root:
            if link not in joints:
                raise StableplaceError(f"{path}: no chain of joints from {root} to {end}")
            path_joints.append(joints[link])
            link = joints[link].find("parent").get("link")
        origins, axes, lower, upper = [], [], [], []
        pending = np.eye(4)
        for joint in reversed(path_joints):
            pending = pending @ _origin_matrix(joint.find("origin"))
            kind = joint.get("type")
            if kind == "fixed":
                continue
            if kind not in ("revolute", "continuous"):
                raise StableplaceError(f"{path}: joint {joint.get('name')} is {kind}")
            axis = np.array([float(v) for v in joint.find("axis").get("xyz").split()])
            limit = joint.find("limit")
            origins.append(pending)
            axes.append(axis / np.linalg.norm(axis))
            lower.append(float(limit.get("lower", -np.pi)) if limit is not None else -np.pi)
            upper.append(float(limit.get("upper", np.pi)) if limit is not None else np.pi)
            pending = np.eye(4)
        return cls(np.array(origins), np.array(axes), pending, np.array(lower),
                   np.array(upper))

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For (B, J) configurations: the (B, 4, 4) end-link poses and the (B, 6, J)
        geometric Jacobians (rows: linear velocity of the end link's origin, then angular
        velocity, both in the chain's root frame)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        count, joints = q.shape
        # Rotations and translations apart: 3×3 products are cheaper than 4×4 ones.
        rotation = np.broadcast_to(np.eye(3), (count, 3, 3))
        position = np.zeros((count, 3))
        axes_world = np.zeros((count, joints, 3))
        points = np.zeros((count, joints, 3))
        for k in range(joints):
            origin = self.origins[k]
            position = position + rotation @ origin[:3, 3]
            rotation = rotation @ origin[:3, :3]
            axes_world[:, k] = rotation @ self.axes[k]
            points[:, k] = position
            rotation = rotation @ _turns(self.axes[k], q[:, k])
        pose = np.zeros((count, 4, 4))
        pose[:, :3, :3] = rotation @ self.tip[:3, :3]
        pose[:, :3, 3] = position + rotation @ self.tip[:3, 3]
        pose[:, 3, 3] = 1.0
        linear = _cross(axes_world, pose[:, None, :3, 3] - points)
        jacobian = np.concatenate([linear, axes_world], axis=2).transpose(0, 2, 1)
        return pose, jacobian

    def solve(self, targets: np.ndarray, seeds: np.ndarray, iterations: int = 80,
              position_tolerance: float = 1e-5, angle_tolerance: float = 1e-4,
              damping: float = 0.02, max_step: float = 0.3, patience: int = 8
              ) -> tuple[np.ndarray, np.ndarray]:
        """Damped least squares from each seed towards each target pose ((B, 4, 4),
        root frame), joints clipped to their limits after every step.

        Returns (B, J) configurations and a (B,) mask of those that reached their target
        within ``position_tolerance`` (m) and ``angle_tolerance`` (rad); the others are
        where the iterations stopped (a limit, a singularity, out of reach: no row goes
        on after ``patience`` iterations without its error shrinking by 1 %)."""
        targets = np.asarray(targets, dtype=float)
        q = np.clip(np.array(seeds, dtype=float, ndmin=2), self.lower, self.upper)
        done = np.zeros(len(q), dtype=bool)
        active = np.arange(len(q))
        best = np.full(len(q), np.inf)          # smallest error so far, per row
        stalled = np.zeros(len(q), dtype=int)   # iterations since it last shrank by 1 %
        eye = np.eye(6) * damping ** 2
        for _ in range(iterations):
            if len(active) == 0:
                break
            pose, jacobian = self.forward(q[active])
            error_position = targets[active, :3, 3] - pose[:, :3, 3]
            error_rotation = rotation_errors(targets[active, :3, :3], pose[:, :3, :3])
            reached = (np.linalg.norm(error_position, axis=1) <= position_tolerance) & \
                (np.linalg.norm(error_rotation, axis=1) <= angle_tolerance)
            done[active[reached]] = True
            # Rows pinned at a joint limit or out of reach stop shrinking their error:
            # they are dropped after ``patience`` iterations (they failed).
            size = np.linalg.norm(error_position, axis=1) + 0.1 * np.linalg.norm(
                error_rotation, axis=1)
            better = size < 0.99 * best[active]
            best[active] = np.minimum(best[active], size)
            stalled[active] = np.where(better, 0, stalled[active] + 1)
            keep = ~reached & (stalled[active] < patience)
            active, jacobian = active[keep], jacobian[keep]
            if len(active) == 0:
                break
            error = np.concatenate([error_position[keep], error_rotation[keep]], axis=1)
            normal = jacobian @ jacobian.transpose(0, 2, 1) + eye
            step = np.einsum("bji,bj->bi", jacobian,
                             np.linalg.solve(normal, error[..., None])[..., 0])
            # Far from the target the linearisation is poor: shorter steps there.
            scale = np.minimum(1.0, max_step / np.maximum(np.abs(step).max(axis=1), 1e-12))
            q[active] = np.clip(q[active] + scale[:, None] * step, self.lower, self.upper)
        return q, done


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b over the last axis (np.cross's checks cost more than the product here)."""
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _turns(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(B, 3, 3) rotations by ``angles`` (B,) about one unit ``axis`` (Rodrigues)."""
    skew = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]],
                     [-axis[1], axis[0], 0.0]])
    sin, cos = np.sin(angles)[:, None, None], np.cos(angles)[:, None, None]
    return np.eye(3) + sin * skew + (1.0 - cos) * (skew @ skew)


def rotation_errors(targets: np.ndarray, current: np.ndarray) -> np.ndarray:
    """(B, 3) rotation vectors (axis × angle, root frame) that turn each of the (B, 3, 3)
    ``current`` rotations onto its ``targets``: log(target · currentᵀ)."""
    error = targets @ current.transpose(0, 2, 1)
    vee = 0.5 * np.stack([error[:, 2, 1] - error[:, 1, 2], error[:, 0, 2] - error[:, 2, 0],
                          error[:, 1, 0] - error[:, 0, 1]], axis=1)          # sin θ · axis
    cosine = 0.5 * (np.trace(error, axis1=1, axis2=2) - 1.0)
    sine = np.linalg.norm(vee, axis=1)
    angle = np.arctan2(sine, cosine)          # arccos loses the small angles
    out = vee * np.where(sine > 1e-9, angle / np.maximum(sine, 1e-12), 1.0)[:, None]
    # Near a half turn sin θ carries no axis: scipy's conversion there.
    wide = angle > 2.5
    if wide.any():
        out[wide] = Rotation.from_matrix(error[wide]).as_rotvec()
    return out


@functools.lru_cache(maxsize=4)
def panda_arm(path: str) -> Chain:
    """The arm of the Panda URDF at ``path``: ``panda_link0`` → ``panda_grasptarget``."""
    return Chain.from_urdf(path, "panda_link0", "panda_grasptarget")
