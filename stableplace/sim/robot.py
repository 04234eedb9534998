"""The robot scene: one :class:`~stableplace.sim.world.World` with a Franka Panda beside
the table.

Frames (all right-handed, metres):

* world: z up, the table is the plane z = 0 (docs/concepts.md);
* robot base: the Panda's ``panda_link0``, standing upright on the table (its z axis the
  table's normal) at a position and a yaw about z, :data:`BASE_POSITION` and yaw 0 (axes of
  the world) unless the scene is given another (:func:`base_pose`);
* TCP: the URDF's ``panda_grasptarget`` link, 0.105 m in front of the hand flange, between
  the finger pads. Its z axis is the approach direction (out of the hand, towards the
  fingertips) and its y axis the closing axis along which the fingers move; x = y × z.
  :mod:`stableplace.grasping.candidates` defines grasps in exactly this frame.

The scene composes a World (it never touches PyBullet's module-level client). It serves two
purposes: a kinematic *planning* scene (joint states are reset, nothing is stepped, the object
is an obstacle built from the observed cloud), and a dynamic *execution* scene (the real
object, motors, stepping).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import pybullet
import pybullet_data

from stableplace.geometry.pose import Pose
from stableplace.geometry.rotations import (
    geodesic_distance,
    matrix_to_quat,
    pose_matrix,
    rotation_about_z,
)
from stableplace.sim.world import PhysicsConfig, World, quiet_output

PANDA_URDF = os.path.join(pybullet_data.getDataPath(), "franka_panda", "panda.urdf")
#: Base beside the table, objects start near the world origin, 0.5 m in front of it: far
#: enough that the arm must stretch (approach directions are limited to roughly 70° from
#: vertical), near enough that top-down and tilted grasps are reachable.
BASE_POSITION = (-0.5, 0.0, 0.0)
ARM_JOINTS = tuple(range(7))
#: The URDF's names of :data:`ARM_JOINTS` and :data:`FINGER_JOINTS` (franka_ros's too).
ARM_JOINT_NAMES = tuple(f"panda_joint{k}" for k in range(1, 8))
FINGER_JOINT_NAMES = ("panda_finger_joint1", "panda_finger_joint2")
TCP_LINK_NAME = "panda_grasptarget"
FINGER_JOINTS = (9, 10)
HAND_LINK = 8
TCP_LINK = 11
#: Links whose collisions with the table count (the base link stands on it).
TABLE_CHECKED_LINKS = tuple(range(1, 12))
#: A comfortable configuration above the table, used as the IK rest pose and start.
HOME = np.array([0.0, -0.4, 0.0, -2.3, 0.0, 1.9, 0.785])
ARM_EFFORT = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
MAX_OPENING = 0.08            # both fingers at their 0.04 m limit
FINGER_FRICTION = 2.0         # × object friction 0.5 → 1.0, rubber-like pads
#: Torsional friction of the pads. Rubber pads touch a part over a patch, which resists
#: turning about the contact normal (a soft-finger contact); Bullet's point contacts need
#: it as spinning friction (combined: spin_a·μ_b + spin_b·μ_a → 0.015 m with the part's
#: μ = 0.5). With 1e-3 a T-nut held at its ends swung 10–40° about the closing axis when
#: the hand turned, and re-aiming the place chased the swing; 0.03 is the smallest of
#: 1e-3, 0.01, 0.03, 0.1 with which it stayed within 1° once the hand stood still.
FINGER_SPINNING_FRICTION = 0.03
IK_POSITION_TOLERANCE = 5e-3  # m, forward-kinematics check of every IK answer
IK_ANGLE_TOLERANCE = np.deg2rad(5.0)


def base_pose(position=BASE_POSITION, yaw: float = 0.0) -> Pose:
    """The robot base (``panda_link0`` → world): upright at ``position`` (3,), metres,
    turned by ``yaw`` radians about the world's z axis."""
    return Pose(rotation_about_z(float(yaw)), position)


def base_yaw(base: Pose) -> float:
    """Radians: the yaw about the world's z axis of a base pose's x axis (its
    projection onto the table plane)."""
    x_axis = base.rotation[:, 0]
    return float(np.arctan2(x_axis[1], x_axis[0]))


