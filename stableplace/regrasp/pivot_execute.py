"""Execution of a pivot (:mod:`stableplace.regrasp.pivot`) in simulation, by the arm of an
:class:`~stableplace.regrasp.execute.Executor`: nothing joins hand and part but the pads'
friction (lateral and spinning, :mod:`stableplace.sim.robot`); the grip force is the
fingers' motor force limit.

The hand comes down onto the grasp from above, closes with the plan's first (firm) grip
force, follows the plan's TCP path (short joint segments between IK solutions of
consecutive TCP poses, each seeded with the one before, tracked by position control at
the Panda's joint torques), the fingers' force limit set to the plan's grip force of each
waypoint (it drops where the loose part begins), opens slowly and rises. While the grip
is firm and the pivot end is off the table, the rest of the path is lowered a little
(see :func:`execute_pivot`). Every few physics steps the run records what the part
does: its turn about the pivot axis, whether it touches the table and the fingers, and
whether any link of the hand touches the table.

Frames: world (z up, table z = 0); poses object → world; TCP ``panda_grasptarget``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from stableplace.geometry.rotations import (
    angle_between,
    gravity_direction,
    pose_matrix,
    rotation_about_z,
)
from stableplace.regrasp.pivot import PivotPlan
from stableplace.regrasp.trajectory import ik_near
from stableplace.sim.rest import RestConfig, settle
from stableplace.sim.robot import MAX_OPENING


@dataclass(frozen=True)
class PivotExecutionConfig:
    cartesian_speed: float = 0.02     # m/s of the TCP along the pivot arc
    approach_height: float = 0.05     # m above the grasp where the final descent starts
    grip_time: float = 0.5            # s the fingers take to close before the turn
    open_time: float = 0.6            # s to open after the turn
    rise_height: float = 0.06         # m straight up after releasing
    #: rad: consecutive IK solutions along the arc that differ more are another branch
    max_joint_jump: float = 0.3
    sample_every: int = 8             # physics steps between two records of the part
    #: the part at rest with its gravity direction this near the end pose's: done
    end_tolerance_deg: float = 10.0
    press_step: float = 5e-4          # m lower per waypoint while the firm part is off the table
    max_press: float = 2e-3           # m, at most


@dataclass
class PivotOutcome:
    ok: bool
    reason: str                       # "" when ok
    #: (K, 5) per record along the arc: planned angle (rad), turn of the part about the
    #: axis (rad, from its start pose), part touches table (0/1), part touches a finger,
    #: hand touches table
    turn: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    hand_touched_table: bool = False
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    #: rad: the final pose's angle from the plan's end pose, and the angle between the
    #: rotation from start to end and the planned axis
    end_error: float = float("nan")
    axis_error: float = float("nan")
    touching_fingers_at_rest: bool = False
    sim_time: float = 0.0
    #: rad between the final pose's gravity direction and the end pose's (object frame):
    #: off the face the pivot was for
    face_error: float = float("nan")

    def to_dict(self) -> dict:
        return {"ok": self.ok, "reason": self.reason,
                "hand_touched_table": self.hand_touched_table,
                "touching_fingers_at_rest": self.touching_fingers_at_rest,
                "end_error_deg": round(float(np.rad2deg(self.end_error)), 3),
                "face_error_deg": round(float(np.rad2deg(self.face_error)), 3),
                "axis_error_deg": round(float(np.rad2deg(self.axis_error)), 3),
                "table_contact_fraction": round(float(self.turn[:, 2].mean()), 4)
                if len(self.turn) else None,
                "final_turn_deg": round(float(np.rad2deg(self.turn[-1, 1])), 3)
                if len(self.turn) else None,
                "object_rotation": np.round(self.rotation, 8).tolist(),
                "object_position": np.round(self.position, 8).tolist(),
                "sim_time": round(self.sim_time, 3)}


def turn_about(start: np.ndarray, now: np.ndarray, axis: np.ndarray) -> tuple[float, float]:
    """(signed angle of the rotation start → now about the unit ``axis``, radians, in
    [−π, π]; angle between that rotation's own axis, either sense, and ``axis``).
    ``start``, ``now``: 3×3 object → world."""
    rotvec = Rotation.from_matrix(np.asarray(now) @ np.asarray(start).T).as_rotvec()
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-9:
        return 0.0, 0.0
    along = float(rotvec @ axis) / angle
    return float(np.copysign(angle, along)), float(np.arccos(min(1.0, abs(along))))


def table_motion(planned: np.ndarray, tracked: np.ndarray) -> np.ndarray:
    """4×4 world motion from the ``planned`` start pose of a pivot to the ``tracked`` one
    (both 4×4 object → world), kept to a turn about the vertical and a shift along the
    table: the pivot's arc follows the part as it lies, and a tracker's tilt noise does
    not tip the arc."""
    relative = tracked @ np.linalg.inv(planned)
    x = relative[:3, 0]
    yaw = float(np.arctan2(x[1], x[0]))
    motion = np.eye(4)
    motion[:3, :3] = rotation_about_z(yaw)
    # Keep the part's centre (its start position's image) where the tracker sees it.
    centre = planned[:3, 3]
    motion[:2, 3] = (tracked[:3, 3] - motion[:3, :3] @ centre)[:2]
    return motion


def joint_path(planning, plan: PivotPlan, rng: np.random.Generator,
               max_jump: float = 0.3) -> list[np.ndarray] | None:
    """Joint configurations of the plan's TCP path (kinematic, in the ``planning``
    scene): IK of the first pose from scratch, each next one seeded with the one before;
    None when some pose has no solution within ``max_jump`` radians of the previous (a
    pivot's arc leaves the arm's reach or needs another IK branch midway)."""
    tcp = plan.tcp_path
    q = planning.solve_ik(tcp[0, :3, :3], tcp[0, :3, 3], rng)
    if q is None:
        return None
    path = [q]
    for pose in tcp[1:]:
        q = ik_near(planning, pose[:3, :3], pose[:3, 3], path[-1])
        if q is None or np.max(np.abs(q - path[-1])) > max_jump:
            return None
        path.append(q)
    return path


def execute_pivot(executor, plan: PivotPlan, config: PivotExecutionConfig | None = None
                  ) -> PivotOutcome:
    """Run ``plan`` with ``executor`` (:class:`~stableplace.regrasp.execute.Executor`; the
    part lies at the plan's start pose, the hand anywhere clear of it)."""
    config = config or PivotExecutionConfig()
    scene, world = executor.scene, executor.scene.world
    start_time = world.sim_time
    start_rotation, start_position = executor.object_pose()
    plan = plan.moved(table_motion(plan.start_pose, pose_matrix(start_rotation,
                                                                 start_position)))
    force = float(plan.grip_forces[0])
    tcp = plan.tcp_path
    up = np.array([0.0, 0.0, 1.0])

    def fail(reason: str) -> PivotOutcome:
        rotation, position = executor.object_pose()
        return PivotOutcome(False, reason, rotation=rotation, position=position,
                            sim_time=world.sim_time - start_time)

    path = joint_path(executor.planning, plan, executor.rng, config.max_joint_jump)
    if path is None:
        return fail("IK failed along the pivot arc")
    # Down onto the grasp from above, open to the pre-grasp width.
    executor._fingers(plan.grasp.opening, force)
    # Above the grasp: near the grasp's configuration if IK finds one there, else any
    # (the transit goes there checked; the straight descent is what must be short).
    above = tcp[0, :3, 3] + config.approach_height * up
    q_above = executor._ik_near(tcp[0, :3, :3], above, path[0])
    if q_above is None:
        q_above = executor.planning.solve_ik(tcp[0, :3, :3], above, executor.rng,
                                             seeds=(path[0],))
    if q_above is None:
        return fail("IK failed above the pivot's grasp")
    executor._transit(scene.arm(), q_above, avoid_part=True)
    executor.move(path[0], duration=config.approach_height / config.cartesian_speed)
    executor._fingers(0.0, force)
    executor.wait(config.grip_time)
    if not executor._held():
        return fail("the fingers closed on nothing")
    records, hand_hit = [], False
    timestep = world.physics.timestep
    firm = plan.grip_forces == plan.grip_forces[0]
    firm_end = int(np.flatnonzero(firm)[-1])
    # Where the cloud's profile is a little off the part's, the firm grip lifts the
    # pivot end off the table (a cloud 1 mm longer than the part lifts it by up to 1 mm
    # at 90°). A wrist sensor feels the weight come off the edge: while it is off, the
    # rest of the path is lowered by a little more (``press_step``, up to
    # ``max_press``), and in the loose part that offset is taken back gradually.
    press, q_prev = 0.0, path[0]
    for k in range(1, len(tcp)):
        distance = float(np.linalg.norm(tcp[k, :3, 3] - tcp[k - 1, :3, 3]))
        steps = max(1, int(round(distance / config.cartesian_speed / timestep)))
        if k <= firm_end and not executor._object_touches_table():
            press = min(config.max_press, press + config.press_step)
        elif k > firm_end:
            press *= max(0.0, (len(tcp) - 1 - k)) / max(1, len(tcp) - k)
        q0, q1 = q_prev, path[k]
        if press > 0:
            lowered = executor._ik_near(tcp[k, :3, :3], tcp[k, :3, 3] - press * up, q_prev)
            if lowered is not None and np.max(np.abs(lowered - q_prev)) <= config.max_joint_jump:
                q1 = lowered
        q_prev = q1
        if plan.grip_forces[k] != plan.grip_forces[k - 1]:
            executor._fingers(0.0, float(plan.grip_forces[k]))
        for n in range(1, steps + 1):
            executor._hold(q0 + (q1 - q0) * n / steps)
            world.step()
            if n % config.sample_every == 0 or n == steps:
                hit = executor._hand_touches_table()
                hand_hit |= hit
                planned = plan.angles[k - 1] + (plan.angles[k] - plan.angles[k - 1]) * n / steps
                rotation, _ = executor.object_pose()
                turned, _ = turn_about(start_rotation, rotation, plan.axis)
                records.append((planned, turned, float(executor._object_touches_table()),
                                float(executor._held()), float(hit)))

    # Let go: open slowly, rise, let the part come to rest.
    current = scene.opening()
    for k in range(1, 13):
        executor._fingers(current + (MAX_OPENING - current) * k / 12,
                          float(plan.grip_forces[-1]))
        executor.wait(config.open_time / 12)
        hand_hit |= executor._hand_touches_table()
    rotation, position = scene.tcp_pose()
    executor._cartesian(rotation, position + config.rise_height * up, scene.arm(),
                        2 * config.cartesian_speed)
    settle(world, executor.body, RestConfig(max_time=3.0))
    rotation, position = executor.object_pose()
    end = plan.end_pose[:3, :3]
    relative = rotation @ end.T
    end_error = float(np.arccos(np.clip((np.trace(relative) - 1) / 2, -1.0, 1.0)))
    # The face it rests on is what the pivot is for; a yaw on landing is no failure.
    face_error = float(angle_between(gravity_direction(rotation), gravity_direction(end)))
    _, axis_error = turn_about(start_rotation, rotation, plan.axis)
    touching = executor._held()
    turn = np.array(records)
    reason = ""
    if face_error > np.deg2rad(config.end_tolerance_deg):
        reason = (f"the part came to rest {np.rad2deg(face_error):.0f}° from the face the "
                  "pivot was for")
    elif touching:
        reason = "the part still touches a finger after the release"
    elif not executor._object_touches_table():
        reason = "the part does not rest on the table"
    elif hand_hit:
        reason = "the hand touched the table"
    return PivotOutcome(not reason, reason, turn, hand_hit, rotation, position, end_error,
                        axis_error, touching, world.sim_time - start_time, face_error)
