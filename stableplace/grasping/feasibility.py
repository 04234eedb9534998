"""Which grasp candidates the Panda can execute on an object in a given pose on the table.

A grasp (TCP pose in the object frame) is feasible for an object pose (R, t) when, in this
order (cheapest first, each stage counted in :class:`FeasibilityReport`):

0. the open hand sliding in along its approach clears the part's convex pieces by
   ``approach_margin`` (:func:`approach_sweep_mask`; the same in every pose, so the
   caller computes it once per grasp and passes it to :func:`prefilter` as ``clear``);
1. its approach direction points down by at least ``90° − max_tilt`` (else the hand would
   come from under the table's horizon);
2. the model of the hand (palm and wrist boxes, the fingers' collision hulls), open to
   the grasp's width + 2 cm (:mod:`stableplace.grasping.hand`), stays above the table;
3. inverse kinematics reaches the TCP pose within joint limits (all grasps of the pose in
   one numpy batch from HOME, random restarts for those it misses,
   :meth:`Scene.solve_ik_batch`; the grasp's answer checked by PyBullet's forward kinematics),
   to within ``grasp_tolerance`` (refined from its own answer when it lands farther:
   ``solve_ik`` accepts 5 mm);
4. the whole robot, fingers open likewise, is free of the table and of the object's obstacle
   (the convex hull of the observed cloud, :meth:`Scene.set_obstacle`); where the batch's
   answer collides, PyBullet's IK (:meth:`Scene.solve_ik`, its posture pulled towards the
   previous solution) gets a second try;
5. the approach pose (``approach_distance`` back along the approach) and the lift pose
   (``lift_height`` straight up) are reachable close to the grasp configuration and free of
   collisions, and the approach→grasp joint segment too.

The same configurations serve both ways: pick = approach → grasp → lift, place = lift →
grasp → retreat to the approach pose.
"""

from __future__ import annotations

import operator
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from stableplace.grasping.candidates import Grasp
from stableplace.grasping.hand import hand_lowest_height
from stableplace.sim.robot import HOME, Scene, tcp_pose_for


@dataclass(frozen=True)
class FeasibilityConfig:
    max_tilt_deg: float = 80.0          # approach angle from straight down
    table_clearance: float = 0.0        # hand model above the table (pre-filter), metres
    approach_distance: float = 0.08
    lift_height: float = 0.10
    #: random restarts of the grasp's IK after HOME (:meth:`Scene.solve_ik_batch`)
    ik_restarts: int = 4
    max_joint_jump: float = 1.2         # rad: approach/lift must stay near the grasp solution
    table_margin: float = 0.0005        # PyBullet's check of the real meshes
    object_margin: float = 0.0
    #: m between the TCP of the grasp configuration (forward kinematics) and the grasp;
    #: farther answers are refined from themselves. 5 mm (IK's own acceptance) by
    #: default: at 0.5 mm the demo T-nut flipped from 11 of 20 initial placements against
    #: 13 of 20 at 5 mm (docs/experiments/2026-12-22-robust-execution.md), though a 10 mm
    #: T-nut grasped 7 mm wide with an answer 1.7 mm off was pinched at its edge.
    grasp_tolerance: float = 0.005
    #: m the open hand keeps from the part's convex pieces all along the approach (and so
    #: the retreat) line, :func:`approach_sweep_mask`; None: not checked.
    approach_margin: float | None = 0.002


@dataclass(frozen=True)
class GraspSolution:
    """Joint configurations (7 arm angles) of one feasible grasp in one object pose."""

    grasp: int
    q_approach: np.ndarray
    q_grasp: np.ndarray
    q_lift: np.ndarray
    tilt: float                         # approach angle from straight down, radians

    def to_dict(self) -> dict:
        return {"grasp": self.grasp, "tilt_deg": round(float(np.rad2deg(self.tilt)), 3),
                **{name: np.round(getattr(self, name), 6).tolist()
                   for name in ("q_approach", "q_grasp", "q_lift")}}


@dataclass
class FeasibilityReport:
    solutions: dict[int, GraspSolution]
    rejected: Counter = field(default_factory=Counter)   # reason → count

    def summary(self) -> str:
        parts = [f"{n} {reason}" for reason, n in self.rejected.most_common()]
        return f"{len(self.solutions)} feasible" + (f" ({', '.join(parts)})" if parts else "")


#: The last grasp lists' (poses, openings): a planner runs stages 1–2 of its one list for
#: every type, roll, tilt and node. Each entry holds a copy of its list, so that no id is
#: reused while it is cached, and matches a list of the same objects in the same order.
_ARRAYS: list[tuple[list, np.ndarray, np.ndarray]] = []


