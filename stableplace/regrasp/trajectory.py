"""The joint paths of a plan, phase by phase, computed in the planning scene.

One pick-and-place step is eight phases, in this order:

* ``transit``: from where the arm is (HOME before the first step, the end of the last
  retreat after) to the pre-grasp (the grasp's approach pose), clear of the table and of
  the part lying at the pick (:func:`transit_waypoints`, then the lift pose → approach
  pose);
* ``approach``: pre-grasp → grasp, a straight TCP line (:func:`cartesian_path`);
* ``grasp``: the fingers close, the arm stands still;
* ``lift``: straight up with the part;
* ``carry``: to the pre-place (the lift pose above the place), the part in the hand kept
  clear of the table;
* ``place``: straight down to the place pose (a plain placement: the part touching the
  table; a tilted release: leaned, where it is let go);
* ``release``: the fingers open;
* ``retreat``: back along the approach, then straight up (the executor's moves).

Every phase is a list of 7-joint configurations whose consecutive ones differ by at most
:data:`MAX_JOINT_STEP` radians in any joint (:func:`densify`), so that replaying it by
linear interpolation between them follows the path that was checked: each configuration
within the joint limits, checked against the table and the planning obstacle (the cloud's
convex pieces; hanging in the hand during lift, carry and place). The executor
(:mod:`stableplace.regrasp.execute`) moves by the same functions (:func:`transit_waypoints`,
:func:`ik_near`), closed loop.

Frames: world = table (z up, z = 0); object poses object frame → world; TCP poses of
``panda_grasptarget`` in the world (:mod:`stableplace.sim.robot`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stableplace.geometry.rotations import pose_matrix
from stableplace.regrasp.graph import PlanningError
from stableplace.regrasp.motion import rrt_connect, shortcut
from stableplace.sim.robot import FINGER_JOINTS, HOME, MAX_OPENING, Scene

#: The phases of one step, in order.
PHASES = ("transit", "approach", "grasp", "lift", "carry", "place", "release", "retreat")
#: Phases in which the part hangs in the hand.
ATTACHED_PHASES = ("lift", "carry", "place")
#: m between the TCP poses of a straight (Cartesian) motion's IK solutions.
CARTESIAN_STEP = 0.005
#: rad: a Cartesian motion whose consecutive IK solutions differ more (another IK
#: branch) is replaced by the straight joint segment between its ends.
CARTESIAN_MAX_JUMP = 0.3
#: m the part in the hand may reach into the table (its cloud-estimated lowest point)
#: while it leaves it (lift) and is put down (place); elsewhere the carry's margin holds.
HELD_CONTACT_TOLERANCE = 0.002

#: m kept between the arm and ``bodies`` along a transit, where both ends of a segment are
#: that far from them (an end nearer sets the margin of its segment); and the sampling step
#: of the check, radians of the largest joint motion. With no margin and 0.05 rad the check
#: missed a 2 mm dip of the hand into a 12 cm part between two samples of a 2.4 rad segment
#: (pybullet_data's random object 005, knocked over on the way to its pick).
TRANSIT_PART_MARGIN = 0.01
TRANSIT_STEP = 0.02
#: rad: the largest joint motion between two configurations of an exported phase, and
#: the sampling step of every check along a segment.
MAX_JOINT_STEP = TRANSIT_STEP
#: m kept between the part in the hand and the table along a carry.
HELD_TABLE_MARGIN = 0.01


def transit_waypoints(planning: Scene, q_from, q_to, bodies: tuple[int, ...] = (),
                      held: np.ndarray | None = None,
                      rng: np.random.Generator | None = None) -> list[np.ndarray] | None:
    """Configurations to move through from ``q_from`` to ``q_to`` (``q_to`` last).

    Straight when the joint segment is clear of the table and ``bodies`` (checked in the
    ``planning`` scene, ``TRANSIT_PART_MARGIN`` from ``bodies``); else through HOME. With
    ``bodies`` or ``held``, the first clear one of: through HOME; HOME turned to the
    target's base angle; the target with its shoulder raised to HOME's (the last segment
    then only lowers the arm onto the target); None when none is. A straight segment
    between far-apart configurations sweeps low: on a 58 mm collar test part the way from
    HOME to an elbow-flipped lift pose knocked the part 0.5 m away.

    ``held`` (the grasp, 4×4 TCP pose in the object frame, while carrying): the part
    hanging in the hand (the planning obstacle at that grasp) must keep
    ``HELD_TABLE_MARGIN`` from the table too. Random object ``035``, 12 cm long and held
    near one end, was dragged over the table by a straight carry and wrenched out of the
    hand.

    With ``rng``, when every one of those is blocked: a path found by
    :func:`~stableplace.regrasp.motion.rrt_connect` under the same checks, shortcut.
    """
    def clearance(q) -> float:
        planning.set_arm(q)
        return planning.clearance(bodies, TRANSIT_PART_MARGIN)

    def clear(a, b) -> bool:
        # An end nearer than the margin (the lift pose above a tall part, the hand just
        # after a place) cannot be left or reached with it; 0.1 mm short of that end's
        # distance, so that the end itself passes.
        margin = max(0.0, min(TRANSIT_PART_MARGIN, clearance(a), clearance(b)) - 1e-4) \
            if bodies else 0.0
        return planning.path_collision(a, b, bodies, step=TRANSIT_STEP, table_margin=0.002,
                                       margin=margin, held=held,
                                       held_margin=HELD_TABLE_MARGIN) is None

    q_to = np.asarray(q_to, dtype=float)
    if clear(q_from, q_to):
        return [q_to]
    if not bodies and held is None:
        return [HOME, q_to]
    turned = HOME.copy()
    turned[0] = q_to[0]
    raised = q_to.copy()
    raised[1] = HOME[1]
    for waypoints in ([HOME], [HOME, turned], [HOME, raised], [HOME, turned, raised]):
        if all(clear(a, b) for a, b in zip([q_from, *waypoints], [*waypoints, q_to])):
            return [*waypoints, q_to]
    if rng is not None:
        path = rrt_connect(q_from, q_to, clear, planning.limits.sample, rng)
        if path is not None:
            return shortcut(path, clear, rng)[1:]
    return None



def ik_near(planning: Scene, rotation: np.ndarray, position: np.ndarray, q_near
            ) -> np.ndarray | None:
    """IK of a TCP pose (world) close to ``q_near``: seeded with it, no random restarts
    (kinematic, in ``planning``); None when that finds none."""
    return planning.solve_ik(rotation, position, np.random.default_rng(0),
                             seeds=(q_near,), restarts=0)


def densify(waypoints, max_step: float | None = None) -> np.ndarray:
    """(K, 7) configurations: ``waypoints`` (at least one) with straight joint segments
    between consecutive ones cut so that no joint moves more than ``max_step`` radians
    (default :data:`MAX_JOINT_STEP`) from one to the next; the given ones are kept."""
    max_step = MAX_JOINT_STEP if max_step is None else max_step
    waypoints = [np.asarray(q, dtype=float) for q in waypoints]
    out = [waypoints[0]]
    for a, b in zip(waypoints, waypoints[1:]):
        count = max(1, int(np.ceil(np.max(np.abs(b - a)) / max_step - 1e-9)))
        out.extend(a + (b - a) * k / count for k in range(1, count + 1))
    return np.array(out)


def cartesian_path(planning: Scene, q_from, q_to, max_jump: float = CARTESIAN_MAX_JUMP
                   ) -> list[np.ndarray]:
    """Configurations from ``q_from`` to ``q_to`` (both included) along which the TCP
    moves on the straight line between their poses, orientation kept (``q_from``'s), IK
    every :data:`CARTESIAN_STEP` metres seeded with the one before. When IK leaves the
    line or jumps more than ``max_jump`` radians, the straight joint segment
    ``[q_from, q_to]`` (what the feasibility check of a grasp tests)."""
    q_from, q_to = np.asarray(q_from, dtype=float), np.asarray(q_to, dtype=float)
    rotation, start = planning.forward(q_from)
    _, end = planning.forward(q_to)
    count = int(np.ceil(np.linalg.norm(end - start) / CARTESIAN_STEP))
    path = [q_from]
    for k in range(1, count):
        q = ik_near(planning, rotation, start + (end - start) * k / count, path[-1])
        if q is None or np.max(np.abs(q - path[-1])) > max_jump:
            return [q_from, q_to]
        path.append(q)
    if np.max(np.abs(q_to - path[-1])) > max_jump:
        return [q_from, q_to]
    return path + [q_to]


def cartesian_offset(planning: Scene, q_from, offset) -> np.ndarray | None:
    """The configuration near ``q_from`` whose TCP is ``offset`` (3,), metres in the
    world, from ``q_from``'s with the same orientation; None when IK reaches none near."""
    rotation, position = planning.forward(q_from)
    q = ik_near(planning, rotation, position + np.asarray(offset, float), q_from)
    if q is None or np.max(np.abs(q - np.asarray(q_from))) > 0.6:
        return None
    return q


@dataclass
class Phase:
    """One phase of a step (:data:`PHASES`).

    Attributes:
        name: its name.
        waypoints: (K, 7) radians, the first the configuration it starts at (the last
            one of the phase before), consecutive ones within :data:`MAX_JOINT_STEP`.
        tcp: (4, 4) TCP pose (world) at its end, by forward kinematics.
        object_pose: (4, 4) planned object pose (object frame → world) at its end; while
            ``attached``, the part moves with the hand: TCP · inverse(grasp).
        attached: the part hangs in the hand.
        opening: (before, after) finger opening, metres between the fingers.
        force: N per finger the gripper closes with (the grasp), else None.
        checked: what each configuration was checked against.
        collision: the first collision found along it (with the configuration's index),
            or None.
    """

    name: str
    waypoints: np.ndarray
    tcp: np.ndarray
    object_pose: np.ndarray
    attached: bool
    opening: tuple[float, float]
    force: float | None
    checked: str
    collision: str | None


def _check(planning: Scene, waypoints: np.ndarray, bodies: tuple[int, ...],
           held: np.ndarray | None, held_margin: float) -> str | None:
    for index, q in enumerate(waypoints):
        if np.any(q < planning.limits.lower - 1e-9) or np.any(q > planning.limits.upper + 1e-9):
            return f"outside the joint limits at waypoint {index}"
        planning.set_arm(q)
        hit = planning.collision(bodies)
        if hit is None and held is not None and planning.held_part_hits_table(held,
                                                                              held_margin):
            hit = "the part in the hand hits the table"
        if hit is not None:
            return f"{hit} at waypoint {index}"
    return None


def _transit(planning: Scene, q_from, q_to, bodies, held, rng, clear_rise: float):
    """:func:`transit_waypoints`, or, when none is clear, after a straight rise by
    ``clear_rise`` (the executor's way out from just above a part); None: none."""
    way = transit_waypoints(planning, q_from, q_to, bodies, held, rng)
    if way is not None:
        return [np.asarray(q_from, float), *way]
    risen = cartesian_offset(planning, q_from, (0.0, 0.0, clear_rise))
    if risen is None:
        return None
    way = transit_waypoints(planning, risen, q_to, bodies, held, rng)
    return None if way is None else [*cartesian_path(planning, q_from, risen), *way]


def _release_opening(planning: Scene, q, widest: float, narrowest: float,
                     tries: int = 5) -> float:
    """The widest opening from ``widest`` down to ``narrowest`` at which the hand at ``q``
    stays clear of the table: a leaned hand's closing axis points partly down, so opening
    it wide for a tilted release can press a finger into the table (the simulator lets the
    finger stop there; a real hand would push)."""
    for opening in np.linspace(widest, narrowest, tries):
        planning.set_fingers(float(opening))
        planning.set_arm(q)
        if planning.collision() is None:
            return float(opening)
    return float(narrowest)


def step_phases(planning: Scene, step, q_start, rng: np.random.Generator, execution,
                index: int = 0) -> list[Phase]:
    """The eight phases (:data:`PHASES`) of one planned step (:class:`~stableplace.
    regrasp.planner.Step`) from ``q_start``.

    ``planning`` holds the planning obstacle (:meth:`Scene.set_obstacle`); its state is
    changed freely. ``execution``: the :class:`~stableplace.regrasp.execute.
    ExecutionConfig` whose grip force, retreat and rise distances the phases use.
    Raises :class:`PlanningError` when no collision-free transit or carry is found.
    """
    pick, place, grasp = step.pick_solution, step.place_solution, step.grasp
    pick_pose = pose_matrix(step.pick.rotation, step.pick.position)
    place_pose = pose_matrix(step.place.rotation, step.place.position)
    obstacle = planning.obstacle
    release = MAX_OPENING if step.place.tilted else grasp.opening
    phases: list[Phase] = []

    def add(name, waypoints, object_pose, opening, bodies=(), held_margin=None,
            force=None, checked=""):
        # IK answers may lie 1e-6 rad outside a limit (Scene.solve_ik's tolerance).
        waypoints = np.clip(densify(waypoints), planning.limits.lower, planning.limits.upper)
        attached = name in ATTACHED_PHASES
        planning.set_fingers(opening[1])
        collision = None
        if checked:
            if bodies:
                planning.set_obstacle_pose(object_pose[:3, :3], object_pose[:3, 3])
            collision = _check(planning, waypoints, bodies,
                               grasp.pose if attached else None, held_margin or 0.0)
        rotation, position = planning.forward(waypoints[-1])
        tcp = pose_matrix(rotation, position)
        if attached:
            object_pose = tcp @ np.linalg.inv(grasp.pose)
        phases.append(Phase(name, waypoints, tcp, object_pose, attached,
                            (float(opening[0]), float(opening[1])), force, checked,
                            collision))

    # Transit to the pre-grasp: the fingers open to the grasp's opening on the way.
    planning.set_fingers(grasp.opening)
    planning.set_obstacle_pose(step.pick.rotation, step.pick.position)
    way = _transit(planning, q_start, pick.q_lift, (obstacle,), None, rng,
                   execution.clear_rise)
    if way is not None and planning.path_collision(pick.q_lift, pick.q_approach,
                                                   (obstacle,)) is not None:
        way = _transit(planning, q_start, pick.q_approach, (obstacle,), None, rng,
                       execution.clear_rise)
    else:
        way = None if way is None else [*way, pick.q_approach]
    if way is None:
        raise PlanningError(f"step {index + 1}: no collision-free transit to the pick")
    table_part = "the table and the part"
    add("transit", way, pick_pose, (grasp.opening, grasp.opening), (obstacle,),
        checked=table_part)
    add("approach", cartesian_path(planning, pick.q_approach, pick.q_grasp), pick_pose,
        (grasp.opening, grasp.opening), (obstacle,), checked=table_part)
    add("grasp", [pick.q_grasp], pick_pose, (grasp.opening, grasp.width),
        force=execution.grip_force)
    held = "the table; the part in the hand against the table"
    add("lift", cartesian_path(planning, pick.q_grasp, pick.q_lift), pick_pose,
        (grasp.width, grasp.width), held_margin=-HELD_CONTACT_TOLERANCE, checked=held)
    carry = _transit(planning, pick.q_lift, place.q_lift, (), grasp.pose, rng,
                     execution.clear_rise)
    if carry is None:
        raise PlanningError(f"step {index + 1}: no collision-free carry to the place")
    add("carry", carry, pick_pose, (grasp.width, grasp.width),
        held_margin=HELD_TABLE_MARGIN, checked=held)
    add("place", cartesian_path(planning, place.q_lift, place.q_grasp), place_pose,
        (grasp.width, grasp.width), held_margin=-HELD_CONTACT_TOLERANCE, checked=held)
    release = _release_opening(planning, place.q_grasp, release, grasp.opening)
    add("release", [place.q_grasp], place_pose, (grasp.width, release), checked="the table")
    back = cartesian_offset(planning, place.q_grasp,
                            -execution.retreat_distance * phases[-1].tcp[:3, 2])
    retreat = cartesian_path(planning, place.q_grasp, back) if back is not None \
        else [place.q_grasp, place.q_approach]
    up = cartesian_offset(planning, retreat[-1], (0.0, 0.0, execution.rise_height))
    retreat += cartesian_path(planning, retreat[-1], up)[1:] if up is not None \
        else [place.q_lift]
    # A tilted release falls away from the hand: only the table is checked.
    add("retreat", retreat, place_pose, (release, release),
        () if step.place.tilted else (obstacle,),
        checked="the table" if step.place.tilted else table_part)
    return phases


def plan_phases(planning: Scene, steps, rng: np.random.Generator, execution,
                q_start=HOME) -> list[list[Phase]]:
    """Every step's phases (:func:`step_phases`), the first from ``q_start`` (HOME), each
    next one from the end of the retreat before. The planning scene's arm, fingers and
    obstacle are put back as they were (the executor checks its motions in it)."""
    client = planning.client
    arm = planning.arm()
    fingers = [state[0] for state in client.getJointStates(planning.robot, FINGER_JOINTS)]
    obstacle = None if planning.obstacle is None else \
        client.getBasePositionAndOrientation(planning.obstacle)
    try:
        out = []
        q = np.asarray(q_start, dtype=float)
        for index, step in enumerate(steps):
            phases = step_phases(planning, step, q, rng, execution, index)
            out.append(phases)
            q = phases[-1].waypoints[-1]
        return out
    finally:
        planning.set_arm(arm)
        for joint, value in zip(FINGER_JOINTS, fingers):
            client.resetJointState(planning.robot, joint, value, 0.0)
        if obstacle is not None:
            client.resetBasePositionAndOrientation(planning.obstacle, *obstacle)