@dataclass(frozen=True)
class Limits:
    lower: np.ndarray
    upper: np.ndarray

    def clip(self, q: np.ndarray) -> np.ndarray:
        return np.clip(q, self.lower, self.upper)

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(self.lower, self.upper)

    def sample_many(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """(count, 7) configurations drawn uniformly within the limits."""
        return rng.uniform(self.lower, self.upper, (count, len(self.lower)))


class Scene:
    """A World (table z = 0) with the Panda and, optionally, one object or obstacle.

    ``base``: the pose of ``panda_link0`` in the world (:func:`base_pose`; default
    :data:`BASE_POSITION`, yaw 0). Upright: only its yaw is used, from its x axis.
    """

    def __init__(self, physics: PhysicsConfig | None = None, gui: bool = False,
                 base: Pose | None = None):
        self.world = World(physics, gui=gui)
        self.client = self.world.client
        base = base_pose() if base is None else base_pose(base.translation, base_yaw(base))
        #: ``panda_link0`` → world, upright.
        self.base = base
        with quiet_output():
            self.robot = self.client.loadURDF(PANDA_URDF, list(map(float, base.translation)),
                                              base.quaternion_xyzw.tolist(),
                                              useFixedBase=True)
        self.base_position = np.array(base.translation)
        self.base_yaw = base_yaw(base)          # radians about the world's z axis
        info = [self.client.getJointInfo(self.robot, j) for j in ARM_JOINTS]
        self.limits = Limits(np.array([i[8] for i in info]), np.array([i[9] for i in info]))
        # IK needs null-space arrays over all movable joints (7 arm + 2 fingers).
        self._ik_lower = list(self.limits.lower) + [0.0, 0.0]
        self._ik_upper = list(self.limits.upper) + [0.04, 0.04]
        self._ik_range = [u - l for l, u in zip(self._ik_lower, self._ik_upper)]
        for finger in FINGER_JOINTS:
            self.client.changeDynamics(self.robot, finger, lateralFriction=FINGER_FRICTION,
                                       spinningFriction=FINGER_SPINNING_FRICTION)
        # The real hand moves both fingers through one mechanism. Two independent
        # force-limited fingers are in neutral balance: a held part drifts along the
        # closing axis with both fingers. A gear constraint (ratio −1) couples them.
        coupling = self.client.createConstraint(
            self.robot, FINGER_JOINTS[0], self.robot, FINGER_JOINTS[1], pybullet.JOINT_GEAR,
            [1, 0, 0], [0, 0, 0], [0, 0, 0])
        self.client.changeConstraint(coupling, gearRatio=-1, erp=0.1, maxForce=50)
        self.obstacle: int | None = None
        self.set_arm(HOME)
        self.set_fingers(MAX_OPENING)

    # -- lifetime ---------------------------------------------------------------------
    def close(self) -> None:
        self.world.close()

    def __enter__(self) -> Scene:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- kinematic state -------------------------------------------------------------
    def set_arm(self, q) -> None:
        # One call for the seven joints: the planner resets the arm thousands of times.
        self.client.resetJointStatesMultiDof(self.robot, ARM_JOINTS,
                                             [[float(v)] for v in q], [[0.0]] * len(q))

    def set_fingers(self, opening: float) -> None:
        half = float(np.clip(opening / 2.0, 0.0, 0.04))
        for joint in FINGER_JOINTS:
            self.client.resetJointState(self.robot, joint, half, 0.0)

    def arm(self) -> np.ndarray:
        return np.array([s[0] for s in self.client.getJointStates(self.robot, ARM_JOINTS)])

    def opening(self) -> float:
        return float(sum(s[0] for s in self.client.getJointStates(self.robot, FINGER_JOINTS)))

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(rotation, position) of the TCP in the world, from forward kinematics."""
        state = self.client.getLinkState(self.robot, TCP_LINK, computeForwardKinematics=True)
        rotation = np.reshape(self.client.getMatrixFromQuaternion(state[5]), (3, 3))
        return rotation, np.asarray(state[4])

    def forward(self, q) -> tuple[np.ndarray, np.ndarray]:
        self.set_arm(q)
        return self.tcp_pose()

    # -- inverse kinematics -----------------------------------------------------------
    def solve_ik(self, rotation: np.ndarray, position: np.ndarray, rng: np.random.Generator,
                 seeds=(), restarts: int = 3, iterations: int = 3) -> np.ndarray | None:
        """Joint angles that put the TCP at (rotation, position), or None.

        Tries the given seed configurations, then HOME, then ``restarts`` random ones. An
        answer counts only when it lies within the joint limits and forward kinematics puts
        the TCP within 5 mm and 5° of the target. PyBullet's damped least squares starts at
        the current joint state, so each try resets the arm to its seed first and refines
        its own answer ``iterations`` times.
        """
        quat = matrix_to_quat(rotation).tolist()
        target = list(map(float, position))
        starts = [np.asarray(s, dtype=float) for s in seeds] + [HOME]
        starts += [self.limits.sample(rng) for _ in range(restarts)]
        for start in starts:
            q = start
            for _ in range(iterations):
                self.set_arm(q)
                q = np.asarray(self.client.calculateInverseKinematics(
                    self.robot, TCP_LINK, target, quat, lowerLimits=self._ik_lower,
                    upperLimits=self._ik_upper, jointRanges=self._ik_range,
                    restPoses=list(start) + [0.04, 0.04], maxNumIterations=100,
                    residualThreshold=1e-6)[:7])
            if self.reaches(q, rotation, position):
                return q
        return None

    def reaches(self, q: np.ndarray, rotation: np.ndarray, position: np.ndarray) -> bool:
        """Whether ``q`` lies within the joint limits and PyBullet's forward kinematics
        puts the TCP within 5 mm and 5° of (rotation, position); leaves the arm at ``q``
        when within the limits."""
        if np.any(q < self.limits.lower - 1e-6) or np.any(q > self.limits.upper + 1e-6):
            return False
        reached_rotation, reached = self.forward(q)
        return bool(np.linalg.norm(reached - position) <= IK_POSITION_TOLERANCE
                    and geodesic_distance(reached_rotation, rotation) <= IK_ANGLE_TOLERANCE)

    def solve_ik_batch(self, rotations: np.ndarray, positions: np.ndarray,
                       seeds: np.ndarray, rng: np.random.Generator | None = None,
                       restarts: int = 0, iterations: int = 40,
                       restart_iterations: int = 30) -> list[np.ndarray | None]:
        """IK for many TCP targets at once ((B, 3, 3) rotations, (B, 3) positions, world),
        each from its own seed ((B, 7) or one (7,)), then, for those it leaves unsolved,
        from ``restarts`` random configurations each (drawn with ``rng``): the numpy
        damped least squares of :mod:`stableplace.sim.kinematics`, each answer checked
        to 1e-5 m and 1e-4 rad by the chain's forward kinematics, which agrees with
        PyBullet's to 1e-7 m (tests/test_kinematics.py), within the joint limits. None
        where none converged. The arm's joint state is not changed."""
        from stableplace.sim.kinematics import panda_arm
        rotations, positions = np.asarray(rotations, float), np.asarray(positions, float)
        if len(rotations) == 0:
            return []
        chain = panda_arm(PANDA_URDF)
        # World → base frame (upright, turned by its yaw).
        to_base = self.base.rotation.T
        targets = np.tile(np.eye(4), (len(rotations), 1, 1))
        targets[:, :3, :3] = to_base @ rotations
        targets[:, :3, 3] = (positions - self.base_position) @ to_base.T
        seeds = np.broadcast_to(np.asarray(seeds, float), (len(rotations), 7))
        solutions, converged = chain.solve(targets, seeds, iterations=iterations)
        missed = np.flatnonzero(~converged)
        if restarts > 0 and len(missed):
            again, hit = chain.solve(np.repeat(targets[missed], restarts, axis=0),
                                     self.limits.sample_many(rng, len(missed) * restarts),
                                     iterations=restart_iterations)
            again, hit = again.reshape(len(missed), restarts, 7), hit.reshape(-1, restarts)
            for row, index in enumerate(missed):
                if hit[row].any():
                    solutions[index] = again[row, np.argmax(hit[row])]
                    converged[index] = True
        # No PyBullet check of each answer here: the callers set the arm to it for their
        # collision checks, and the grasp's is checked against its target there
        # (feasibility._precise).
        return [q if ok else None for q, ok in zip(solutions, converged)]

    # -- collisions --------------------------------------------------------------------
    def set_obstacle(self, vertices) -> None:
        """Model the object for planning as a static body whose base frame is the object
        frame: the convex hull of ``vertices`` ((N, 3), object frame), or the union of
        the hulls of a list of such arrays (:func:`~stableplace.geometry.convex_pieces.
        convex_pieces`), one link each."""
        if self.obstacle is not None:
            self.client.removeBody(self.obstacle)
        pieces = [vertices] if isinstance(vertices, np.ndarray) else list(vertices)
        shapes = [self.client.createCollisionShape(pybullet.GEOM_MESH,
                                                   vertices=np.asarray(p).tolist())
                  for p in pieces]
        links = len(shapes) - 1
        zero, identity = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]
        self.obstacle = self.client.createMultiBody(
            0.0, shapes[0], basePosition=[0, 0, -1.0], linkMasses=[0.0] * links,
            linkCollisionShapeIndices=shapes[1:], linkVisualShapeIndices=[-1] * links,
            linkPositions=[zero] * links, linkOrientations=[identity] * links,
            linkInertialFramePositions=[zero] * links,
            linkInertialFrameOrientations=[identity] * links,
            linkParentIndices=[0] * links, linkJointTypes=[pybullet.JOINT_FIXED] * links,
            linkJointAxis=[[0.0, 0.0, 1.0]] * links)

    def set_obstacle_pose(self, rotation: np.ndarray, position: np.ndarray) -> None:
        self.client.resetBasePositionAndOrientation(
            self.obstacle, list(map(float, position)), matrix_to_quat(rotation).tolist())

    def collision(self, bodies: tuple[int, ...] = (), margin: float = 0.0,
                  table_margin: float = 0.0, ignore_fingers: bool = False) -> str | None:
        """What the robot in its current joint state hits, or None.

        Checks the links from ``panda_link1`` on against the table (with ``table_margin``)
        and every link against ``bodies`` (with ``margin``), plus the hand against the
        first links of the arm. ``ignore_fingers`` leaves finger contacts with ``bodies``
        out (a closed grasp touches the object by design).
        """
        # One look-up of the client's bound call for the 14 queries (the planner checks
        # thousands of configurations).
        closest = self.client.getClosestPoints
        for point in closest(self.robot, self.world.plane, table_margin):
            if point[3] in TABLE_CHECKED_LINKS:
                return f"link {point[3]} hits the table"
        for body in bodies:
            for point in closest(self.robot, body, margin):
                if ignore_fingers and point[3] in FINGER_JOINTS:
                    continue
                return f"link {point[3]} hits the object"
        for link in (HAND_LINK, *FINGER_JOINTS):
            for other in (0, 1, 2, 3):
                if closest(self.robot, self.robot, 0.0, link, other):
                    return f"hand hits arm link {other}"
        return None

    def clearance(self, bodies: tuple[int, ...], up_to: float) -> float:
        """Smallest distance between the robot in its current joint state and ``bodies``
        (negative when they overlap), or ``up_to`` when nothing is nearer."""
        distances = [point[8] for body in bodies
                     for point in self.client.getClosestPoints(self.robot, body, up_to)]
        return float(min(distances, default=up_to))

    def path_collision(self, q_from, q_to, bodies: tuple[int, ...] = (),
                       step: float = 0.05, table_margin: float = 0.0,
                       margin: float = 0.0, held: np.ndarray | None = None,
                       held_margin: float = 0.0) -> str | None:
        """First collision along the straight joint-space segment, checked every ``step``
        radians of the largest joint motion (``margin`` to ``bodies``, ``table_margin`` to
        the table).

        ``held`` (a grasp: the 4×4 TCP pose in the object frame): the obstacle hangs in
        the hand at that grasp, and is checked against the table too (``held_margin``).
        """
        q_from, q_to = np.asarray(q_from), np.asarray(q_to)
        count = max(2, int(np.ceil(np.max(np.abs(q_to - q_from)) / step)) + 1)
        for alpha in np.linspace(0.0, 1.0, count):
            self.set_arm(q_from + alpha * (q_to - q_from))
            hit = self.collision(bodies, margin=margin, table_margin=table_margin)
            if hit is None and held is not None and self.held_part_hits_table(held,
                                                                              held_margin):
                hit = "the part in the hand hits the table"
            if hit is not None:
                return hit
        return None

    def held_part_hits_table(self, grasp: np.ndarray, margin: float = 0.0) -> bool:
        """Whether the obstacle, held at ``grasp`` (4×4 TCP pose in the object frame) by the
        hand in its current joint state, is nearer the table than ``margin``."""
        tcp_rotation, tcp = self.tcp_pose()
        pose = pose_matrix(tcp_rotation, tcp) @ np.linalg.inv(grasp)
        self.set_obstacle_pose(pose[:3, :3], pose[:3, 3])
        return bool(self.client.getClosestPoints(self.obstacle, self.world.plane, margin))


def tcp_pose_for(object_rotation: np.ndarray, object_position: np.ndarray,
                 grasp_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World TCP pose of a grasp (4×4, object frame) on an object at the given pose."""
    world = pose_matrix(object_rotation, object_position) @ grasp_pose
    return world[:3, :3], world[:3, 3]