def _grasp_arrays(grasps: list[Grasp]) -> tuple[np.ndarray, np.ndarray]:
    """(G, 4, 4) poses and (G,) pre-grasp openings of ``grasps`` (read only)."""
    for cached, poses, openings in _ARRAYS:
        # Identity, element by element in C (hashing a tuple of ids cost more).
        if len(cached) == len(grasps) and all(map(operator.is_, cached, grasps)):
            return poses, openings
    poses = np.array([g.pose for g in grasps]).reshape(-1, 4, 4)
    openings = np.array([g.opening for g in grasps], dtype=float)
    poses.flags.writeable = openings.flags.writeable = False
    if len(_ARRAYS) >= 4:
        _ARRAYS.pop(0)
    _ARRAYS.append((list(grasps), poses, openings))
    return poses, openings


def approach_tilts(grasps: list[Grasp], rotation: np.ndarray) -> np.ndarray:
    """(G,) angle between each grasp's world approach direction and straight down."""
    approach_z = _grasp_arrays(grasps)[0][:, :3, 2] @ rotation[2]
    return np.arccos(np.clip(-approach_z, -1.0, 1.0))


def approach_sweep_mask(grasps: list[Grasp], part_points: np.ndarray,
                        config: FeasibilityConfig | None = None) -> np.ndarray:
    """Stage 0: (G,) mask of the grasps whose open hand (fingers at the grasp's opening)
    keeps ``approach_margin`` from the part all the way from the approach pose,
    ``approach_distance`` back along TCP z, to the grasp; all True when the margin is
    None. ``part_points``: (M, 3) object frame, the faces of the convex pieces the arm
    is checked against (:func:`~stableplace.grasping.approach.piece_surface_points`).
    Pose-independent: a grasp that fails sweeps its fingers through the part whichever
    way the part lies (:mod:`stableplace.grasping.approach`). The place's retreat backs
    out along the same line, less far, so it is covered too."""
    from stableplace.grasping.approach import approach_clears_part
    config = config or FeasibilityConfig()
    if not grasps or config.approach_margin is None:
        return np.ones(len(grasps), dtype=bool)
    return approach_clears_part(np.array([g.pose for g in grasps]),
                                np.array([g.opening for g in grasps]), part_points,
                                config.approach_distance, config.approach_margin)


def prefilter(grasps: list[Grasp], rotation: np.ndarray, position: np.ndarray,
              config: FeasibilityConfig | None = None, clear: np.ndarray | None = None
              ) -> tuple[np.ndarray, Counter]:
    """Stages 1–2 for all grasps at once, and stage 0 when its (G,) mask ``clear``
    (:func:`approach_sweep_mask`) is given: a (G,) mask and the rejection counts."""
    config = config or FeasibilityConfig()
    rejected: Counter = Counter()
    if not grasps:
        return np.zeros(0, dtype=bool), rejected
    swept = np.ones(len(grasps), dtype=bool) if clear is None else np.asarray(clear, bool)
    rotation, position = np.asarray(rotation, float), np.asarray(position, float)
    poses, openings = _grasp_arrays(grasps)
    steep = approach_tilts(grasps, rotation) <= np.deg2rad(config.max_tilt_deg)
    clear = hand_lowest_height(poses, rotation, position, openings) \
        >= config.table_clearance
    rejected["approach sweeps through the part"] = int(np.sum(~swept))
    rejected["approach too flat"] = int(np.sum(swept & ~steep))
    rejected["hand hits the table"] = int(np.sum(swept & steep & ~clear))
    return swept & steep & clear, rejected


