"""Execution of pick-and-place steps in simulation: the arm really moves and the object is
held by the fingers' friction only (no constraint ever joins hand and object; the two
fingers are coupled to each other by a gear constraint, like the real hand's mechanism).

One step:

* pick: (current) → lift pose above the pick → approach pose → slowly to the grasp →
  close the fingers (position control with a force limit) → lift;
* transit to the lift pose above the place (raised via HOME if the straight joint segment
  would hit the table);
* place: above the place pose, re-aim the hand from the measured in-hand pose until the
  part hangs within 0.5° of its target; descend slowly, straight down, until the object
  (or the hand) touches the table (a tilted release planned above the table: down to its
  pose); open the fingers slowly; back out along the approach, rise, wait until the
  object rests.

Why contact-guided placing: intermediate placements of small parts can be narrow (a T-nut on
its long side stands on a 4.6 mm face with its centre of mass 0.7 mm inside the edge, 3.3°
from tipping). A release 3 mm above the table, or with the part tilted by a few degrees the
wrong way, tips it over. Pressing on after the contact was tried and dropped: the stored
contact force kicked the part over when the fingers opened.
Contact sensing with ``getContactPoints`` stands for the wrist force/torque sensing of a real
arm (the Panda estimates external forces from its joint torques).

Motions are joint-space segments between IK configurations tracked by PyBullet's position
control at the Panda's joint torque limits; the slow Cartesian parts (the final approach, the
descent, the retreat) are short joint segments between IK solutions of nearby TCP poses,
which stay within a fraction of a mm of the straight Cartesian line.

Frames: world (z up, table z = 0); object poses object frame → world; the TCP is
``panda_grasptarget`` (z approach, y closing axis), :mod:`stableplace.sim.robot`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from stableplace.geometry.rotations import (
    angle_between,
    geodesic_distance,
    gravity_direction,
    pose_matrix,
)
from stableplace.regrasp.placements import SNAP_DEG, resting_faces, turn_onto_face
from stableplace.regrasp.planner import Step
from stableplace.regrasp.support import com_estimate, lean_rotation, support_of
from stableplace.regrasp.trajectory import ik_near, transit_waypoints
from stableplace.sim.rest import RestConfig, settle
from stableplace.sim.robot import (
    ARM_EFFORT,
    ARM_JOINTS,
    FINGER_JOINTS,
    HOME,
    MAX_OPENING,
    TABLE_CHECKED_LINKS,
    Scene,
)
from stableplace.sim.world import Body


@dataclass(frozen=True)
class ExecutionConfig:
    joint_speed: float = 1.2          # rad/s of the fastest joint on a free segment
    min_segment_time: float = 0.25    # s
    grip_force: float = 40.0          # N per finger (the Panda hand: 70 N continuous)
    grip_time: float = 0.4            # s to close
    #: m/s: the fingers' target closes at most this fast (both fingers together; the
    #: real hand's grasp speed is of this order), then holds at the grip force for
    #: ``grip_time``. With the motor's target set to closed at once they closed at about
    #: 0.3 m/s: the first finger to touch a 10 mm T-nut knocked it 2 mm sideways before
    #: the other arrived, and it was squeezed out
    #: (docs/experiments/2026-12-25-small-parts.md). 0: at once.
    closing_speed: float = 0.05
    cartesian_speed: float = 0.02     # m/s of the TCP on the slow, contact-guarded parts
    descent_start: float = 0.015      # m above the planned place pose where the descent begins
    descent_limit: float = 0.006      # m below it where the descent gives up looking for contact
    open_time: float = 0.6            # s: the fingers open this slowly (no kick)
    #: N per finger once the fingers stall on the part while opening: they hold where they
    #: stopped this lightly, so the retreat does not drag the part along (see
    #: :meth:`Executor._relax_if_stalled`)
    relax_force: float = 1.0
    #: rad each way the last wrist joint (about the approach axis) turns the opened hand
    #: when the part rose with it on release (see :meth:`Executor._twist_free`)
    free_twist: float = 0.08
    retreat_distance: float = 0.05    # m back along the approach after releasing
    rise_height: float = 0.08         # m straight up after the retreat, clear of the part
    #: m straight up before the way to a pick when no way from where the hand is clears the
    #: part (it is still just above it after a place; see :meth:`Executor._transit`)
    clear_rise: float = 0.10
    #: Above the place, the in-hand pose is re-measured and the hand re-aimed up to this
    #: many more times, until the part hangs within ``realign_tolerance_deg`` of its target.
    realign_passes: int = 4
    realign_tolerance_deg: float = 0.5
    #: rad: a re-aim that needs a larger move of some joint is not taken (IK is seeded with
    #: the planned configuration and can answer on another branch; swinging the wrist
    #: round a few cm above the table flung a square nut 0.7 m).
    realign_max_joint_move: float = 0.5
    settle_in_hand_time: float = 0.3  # s of waiting above the place for a swing to die out
    #: m of object motion in the hand that counts as a slip. Generous: a part turning about
    #: the finger contacts moves its centre by a cm or so and is still held; the re-aim
    #: above the place compensates that.
    slip_distance: float = 0.025
    tip_angle_deg: float = 15.0       # gravity direction off the placed type: it tipped over
    #: The part moved this much between the start of a step and the grasp: the arm knocked
    #: it on its way (the step fails with ``retry``: the part is picked from where it lies).
    knock_distance: float = 0.004
    knock_angle_deg: float = 3.0
    #: Placements whose estimated tipping angle (:mod:`stableplace.regrasp.support`) is below
    #: ``lean_below_deg`` are placed leaned by ``lean_fraction`` of it towards their nearest
    #: support edge (see :meth:`Executor._leaned`).
    lean_fraction: float = 0.4
    lean_below_deg: float = 10.0
    snap_deg: float = SNAP_DEG        # place targets turned onto a hull face this near


#: Kinds of a step that failed with the part on the table (``StepOutcome.failure``): the arm
#: knocked it before the grasp, the part slipped out of the closing fingers, the fingers
#: closed on nothing, or the part fell from the hand in the lift or the transit.
KNOCKED, SLIPPED, MISSED, FELL = "knocked", "slipped", "missed", "fell"
FAILURES = (KNOCKED, SLIPPED, MISSED, FELL)
#: The retries after which the grasp's contacts, not just its approach, are not tried again.
CONTACT_FAILURES = (SLIPPED, MISSED, FELL)


@dataclass
class StepOutcome:
    ok: bool
    reason: str                       # "" when ok
    rotation: np.ndarray              # object pose after the step (object → world)
    position: np.ndarray
    sim_time: float
    #: (phase, angle in degrees between the object's gravity direction and the place
    #: node's, height of the object origin) after each phase: where a placement went wrong
    trace: list = field(default_factory=list)
    tipped: bool = False              # placed, but it came to rest in another type
    #: transits of the step that found no clear way and went through HOME unchecked
    unchecked_transits: int = 0
    #: failed with the part on the table: one of ``FAILURES`` (the step is a ``retry``);
    #: "" otherwise
    failure: str = ""

    def __post_init__(self):
        if self.failure not in ("", *FAILURES):
            raise ValueError(f"unknown step failure {self.failure!r}")

    @property
    def retry(self) -> bool:
        """Failed with the part on the table (knocked on the way to the grasp, the grasp
        missed, or the part fell from the hand and lies there by itself): a plan from
        where it lies, with another grasp, may still reach the goal."""
        return bool(self.failure)

    def to_dict(self) -> dict:
        return {"ok": self.ok, "reason": self.reason, "tipped": self.tipped,
                "retry": self.retry, "failure": self.failure,
                "unchecked_transits": self.unchecked_transits,
                "object_rotation": np.round(self.rotation, 8).tolist(),
                "object_position": np.round(self.position, 8).tolist(),
                "sim_time": round(self.sim_time, 3),
                "trace": [[phase, round(angle, 2), round(height, 5)]
                          for phase, angle, height in self.trace]}


class Executor:
    """Drives the Panda of an execution scene that holds the real object ``body``.

    ``planning`` is a kinematic scene with the same robot (IK of the Cartesian parts);
    its joint state is changed freely.

    ``object_frame`` (4×4): the body's mesh frame → the planner's object frame (the pose
    of the mesh in the cloud's frame at observation), when they differ; the executor
    tracks the part in the planner's frame: sim pose · inverse(``object_frame``).
    """

    def __init__(self, scene: Scene, body: Body, planning: Scene,
                 config: ExecutionConfig | None = None, points: np.ndarray | None = None,
                 rng: np.random.Generator | None = None,
                 object_frame: np.ndarray | None = None):
        self.scene, self.body, self.planning = scene, body, planning
        self.object_frame = None if object_frame is None else np.asarray(object_frame, float)
        #: The true centre of mass in the planner's object frame.
        self.body_com = body.obj.com if object_frame is None else \
            self.object_frame[:3, :3] @ body.obj.com + self.object_frame[:3, 3]
        #: The transits' random searches (:func:`transit_waypoints`).
        self.rng = rng if rng is not None else np.random.default_rng(0)
        #: Transits that found no clear way and went through HOME unchecked.
        self.unchecked_transits = 0
        # The observed cloud (object frame): the support estimate for leaning (never the mesh).
        self.points = points
        self.com = com_estimate(points) if points is not None else None
        # Resting faces of the cloud's hull: a place target is turned onto the nearest one
        # (within 8°) whatever produced the plan's types, since predicted rotations are a
        # few degrees off and that decides on narrow faces (placements.snap_to_faces).
        self.faces = resting_faces(points, self.com) if points is not None else np.zeros((0, 3))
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

    def move(self, q_target, duration: float | None = None, stop=None) -> bool:
        """Joint-space segment from the current configuration, cosine time profile (or
        linear when ``stop`` is given: a guarded move at constant speed).

        ``stop()`` is polled every few steps; when it returns True the arm holds where it
        is. Returns whether it stopped early.
        """
        q_start = self.scene.arm()
        q_target = np.asarray(q_target, dtype=float)
        if duration is None:
            duration = max(self.config.min_segment_time,
                           float(np.max(np.abs(q_target - q_start))) / self.config.joint_speed)
        timestep = self.scene.world.physics.timestep
        steps = max(1, int(round(duration / timestep)))
        for k in range(1, steps + 1):
            alpha = k / steps if stop else 0.5 - 0.5 * np.cos(np.pi * k / steps)
            self._hold(q_start + alpha * (q_target - q_start))
            self.scene.world.step()
            if stop is not None and k % 4 == 0 and stop():
                self._hold(self.scene.arm())
                return True
        if stop is None:
            self.scene.world.step(int(0.05 / timestep))
        return False

    def object_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(rotation, position) of the part, the planner's object frame → world, as a
        tracker sees it."""
        rotation, position = self.scene.world.pose(self.body)
        if self.object_frame is None:
            return rotation, position
        pose = pose_matrix(rotation, position) @ np.linalg.inv(self.object_frame)
        return pose[:3, :3], pose[:3, 3]

    def wait(self, seconds: float) -> None:
        self.scene.world.step(max(1, int(round(seconds / self.scene.world.physics.timestep))))

    def object_in_hand(self) -> np.ndarray:
        """4×4 pose of the object in the TCP frame (what a slip changes)."""
        rotation, position = self.object_pose()
        tcp_rotation, tcp = self.scene.tcp_pose()
        return np.linalg.inv(pose_matrix(tcp_rotation, tcp)) @ pose_matrix(rotation, position)

    def _slipped(self, before: np.ndarray) -> bool:
        """The object's centre of mass moved in the hand. A turn about the finger contacts
        is no slip: the place tracks the in-hand pose and compensates it (the part swings
        by up to ~15° while the hand turns through a transit)."""
        after = self.object_in_hand()
        # Measured at the centre of mass: the mesh frame's origin can lie far from the part,
        # and then a swing the re-aim compensates would move it by decimetres.
        com = np.append(self.body_com, 1.0)
        moved = np.linalg.norm((after @ com - before @ com)[:3]) > self.config.slip_distance
        return bool(moved)

    def _moved_since(self, rotation: np.ndarray, position: np.ndarray) -> bool:
        """The part no longer lies at (rotation, position), measured at its centre of mass
        (the mesh frame's origin can lie far from it)."""
        now_rotation, now_position = self.object_pose()
        com = self.body_com
        moved = np.linalg.norm(now_rotation @ com + now_position - (rotation @ com + position))
        return bool(moved > self.config.knock_distance or geodesic_distance(
            now_rotation, rotation) > np.deg2rad(self.config.knock_angle_deg))

    def _object_touches_table(self) -> bool:
        return bool(self.client.getContactPoints(self.body.uid, self.scene.world.plane))

    def _hand_touches_table(self) -> bool:
        return any(point[3] in TABLE_CHECKED_LINKS for point in
                   self.client.getContactPoints(self.scene.robot, self.scene.world.plane))

    def _held(self) -> bool:
        """The part touches a finger (a finger's link index is its joint's)."""
        return any(point[4] in FINGER_JOINTS for point in
                   self.client.getContactPoints(self.body.uid, self.scene.robot))

    def _touching(self) -> bool:
        """What a force sensor in the wrist feels: the held part or the hand on the table."""
        return self._object_touches_table() or self._hand_touches_table()

    def _ik_near(self, rotation: np.ndarray, position: np.ndarray, q_near) -> np.ndarray | None:
        """IK of a TCP pose close to ``q_near`` (kinematic, in the planning scene)."""
        return ik_near(self.planning, rotation, position, q_near)

    def _descent_ends(self, rotation: np.ndarray, position: np.ndarray, q_near,
                      search: bool = True) -> tuple[np.ndarray, np.ndarray, float] | None:
        """Joint configurations where the place descent of the TCP pose (rotation,
        position) starts and ends, and how far below ``position`` it ends; None when IK
        reaches no start.

        The descent ends ``descent_limit`` below the planned pose when IK reaches that
        (seeded with ``q_near``, then with the start), else half as deep, else at the
        planned pose itself: a steep approach near the arm's joint limits reaches the
        pose the planner checked but not always 6 mm lower (a T-nut test part failed so
        on its second place). Without ``search`` (a release above the table) it ends
        at the planned pose.
        """
        up = np.array([0.0, 0.0, 1.0])
        above = self._ik_near(rotation, position + self.config.descent_start * up, q_near)
        if above is None:
            return None
        limit = self.config.descent_limit if search else 0.0
        for depth, near in ((limit, q_near), (limit, above), (limit / 2, above), (0.0, above)):
            below = self._ik_near(rotation, position - depth * up, near)
            if below is not None:
                return above, below, depth
        return None

    def _cartesian(self, rotation, position, q_near, speed: float, stop=None) -> bool | None:
        """A short straight TCP motion to (rotation, position) at ``speed`` m/s.
        None when IK has no nearby solution (the move is skipped)."""
        q = self._ik_near(rotation, position, q_near)
        if q is None or np.max(np.abs(q - np.asarray(q_near))) > 0.6:
            return None
        _, start = self.scene.tcp_pose()
        distance = float(np.linalg.norm(np.asarray(position) - start))
        return self.move(q, duration=max(0.1, distance / speed), stop=stop)

    def _transit(self, q_from, q_to, avoid_part: bool = False, carry: bool = False) -> None:
        """A joint segment, raised through HOME if the straight one would hit the table
        (checked kinematically in the planning scene).

        ``avoid_part`` (the way to a pick, the hand empty): the part lying on the table
        counts as an obstacle too (the planning obstacle at the tracked pose), and the
        way goes up and over it (:func:`transit_waypoints`). ``carry``: the part hangs in
        the hand as the tracker sees it there, and keeps clear of the table.
        """
        bodies: tuple[int, ...] = ()
        if avoid_part and self.planning.obstacle is not None:
            self.planning.set_obstacle_pose(*self.object_pose())
            bodies = (self.planning.obstacle,)
        held = np.linalg.inv(self.object_in_hand()) \
            if carry and self.planning.obstacle is not None else None
        way = transit_waypoints(self.planning, q_from, q_to, bodies, held, self.rng)
        if way is None:
            # Just after a place the hand is still close above the part, and every way
            # from there sweeps a finger through it (a 58 mm ring lying on its side was
            # pushed 13 cm so): rise straight up first, then look again.
            rotation, position = self.scene.tcp_pose()
            rise = position + np.array([0.0, 0.0, self.config.clear_rise])
            if self._cartesian(rotation, rise, self.scene.arm(),
                               5 * self.config.cartesian_speed) is not None:
                way = transit_waypoints(self.planning, self.scene.arm(), q_to, bodies, held,
                                        self.rng)
        if way is None:
            # Nothing found clear: through HOME unchecked, counted in the step's outcome
            # (random object 011 was knocked so three times before RRT-Connect was added).
            self.unchecked_transits += 1
            way = [HOME, q_to]
        for q in way:
            self.move(q)

    def _angle_to(self, rotation: np.ndarray) -> float:
        current, _ = self.object_pose()
        return float(np.rad2deg(angle_between(gravity_direction(current),
                                              gravity_direction(rotation))))

    # -- one step -------------------------------------------------------------------
    def pick_and_place(self, step: Step) -> StepOutcome:
        start_time = self.scene.world.sim_time
        unchecked_before = self.unchecked_transits
        pick, place, grasp = step.pick_solution, step.place_solution, step.grasp
        trace: list = []
        config = self.config

        def note(phase: str) -> None:
            trace.append((phase, self._angle_to(step.place.rotation),
                          float(self.object_pose()[1][2])))

        def outcome(ok: bool, reason: str = "", tipped: bool = False,
                    failure: str = "") -> StepOutcome:
            rotation, position = self.object_pose()
            return StepOutcome(ok, reason, rotation, position,
                               self.scene.world.sim_time - start_time, trace, tipped,
                               unchecked_transits=self.unchecked_transits - unchecked_before,
                               failure=failure)

        # Pick.
        resting = self.object_pose()
        pick = self._aimed_at(pick, step.pick, resting)
        self._fingers(grasp.opening, config.grip_force)
        self._transit(self.scene.arm(), pick.q_lift, avoid_part=True)
        self.move(pick.q_approach)
        if self._moved_since(*resting):
            return outcome(False, "the arm knocked the part on its way to the grasp",
                           failure=KNOCKED)
        self.move(pick.q_grasp, duration=max(0.5, 0.08 / (2 * config.cartesian_speed)))
        self._close()
        note("grasped")
        if self.scene.opening() < 0.2 * grasp.width:
            # Back out the way the hand came in: a transit from among the part's
            # features swept a finger through it (a 10 mm T-nut, knocked again so).
            self._fingers(grasp.opening, config.grip_force)
            self.wait(config.open_time)
            self.move(pick.q_approach)
            # Still on the table either way: the task plans again from where it lies.
            if self._moved_since(*resting):
                return outcome(False, "the part slipped out of the closing fingers",
                               failure=SLIPPED)
            return outcome(False, "grasp missed: the fingers closed on nothing",
                           failure=MISSED)

        def fell(reason: str) -> StepOutcome:
            # Where the part lies on the table by itself once the hand has let go, the
            # task can plan again from there (``retry``): a square nut that slipped in
            # the lift was flipped so.
            if self._let_go_and_rise(grasp.opening):
                return outcome(False, f"{reason}; it fell back onto the table",
                               failure=FELL)
            return outcome(False, reason)

        held = self.object_in_hand()
        height_before = self.object_pose()[1][2]
        self.move(pick.q_lift)
        note("lifted")
        if self.object_pose()[1][2] - height_before < 0.05 \
                or self._slipped(held):
            return fell("object slipped during the lift")
        held = self.object_in_hand()
        self._transit(pick.q_lift, place.q_lift, carry=True)
        note("carried")
        if self._slipped(held):
            return fell("object slipped during transit")

        # Place.
        reason = self._place(step, note)
        note("released")
        if reason:
            return outcome(False, reason)
        settle(self.scene.world, self.body, RestConfig(max_time=4.0))
        note("rest")
        # A tilted release falls by design: measured against where it falls to.
        rest = step.place.rotation if step.place.settles_to is None else step.place.settles_to
        tipped = self._angle_to(rest) > config.tip_angle_deg
        return outcome(True, "", tipped)

    def _aimed_at(self, solution, node, observed: tuple[np.ndarray, np.ndarray]):
        """The pick's configurations (a :class:`GraspSolution`) moved with the part from
        its planned ``node`` pose to where the tracker sees it (``observed``, rotation and
        position): every planned TCP pose carried by the same rigid motion, IK near the
        planned configuration. A plan goes on from a node the part settled within 8 mm
        and 5° of; on a 10 mm part a grasp 7 mm wide misses by less. The planned ones
        where IK finds no such solution near them."""
        correction = pose_matrix(*observed) @ np.linalg.inv(
            pose_matrix(node.rotation, node.position))
        if np.allclose(correction, np.eye(4), atol=1e-7):
            return solution
        aimed = {}
        for name in ("q_approach", "q_grasp", "q_lift"):
            planned = getattr(solution, name)
            target = correction @ pose_matrix(*self.planning.forward(planned))
            q = self._ik_near(target[:3, :3], target[:3, 3], planned)
            if q is None or np.max(np.abs(q - planned)) > self.config.realign_max_joint_move \
                    or np.linalg.norm(self.planning.forward(q)[1] - target[:3, 3]) > 0.0005:
                return solution
            aimed[name] = q
        return replace(solution, **aimed)

    def _leaned(self, rotation: np.ndarray, position: np.ndarray) -> np.ndarray:
        """4×4 object pose to place: the planned one turned onto the nearest resting face of
        the cloud's hull (within ``snap_deg``), then leaned *towards* its nearest support
        edge (about that edge) when the support is narrow.

        Why towards: the nearest edge then touches first, and on release the part turns
        onto its face about that edge, where its centre of mass lies within ``margin``:
        it drops by only margin·sin(lean) and cannot gather the energy to roll on over the
        edge. Leaned the other way it pivots about the far edge, falls onto the face with
        far more energy and rolls on over the near one (measured: a T-nut on its long side
        stands when released leaned 1° towards its near edge, tips when leaned 2° away).
        """
        turned = turn_onto_face(rotation, self.faces, self.config.snap_deg)
        if self.points is not None:     # turned about the part's centre, not the origin
            position = position + (rotation - turned) @ self.points.mean(axis=0)
        rotation = turned
        target = pose_matrix(rotation, position)
        if self.points is None or self.config.lean_fraction <= 0:
            return target
        support = support_of(self.points, self.com, rotation)
        if not 0.0 < support.tip_angle < np.deg2rad(self.config.lean_below_deg):
            return target
        angle = self.config.lean_fraction * support.tip_angle
        lean = lean_rotation(support.edge_normal, -angle)
        world = self.points @ np.asarray(rotation).T + position
        low = world[world[:, 2] <= world[:, 2].min() + 0.0012]
        pivot = low[np.argmax(low @ support.edge_normal)]     # on the near edge
        pivot[2] = world[:, 2].min()
        return pose_matrix(lean @ rotation, lean @ (position - pivot) + pivot)

    def _place(self, step: Step, note) -> str:
        """Contact-guided descent, slow release and retreat; a reason when it failed."""
        config = self.config
        grasp = step.grasp
        q = step.place_solution.q_grasp
        # A tilted release is aimed as planned: snapped onto a face or leaned, it would
        # be another pose.
        target = pose_matrix(step.place.rotation, step.place.position) if step.place.tilted \
            else self._leaned(step.place.rotation, step.place.position)
        # A release planned above the table goes down to its pose, not on until contact.
        drop = step.place.drop
        q_above = q_below = None
        for attempt in range(1 + config.realign_passes):
            # Where the TCP must go so that the object *as it is held now* lands at the
            # planned pose: two finger contacts let the part swing about the closing axis
            # when the hand turns (carrying changes the hand's orientation by up to 90°),
            # and on a narrow face a few degrees decide between standing and tipping.
            # Measured again once the hand stands still above the place. (A real arm gets
            # the in-hand pose from the same tracker that reads the object's pose between
            # steps.)
            tcp_target = target @ np.linalg.inv(self.object_in_hand())
            rotation, position = tcp_target[:3, :3], tcp_target[:3, 3]
            ends = self._descent_ends(rotation, position, q, search=drop == 0)
            if ends is None:
                if q_above is not None:
                    break               # keep the last reachable aim
                if attempt == 0:
                    # The part hangs so far off the grasp that the tracked aim is out of
                    # reach: fall back to the planned TCP pose (it was checked by IK).
                    tcp_target = target @ grasp.pose
                    ends = self._descent_ends(tcp_target[:3, :3], tcp_target[:3, 3], q,
                                              search=drop == 0)
                if ends is None:
                    return "IK failed for the place descent"
            if q_above is not None and np.max(np.abs(ends[0] - self.scene.arm())) \
                    > config.realign_max_joint_move:
                break                   # keep the last aim: the hand is already there
            q_above, q_below, depth = ends
            self.move(q_above)
            self.wait(config.settle_in_hand_time)
            held, _ = self.object_pose()
            if geodesic_distance(held, target[:3, :3]) \
                    <= np.deg2rad(config.realign_tolerance_deg):
                break
        # A part that left the hand on the way (thrown by a wrist swing, say) already lies
        # on the table: the guarded descent would stop at once and count it as placed, and
        # tipped, wherever it fell.
        if not self._held():
            return "the part fell out of the hand above the place"
        span = config.descent_start + depth
        stopped = self.move(q_below, duration=span / config.cartesian_speed,
                            stop=self._touching)
        if drop > 0:
            note("above the table")
        else:
            note("touched" if self._object_touches_table() else "hand touched")
        if not stopped and drop == 0:
            return "the object never touched the table while being placed"
        # Open slowly: a sudden opening kicks a narrow part over. A tilted release opens
        # fully: the part turns as it falls, and other parts of it swing past the pads.
        current = self.scene.opening()
        opening = MAX_OPENING if step.place.tilted else grasp.opening
        steps = 12
        for k in range(1, steps + 1):
            self._fingers(current + (opening - current) * k / steps, config.grip_force)
            self.wait(config.open_time / steps)
        note("opened")
        self._relax_if_stalled(opening)
        q_open = self.scene.arm()
        self._retreat(step)
        if not self._left_on_table():
            # Caught on a finger although the hand opened (seen on a T-nut and a bush
            # after a firm grip: Bullet's contacts dragged the part along with one
            # finger). A wrist sensor feels the weight: put it back down where it was let
            # go, open fully and back out again.
            note("caught")
            self.move(q_open)
            # The part hung on a pad by contacts that barely pressed: Bullet's friction
            # anchors (the URDF's <friction_anchor/>) held it beyond Coulomb friction.
            # Off for this second release only: with them off all along, grasps slip.
            self._friction_anchors(False)
            try:
                self._twist_free(q_open)
                self._fingers(MAX_OPENING, config.grip_force)
                self.wait(config.open_time)
                self._relax_if_stalled(MAX_OPENING)
                self._retreat(step)
            finally:
                self._friction_anchors(True)
            if not self._left_on_table():
                return "the part came away with the hand on release"
        return ""

    def _close(self, force: float | None = None) -> None:
        """Close the fingers on a part: the target opening runs down to closed at
        ``closing_speed``, then holds there for ``grip_time`` (the fingers stop on the
        part and press with ``force``, by default the grip force)."""
        config = self.config
        force = config.grip_force if force is None else force
        if config.closing_speed > 0:
            timestep = self.scene.world.physics.timestep
            start = self.scene.opening()
            steps = max(1, int(round(start / config.closing_speed / timestep)))
            for k in range(1, steps + 1):
                self._fingers(start * (1.0 - k / steps), force)
                self.scene.world.step()
        self._fingers(0.0, force)
        self.wait(config.grip_time)

    def _relax_if_stalled(self, opening: float) -> None:
        """Fingers that stopped short of ``opening`` while still touching the part are
        jammed on it, not opening: hold them where they are with ``relax_force``.

        Seen on a square nut and a bush lying on the table: the fingers stopped a cm
        or more short of the opening, one still pressed on the part with the grip force,
        and the retreat lifted the part with the hand. Held lightly where they stopped,
        they press on nothing and the part stays as the hand backs out (a real gripper's
        move, too, stops where it is blocked and then holds with its set force). Measured
        in docs/experiments/2026-12-22-robust-execution.md."""
        if self.scene.opening() < opening - 0.002 and self._held():
            self._fingers(self.scene.opening(), self.config.relax_force)
            self.wait(self.config.settle_in_hand_time)

    def _friction_anchors(self, on: bool) -> None:
        """Bullet's friction anchors on the finger pads on or off (on as the URDF loads)."""
        for finger in FINGER_JOINTS:
            self.client.changeDynamics(self.scene.robot, finger, frictionAnchor=int(on))

    def _twist_free(self, q_open) -> None:
        """Turn the hand, put back at the release (``q_open``), by ``free_twist`` about its
        approach axis one way, the other way and back (the last joint: its axis runs
        through the TCP).

        A part that rose with the opened hand hung on one fingertip by pad contacts that
        barely pressed, with normals both into and out of the part, and opening fully or
        moving along the closing axis did not free it, nor did stiffer pad contacts
        prevent it. Turned a few
        degrees, the pad slides over the part and those contacts break; the part rests on
        the table meanwhile. Measured in docs/experiments/2026-12-25-finger-contact.md."""
        if self.config.free_twist <= 0:
            return
        q_open = np.asarray(q_open, dtype=float)
        lower, upper = self.scene.limits.lower, self.scene.limits.upper
        for sign in (1.0, -1.0, 0.0):
            q = q_open.copy()
            q[6] = np.clip(q[6] + sign * self.config.free_twist, lower[6], upper[6])
            self.move(q, duration=0.3)

    def _retreat(self, step: Step) -> None:
        """Back out along the approach, then rise clear of the part."""
        config = self.config
        tcp_rotation, tcp = self.scene.tcp_pose()
        back = tcp - config.retreat_distance * tcp_rotation[:, 2]
        if self._cartesian(tcp_rotation, back, self.scene.arm(), 2 * config.cartesian_speed) \
                is None:
            self.move(step.place_solution.q_approach)
        tcp_rotation, tcp = self.scene.tcp_pose()
        if self._cartesian(tcp_rotation, tcp + config.rise_height * np.array([0.0, 0.0, 1.0]),
                           self.scene.arm(), 4 * config.cartesian_speed) is None:
            self.move(step.place_solution.q_lift)

    def _let_go_and_rise(self, opening: float) -> bool:
        """Open the fingers to ``opening``, rise ``clear_rise`` straight up and let the part
        come to rest: whether it then lies on the table by itself (after a slip from the
        hand, say: not when it is still wedged between the fingers)."""
        self._fingers(opening, self.config.grip_force)
        self.wait(self.config.open_time)
        rotation, position = self.scene.tcp_pose()
        self._cartesian(rotation, position + [0.0, 0.0, self.config.clear_rise],
                        self.scene.arm(), 5 * self.config.cartesian_speed)
        settle(self.scene.world, self.body, RestConfig(max_time=4.0))
        return self.part_rests_on_table()

    def part_rests_on_table(self) -> bool:
        """The part touches the table and no finger: it lies there by itself."""
        return self._object_touches_table() and not self._held()

    def _left_on_table(self) -> bool:
        """After the hand has opened and risen: the part rests on the table. A part wedged
        between the open fingers rises with the hand (seen on a flanged block bearing stood
        on its end); counted as placed, it would fall later, anywhere."""
        self.wait(self.config.settle_in_hand_time)
        return self._object_touches_table()
