"""Execution of pick-and-place steps in simulation: the arm really moves and the object is
held by the fingers' friction only (no constraint ever joins hand and object).

One step: (current) → lift pose above the pick → approach pose → grasp → close the fingers
(position control with a force limit) → lift → transit to the lift pose above the place →
descend to the place pose (a few mm above it) → open → retreat along the approach → wait
until the object rests. Motions are joint-space segments between the planned IK
configurations with a smooth (cosine) time profile, tracked by PyBullet's position control
at the Panda's joint torque limits. Transit segments are checked beforehand for collisions
of the arm with the table, and raised through a high waypoint when needed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stableplace.geometry.rotations import geodesic_distance, pose_matrix
from stableplace.regrasp.planner import Step
from stableplace.regrasp.scene import (ARM_EFFORT, ARM_JOINTS, FINGER_JOINTS, HOME, MAX_OPENING,
                                       Scene)
from stableplace.sim.rest import RestConfig, settle
from stableplace.sim.world import Body


@dataclass(frozen=True)
class ExecutionConfig:
    joint_speed: float = 1.2          # rad/s of the fastest joint on a segment
    min_segment_time: float = 0.25    # s
    grip_force: float = 40.0          # N per finger (the Panda hand: 70 N continuous)
    grip_time: float = 0.4            # s to close
    release_time: float = 0.3
    place_clearance: float = 0.003    # m: the object is released this far above its pose
    slip_distance: float = 0.01       # m of object motion in the hand that counts as a slip
    slip_angle_deg: float = 15.0
    high_waypoint: float = 0.25       # m: TCP height of the detour when a transit collides


@dataclass
class StepOutcome:
    ok: bool
    reason: str                       # "" when ok
    rotation: np.ndarray              # object pose after the step (object → world)
    position: np.ndarray
    sim_time: float

    def to_dict(self) -> dict:
        return {"ok": self.ok, "reason": self.reason,
                "object_rotation": np.round(self.rotation, 8).tolist(),
                "object_position": np.round(self.position, 8).tolist(),
                "sim_time": round(self.sim_time, 3)}


class Executor:
    """Drives the Panda of an execution scene that holds the real object ``body``."""

    def __init__(self, scene: Scene, body: Body, planning: Scene,
                 config: ExecutionConfig | None = None):
        self.scene, self.body, self.planning = scene, body, planning
        self.config = config or ExecutionConfig()
        self.client = scene.client
        self._fingers(MAX_OPENING, force=self.config.grip_force)
        self._hold(self.scene.arm())

    # -- low level ----------------------------------------------------------------------
    def _hold(self, q) -> None:
        self.client.setJointMotorControlArray(
            self.scene.robot, ARM_JOINTS, self.client.POSITION_CONTROL,
            targetPositions=list(map(float, q)), forces=list(ARM_EFFORT))

    def _fingers(self, opening: float, force: float) -> None:
        half = float(np.clip(opening / 2.0, 0.0, 0.04))
        self.client.setJointMotorControlArray(
            self.scene.robot, FINGER_JOINTS, self.client.POSITION_CONTROL,
            targetPositions=[half, half], forces=[force, force])

    def move(self, q_target) -> None:
        """Joint-space segment from the current configuration, cosine time profile."""
        q_start = self.scene.arm()
        q_target = np.asarray(q_target, dtype=float)
        duration = max(self.config.min_segment_time,
                       float(np.max(np.abs(q_target - q_start))) / self.config.joint_speed)
        steps = max(1, int(round(duration / self.scene.world.physics.timestep)))
        for k in range(1, steps + 1):
            alpha = 0.5 - 0.5 * np.cos(np.pi * k / steps)
            self._hold(q_start + alpha * (q_target - q_start))
            self.scene.world.step()
        self.scene.world.step(int(0.05 / self.scene.world.physics.timestep))

    def wait(self, seconds: float) -> None:
        self.scene.world.step(max(1, int(round(seconds / self.scene.world.physics.timestep))))

    def object_in_hand(self) -> np.ndarray:
        """4×4 pose of the object in the TCP frame (what a slip changes)."""
        rotation, position = self.scene.world.pose(self.body)
        tcp_rotation, tcp = self.scene.tcp_pose()
        return np.linalg.inv(pose_matrix(tcp_rotation, tcp)) @ pose_matrix(rotation, position)

    def _slipped(self, before: np.ndarray) -> bool:
        after = self.object_in_hand()
        return (np.linalg.norm(after[:3, 3] - before[:3, 3]) > self.config.slip_distance
                or geodesic_distance(after[:3, :3], before[:3, :3])
                > np.deg2rad(self.config.slip_angle_deg))

    def _transit(self, q_from, q_to) -> None:
        """A joint segment, raised through a high waypoint if the straight one would hit
        the table (checked kinematically in the planning scene)."""
        if self.planning.path_collision(q_from, q_to, table_margin=0.002) is not None:
            middle = HOME
            self.move(middle)
        self.move(q_to)

    # -- one step -------------------------------------------------------------------
    def pick_and_place(self, step: Step) -> StepOutcome:
        start_time = self.scene.world.sim_time
        pick, place, grasp = step.pick_solution, step.place_solution, step.grasp

        def outcome(ok: bool, reason: str = "") -> StepOutcome:
            rotation, position = self.scene.world.pose(self.body)
            return StepOutcome(ok, reason, rotation, position,
                               self.scene.world.sim_time - start_time)

        self._fingers(grasp.opening, self.config.grip_force)
        self._transit(self.scene.arm(), pick.q_lift)
        self.move(pick.q_approach)
        self.move(pick.q_grasp)
        self._fingers(0.0, self.config.grip_force)
        self.wait(self.config.grip_time)
        if self.scene.opening() < 0.2 * grasp.width:
            return outcome(False, "grasp missed: the fingers closed on nothing")
        held = self.object_in_hand()
        height_before = self.scene.world.pose(self.body)[1][2]
        self.move(pick.q_lift)
        if self.scene.world.pose(self.body)[1][2] - height_before < 0.5 * 0.10 \
                or self._slipped(held):
            return outcome(False, "object slipped during the lift")
        held = self.object_in_hand()
        self._transit(pick.q_lift, place.q_lift)
        if self._slipped(held):
            return outcome(False, "object slipped during transit")
        release = place.q_grasp
        tcp_rotation, tcp = self.planning.forward(place.q_grasp)
        q_high = self.planning.solve_ik(tcp_rotation, tcp + [0, 0, self.config.place_clearance],
                                        np.random.default_rng(0), seeds=(place.q_grasp,),
                                        restarts=0)
        if q_high is not None:
            release = q_high
        self.move(release)
        self._fingers(grasp.opening, self.config.grip_force)
        self.wait(self.config.release_time)
        self.move(place.q_approach)
        settled, _ = settle(self.scene.world, self.body, RestConfig(max_time=4.0))
        return outcome(True, "" if settled else "object still moving after release")