def feasible_grasps(scene: Scene, grasps: list[Grasp], rotation: np.ndarray,
                    position: np.ndarray, rng: np.random.Generator,
                    config: FeasibilityConfig | None = None,
                    worth: np.ndarray | None = None) -> FeasibilityReport:
    """Grasps feasible on the object at (rotation, position); see the module docstring.

    ``scene`` must hold the object's obstacle (:meth:`Scene.set_obstacle`); it is moved to
    the pose. ``worth`` (a (G,) mask) limits the expensive stages 3–5 to grasps the caller
    can use; the others count as "not needed". The robot's joint state is left changed.
    """
    config = config or FeasibilityConfig()
    passed, rejected = prefilter(grasps, rotation, position, config)
    report = FeasibilityReport({}, rejected)
    if not grasps:
        return report
    if worth is not None:
        report.rejected["not needed"] = int(np.sum(passed & ~worth))
        passed &= worth
    rotation, position = np.asarray(rotation, float), np.asarray(position, float)
    scene.set_obstacle_pose(rotation, position)
    tilts = approach_tilts(grasps, rotation)
    bodies = (scene.obstacle,)
    indices = np.flatnonzero(passed)
    targets = [tcp_pose_for(rotation, position, grasps[i].pose) for i in indices]
    # All grasps' IK in one numpy batch: from HOME, then random restarts for the misses.
    batch = scene.solve_ik_batch(np.array([r for r, _ in targets]).reshape(-1, 3, 3),
                                 np.array([t for _, t in targets]).reshape(-1, 3), HOME,
                                 rng, restarts=config.ik_restarts)
    held = []
    seeds: list[np.ndarray] = []
    for index, (tcp_rotation, tcp), q_grasp in zip(indices, targets, batch):
        if q_grasp is None:
            report.rejected["IK failed"] += 1
            continue
        scene.set_fingers(grasps[index].opening)
        q_grasp = _precise(scene, tcp_rotation, tcp, q_grasp, rng, config.grasp_tolerance)
        if q_grasp is None:
            report.rejected["IK imprecise"] += 1
            continue
        if scene.collision(bodies, config.object_margin, config.table_margin) is not None:
            # The arm is redundant: PyBullet's IK, pulled towards its seeds' posture,
            # often finds a configuration of the same hand pose that stays clear.
            q_grasp = scene.solve_ik(tcp_rotation, tcp, rng, seeds=seeds[-1:], restarts=0)
            if q_grasp is not None:
                q_grasp = _precise(scene, tcp_rotation, tcp, q_grasp, rng,
                                   config.grasp_tolerance)
            if q_grasp is None or scene.collision(bodies, config.object_margin,
                                                  config.table_margin) is not None:
                report.rejected["arm collides at the grasp"] += 1
                continue
        seeds.append(q_grasp)
        held.append((index, tcp_rotation, tcp, q_grasp))
    # Approach and lift poses of the grasps left, in one batch, each from its grasp's
    # configuration (so that the joint-space segment stays near the Cartesian one).
    approaches = [tcp - config.approach_distance * r[:, 2] for _, r, tcp, _ in held]
    lifts = [tcp + np.array([0, 0, config.lift_height]) for _, _, tcp, _ in held]
    rotations = np.array([r for _, r, _, _ in held] * 2).reshape(-1, 3, 3)
    q_seeds = np.array([q for *_, q in held] * 2).reshape(-1, 7)
    nearby = scene.solve_ik_batch(rotations, np.array(approaches + lifts).reshape(-1, 3),
                                  q_seeds)
    for k, (index, tcp_rotation, tcp, q_grasp) in enumerate(held):
        grasp = grasps[index]
        scene.set_fingers(grasp.opening)
        q_approach = _nearby(scene, tcp_rotation, approaches[k], q_grasp, rng, config,
                             bodies, guess=nearby[k])
        if q_approach is None or scene.path_collision(q_approach, q_grasp, bodies, step=0.1,
                                                      table_margin=config.table_margin):
            report.rejected["approach pose unreachable"] += 1
            continue
        # Lifted, the object moves with the hand: only the table matters.
        q_lift = _nearby(scene, tcp_rotation, lifts[k], q_grasp, rng, config, (),
                         guess=nearby[len(held) + k])
        if q_lift is None:
            report.rejected["lift pose unreachable"] += 1
            continue
        report.solutions[grasp.index] = GraspSolution(grasp.index, q_approach, q_grasp,
                                                      q_lift, float(tilts[index]))
    return report


def _precise(scene: Scene, rotation: np.ndarray, position: np.ndarray, q: np.ndarray,
             rng: np.random.Generator, tolerance: float) -> np.ndarray | None:
    """``q``, or IK refined from it, whose TCP lies within ``tolerance`` metres of
    ``position`` (the orientation stays within :meth:`Scene.solve_ik`'s check); None when
    refining does not get there. The arm is left at the answer."""
    for _ in range(2):
        if np.linalg.norm(scene.forward(q)[1] - position) <= tolerance:
            return q
        q = scene.solve_ik(rotation, position, rng, seeds=(q,), restarts=0)
        if q is None:
            return None
    return q if np.linalg.norm(scene.forward(q)[1] - position) <= tolerance else None


def _nearby(scene: Scene, rotation: np.ndarray, position: np.ndarray, q_near: np.ndarray,
            rng: np.random.Generator, config: FeasibilityConfig, bodies: tuple,
            guess: np.ndarray | None = None) -> np.ndarray | None:
    """An IK solution near ``q_near`` (so that the joint-space segment between them stays
    close to the Cartesian one), collision-free, or None. ``guess``: a checked solution
    (:meth:`Scene.solve_ik_batch`) tried first; PyBullet's IK from ``q_near`` when there
    is none, it lies too far or it collides."""
    if guess is not None and np.max(np.abs(guess - q_near)) <= config.max_joint_jump:
        scene.set_arm(guess)
        if scene.collision(bodies, config.object_margin, config.table_margin) is None:
            return guess
    q = scene.solve_ik(rotation, position, rng, seeds=(q_near,), restarts=0)
    if q is None or np.max(np.abs(q - q_near)) > config.max_joint_jump:
        return None
    if scene.collision(bodies, config.object_margin, config.table_margin) is not None:
        return None
    return q
