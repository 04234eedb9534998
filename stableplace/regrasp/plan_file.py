"""The parts of the plan JSON a robot stack replays (docs/plan-format.md): the robot, and
every step's phases with their joint paths and TCP poses, in the table frame and in the
input frame.

The table frame is the planner's world (z up, table z = 0). The input frame is the frame
the user's cloud came in (a camera's, say); ``table_from_input`` (input → table) maps it
onto the table frame; without one the two are the same.
"""

from __future__ import annotations

import numpy as np

from stableplace.geometry.pose import Pose
from stableplace.regrasp.trajectory import MAX_JOINT_STEP, Phase
from stableplace.sim.robot import (
    ARM_JOINT_NAMES,
    FINGER_JOINT_NAMES,
    MAX_OPENING,
    TCP_LINK_NAME,
    Scene,
    base_yaw,
)

#: The URDF the plan's joint names, base and TCP refer to (pybullet_data's, which
#: matches franka_description's panda_link0 … panda_hand plus a TCP link).
URDF = "franka_panda/panda.urdf"


def frame_poses(pose: Pose, table_from_input: Pose | None) -> dict:
    """A pose (child → table) as ``{"table": …, "input": …}``, each :meth:`Pose.to_dict`
    (``quaternion_xyzw``, ``translation``, 4×4 ``matrix``); the input one is
    inverse(``table_from_input``) · pose."""
    to_input = Pose.identity() if table_from_input is None else table_from_input.inverse()
    return {"table": pose.to_dict(), "input": (to_input @ pose).to_dict()}


def robot_dict(scene: Scene, table_from_input: Pose | None) -> dict:
    """The robot as planned: URDF, joint names, base pose in both frames (with its
    position and yaw), TCP link and the joint limits every waypoint keeps."""
    base = frame_poses(scene.base, table_from_input)
    for frame, pose in base.items():
        pose["position"] = pose["translation"]
        pose["yaw_deg"] = round(float(np.rad2deg(base_yaw(Pose.from_dict(pose)))), 6)
    return {"urdf": URDF, "joint_names": list(ARM_JOINT_NAMES),
            "finger_joint_names": list(FINGER_JOINT_NAMES), "tcp_link": TCP_LINK_NAME,
            "base_link": "panda_link0", "base": base,
            "base_position": scene.base_position.tolist(),
            "joint_limits": {"lower": np.round(scene.limits.lower, 6).tolist(),
                             "upper": np.round(scene.limits.upper, 6).tolist()},
            "max_opening_m": MAX_OPENING, "max_joint_step_rad": MAX_JOINT_STEP}


def phase_dict(phase: Phase, table_from_input: Pose | None) -> dict:
    """One phase: its waypoints (radians, 6 decimals), gripper, TCP and object poses at
    its end, what it was checked against and the collision found (None: clear)."""
    gripper = {"opening_before_m": round(phase.opening[0], 6),
               "opening_after_m": round(phase.opening[1], 6)}
    if phase.force is not None:
        gripper["force_n"] = phase.force
    return {"name": phase.name, "waypoints": np.round(phase.waypoints, 6).tolist(),
            "gripper": gripper,
            "tcp_end": frame_poses(Pose.from_matrix(phase.tcp), table_from_input),
            "object_attached": phase.attached,
            "object_end": frame_poses(Pose.from_matrix(phase.object_pose), table_from_input),
            "checked_against": phase.checked, "collision": phase.collision}
