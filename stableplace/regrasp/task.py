"""One regrasping task end to end: cloud → placement types → plan → (execution) → plan JSON.

Closed loop: after every executed step the object's actual pose is read from the simulator
(what a real robot gets from a pose tracker) and the rest is replanned from it, reusing the
sampled placements and their checked grasps. A placement that settles a little differently
from the plan (a few mm, a few degrees of yaw) therefore does not break the next pick.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from stableplace.errors import StableplaceError
from stableplace.geometry.pose import Pose
from stableplace.geometry.rotations import geodesic_distance, gravity_direction
from stableplace.regrasp.execute import (CONTACT_FAILURES, FELL, KNOCKED, ExecutionConfig,
                                        Executor)
from stableplace.regrasp.graph import PlanningError
from stableplace.regrasp.placements import (
    SNAP_DEG,
    PlacementType,
    flip_type,
    hull_bridges,
    oracle_types,
    predicted_types,
    snap_to_faces,
)
from stableplace.regrasp.pivot import PivotPlan
from stableplace.regrasp.pivot_execute import execute_pivot
from stableplace.regrasp.pivot_plan import plan_with_pivot
from stableplace.regrasp.plan_file import phase_dict, robot_dict
from stableplace.regrasp.planner import (
    PIECE_TOLERANCE,
    PlannerConfig,
    RegraspPlanner,
    check_reach,
)
from stableplace.regrasp.support import table_contact_points
from stableplace.regrasp.trajectory import MAX_JOINT_STEP, PHASES, plan_phases
from stableplace.sim.rest import RestConfig, settle
from stableplace.sim.robot import Scene, base_pose

PLAN_FORMAT = "stableplace-regrasp-plan/2"
#: De-duplication angle of G's outputs for regrasping (``predict`` uses 10°): the narrow
#: intermediate placements a flip goes through are rare outputs of G next to common ones,
#: and with 10° the demo's T-nut was planned through a placement that tipped over.
REGRASP_DUPLICATE_DEG = 3.0
#: Without bridges, regrasping plans only through placements D is confident of: no
#: rescued hull faces (``PredictConfig.hull_rescue_threshold`` at 1 turns the rescue
#: off). As goals they failed: a doubtful flip goal that no grasp chain reaches.
REGRASP_RESCUE_THRESHOLD = 1.0
#: With bridges, hull faces D scores above this (and below its threshold) that no
#: confident placement covers are kept as *bridge* types: intermediate placements a plan
#: may pass through, never a flip goal (a goal D doubts is the rescue's failure above).
#: The flips of the random objects lack such intermediates: the true types link 015 and
#: 022, the confident predicted ones do not. With bridges 26 of 35 of their flips, 23 of
#: 36 without (docs/experiments/2026-12-14-flip-experiments.md).
REGRASP_BRIDGE_THRESHOLD = 0.5
REGRASP_BRIDGES = True
#: ``PredictConfig.min_hull_tip_deg`` for regrasping: off. The planner weighs margins
#: itself (placement quality, tilted releases below the tipping angle, the closed loop
#: after a tip), and the narrow intermediate placements a flip goes through, like a T-nut
#: on its long side, are the marginal rests the filter would drop.
REGRASP_MIN_HULL_TIP_DEG = 0.0


#: Distinct orientations of G that reach R and D for regrasping (``predict``: 64, a CPU
#: budget): the narrow intermediate placements a flip needs, like a T-nut on its long side,
#: are rare outputs of G and fall out of the first 64.
REGRASP_MAX_ORIENTATIONS = 256


def regrasp_predict_config(noises: int, seed: int,
                           max_orientations: int = REGRASP_MAX_ORIENTATIONS,
                           bridges: bool = REGRASP_BRIDGES):
    """The pipeline's settings with the regrasp side's de-duplication, orientation budget,
    no margin filter and no rescue (or, with ``bridges``, the rescue that finds the bridge
    types); the demo and :func:`placement_types` share it."""
    from stableplace.predict import PredictConfig
    return PredictConfig(noises=noises, seed=seed, duplicate_deg=REGRASP_DUPLICATE_DEG,
                         hull_rescue_threshold=REGRASP_BRIDGE_THRESHOLD if bridges
                         else REGRASP_RESCUE_THRESHOLD,
                         max_orientations=max_orientations,
                         min_hull_tip_deg=REGRASP_MIN_HULL_TIP_DEG)


@dataclass(frozen=True)
class RegraspConfig:
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    execution: ExecutionConfig = field(default_factory=ExecutionConfig)
    noises: int = 1024             # G's outputs when the placements are predicted
    #: Pick-and-place steps executed at most, retries included: a part that tips over on
    #: release is picked again from where it came to rest (closed loop).
    max_executed_steps: int = 6
    #: A placed object this close to its planned node continues the plan; else replanned.
    node_distance: float = 0.008
    node_angle_deg: float = 5.0
    #: A type the part tipped out of this many times on release is not planned through
    #: again (0: never avoided). Twice: one tip can be bad luck (`collar-test-0000` of the
    #: flip experiment tips off its side once, stays the second time and flips), and the
    #: acceptance T-nut's long side, which tips every time, still leaves 2 of the 6 steps.
    #: A tilted release the part fell elsewhere from as often is not planned with again.
    avoid_after_tips: int = 2
    #: Complete the cloud with the unseen face it rests on (support.table_contact_points)
    #: before grasps are sampled.
    table_contact: bool = True
    #: Concave parts as convex pieces, in the simulator (the mesh's pieces,
    #: ``World.add_object(collision="pieces")``) and in planning (the cloud's,
    #: ``PlannerConfig.obstacle_tolerance``), instead of one convex hull in both: fingers
    #: can then go into a concavity, and meet the part there. On since the flip
    #: experiments of 2026-12-15 (random objects 23 of 36, was 15;
    #: docs/experiments/2026-12-14-flip-experiments.md).
    convex_pieces: bool = True
    #: When no plan through placements reaches the goal type, plan tilted releases into
    #: it as well (:mod:`stableplace.regrasp.tilts`; off: ``PlannerConfig.tilts`` None).
    tilted_releases: bool = True
    #: Where no pick-and-place sequence reaches the goal type, plan a pivot on the table
    #: first (:mod:`stableplace.regrasp.pivot_plan`).
    pivots: bool = True
    #: Where the types give no plan, plan again with the resting faces of the cloud's
    #: hull that no type covers as bridges (:func:`plan_with_bridges`), before pivots.
    hull_bridges: bool = True


#: Where a regrasp's placement types come from (:func:`placement_types`).
PLACEMENT_SOURCES = ("predicted", "oracle")


def check_placement_source(source: str) -> str:
    if source not in PLACEMENT_SOURCES:
        raise StableplaceError(f"unknown placement source {source!r} (--placements); use "
                               f"{' or '.join(PLACEMENT_SOURCES)}")
    return source


def placement_types(source: str, obj, cloud, pose_in: Pose, noises: int = 1024,
                    seed: int = 0, pipeline=None,
                    max_orientations: int = REGRASP_MAX_ORIENTATIONS,
                    snap_deg: float = SNAP_DEG) -> list[PlacementType]:
    """``"predicted"`` (the pipeline on the cloud) or ``"oracle"`` (the true mesh), in the
    object frame of the observation ``pose_in``.

    Predicted types for regrasping differ from ``stableplace predict``'s in four documented
    ways (docs/regrasp.md), all on the regrasp side only: no rescued hull faces
    (:data:`REGRASP_RESCUE_THRESHOLD`), G's outputs de-duplicated at
    :data:`REGRASP_DUPLICATE_DEG`, up to ``max_orientations`` distinct orientations go to
    R and D (:data:`REGRASP_MAX_ORIENTATIONS`), and each type is turned onto the nearest
    resting face of the observed cloud's hull (:func:`types_from_prediction`). The score
    threshold and the other pipeline settings stay the pipeline's. (:func:`run_regrasp`
    adds the observed placement, :func:`with_observed_type`.)
    """
    if check_placement_source(source) == "oracle":
        if obj is None:
            raise StableplaceError("oracle placements need the object's mesh")
        return oracle_types(obj)
    from stableplace.predict import Pipeline
    pipeline = pipeline or Pipeline(config=regrasp_predict_config(noises, seed,
                                                                  max_orientations))
    types = types_from_prediction(pipeline.predict(cloud), cloud, pose_in, snap_deg,
                                  pipeline.config.score_threshold)
    if not types:
        raise PlanningError("the predictor kept no placement above its score threshold "
                            "that the observed cloud can rest on")
    return types


def types_from_prediction(prediction, cloud, pose_in: Pose,
                          snap_deg: float = SNAP_DEG,
                          score_threshold: float | None = None) -> list[PlacementType]:
    """The prediction's types in the object frame of the observation ``pose_in``, each turned onto
    the nearest resting face of the observed cloud's hull within ``snap_deg`` (0: not at
    all; :func:`stableplace.regrasp.placements.snap_to_faces`, which also drops types the
    cloud says the part cannot rest in). A type scored at most ``score_threshold`` (the
    pipeline's: only a rescued hull face is) is a bridge."""
    types = [replace(t, bridge=score_threshold is not None and t.score <= score_threshold)
             for t in predicted_types(prediction, pose_in)]
    if types and snap_deg > 0:
        points = pose_in.to_local(cloud.points)
        types = snap_to_faces(types, points, max_deg=snap_deg)
    return types


def with_observed_type(types: list[PlacementType], rotation: np.ndarray, position: np.ndarray,
                       tolerance_deg: float) -> list[PlacementType]:
    """The types plus the observed initial placement as one more, when no type lies within
    ``tolerance_deg`` of it: the part was seen resting so, which makes it a stable
    placement (score 1) whatever the predictor kept, and placing it back in that type at
    another yaw can be what opens the way (the arm reaches other grasps there)."""
    down = gravity_direction(rotation)
    if any(t.angle_to(down) <= np.deg2rad(tolerance_deg) for t in types):
        return types
    observed = PlacementType(max(t.id for t in types) + 1, np.asarray(rotation, float),
                             float(position[2]), 1.0, axis=types[0].axis)
    return [*types, observed]


def check_goal(goal: str | int) -> str | int:
    """``goal`` if it is ``"flip"`` or a type id, else a one-line error: checked before
    the seconds of observing and predicting that come before :func:`resolve_goal`."""
    if str(goal) != "flip" and not str(goal).lstrip("-").isdigit():
        raise StableplaceError(f"goal must be 'flip' or a type id, got {goal!r}")
    return goal


def resolve_goal(goal: str | int, types: list[PlacementType], rotation) -> int:
    if str(check_goal(goal)) == "flip":
        return flip_type(types, rotation).id
    goal_id = int(goal)
    if goal_id not in {t.id for t in types}:
        raise StableplaceError(f"no placement type {goal_id}; types: "
                               f"{', '.join(str(t.id) for t in types)}")
    return goal_id


def _pose_dict(rotation, position, planner: RegraspPlanner, goal: int) -> dict:
    type_id, angle = planner.type_of(rotation)
    to_goal = planner.types[goal].angle_to(gravity_direction(rotation))
    return {"rotation": np.round(rotation, 8).tolist(), "position": np.round(position, 8).tolist(),
            "type": type_id, "angle_to_type_deg": round(float(np.rad2deg(angle)), 3),
            "angle_to_goal_deg": round(float(np.rad2deg(to_goal)), 3)}


def run_regrasp(obj, points: np.ndarray, types: list[PlacementType], pose_in: Pose,
                goal: str | int, rng: np.random.Generator,
                execute: bool = False, gui: bool = False,
                config: RegraspConfig | None = None, only_constrained: bool = False,
                base: Pose | None = None, table_from_input: Pose | None = None,
                mesh_pose: Pose | None = None, trajectories: bool = True,
                recorder=None) -> dict:
    """Plan (and execute) the regrasp of an object observed at ``pose_in``.

    Args:
        obj: the real object (needed only to execute, by the simulator).
        points: the observed cloud in the object frame.
        types: placement types to plan with.
        only_constrained: do not execute when one pick-and-place would solve the task
            (the flip experiment redraws those).
        base: the robot base, ``panda_link0`` → table, upright
            (:func:`stableplace.sim.robot.base_pose`); None: the default one.
        table_from_input: input frame → table frame, when the cloud came in another
            frame: the plan's poses are then also given in it (docs/plan-format.md).
        mesh_pose: ``obj``'s mesh frame → the object frame at observation, when they
            differ (a cloud's own frame): the simulator puts the mesh there, the executor
            tracks the part in the object frame.
        trajectories: also compute every step's phases (:mod:`stableplace.regrasp.
            trajectory`) into the plan; done before any execution.
        recorder: an :class:`~stableplace.regrasp.recording.ExecutionRecorder` that samples
            the execution's states (for an animation); they are not put into the result.

    Returns:
        The plan JSON (see docs/regrasp.md); failures are reported in it with a reason,
        not raised.
    """
    config = config or RegraspConfig()
    rotation_in, position_in = pose_in.rotation, pose_in.translation
    goal_id = resolve_goal(goal, types, rotation_in)
    predicted_ids = {t.id for t in types}
    types = with_observed_type(types, rotation_in, position_in,
                               config.planner.type_tolerance_deg)
    result = {"format": PLAN_FORMAT, "object": getattr(obj, "name", None),
              "frames": {"world": "the table frame: z up, table z = 0",
                         "object": "frame of the observation pose",
                         "grasp": "TCP (panda_grasptarget): z approach, y closing",
                         "table_from_input": (Pose.identity() if table_from_input is None
                                              else table_from_input).to_dict()},
              "robot": None,
              "goal": str(goal), "goal_type": goal_id,
              "types": [t.to_dict() for t in types],
              "observed_type": next((t.id for t in types if t.id not in predicted_ids), None),
              "timings": {}}
    start = time.perf_counter()
    bottom = (table_contact_points(points, gravity_direction(rotation_in))
              if config.table_contact else np.zeros((0, 3)))
    points = np.vstack([points, bottom])
    result["table_contact_points"] = len(bottom)
    try:
        # Seconds of grasp sampling are wasted on a part the arm cannot reach at all.
        check_reach(base_pose() if base is None else base,
                    position_in + rotation_in @ points.mean(axis=0))
        planner_config = config.planner
        if config.convex_pieces and planner_config.obstacle_tolerance <= 0:
            planner_config = replace(planner_config, obstacle_tolerance=PIECE_TOLERANCE)
        if not config.tilted_releases:
            planner_config = replace(planner_config, tilts=None)
        planner = RegraspPlanner(points, types, rng, planner_config,
                                 extra_downs=gravity_direction(rotation_in)[None], base=base)
    except PlanningError as error:          # e.g. no antipodal grasp fits the hand
        with Scene(base=base) as scene:     # the robot as it would have planned
            result["robot"] = robot_dict(scene, table_from_input)
        result.update(plan=None, one_step=None, success=False, reason=str(error))
        result["timings"]["grasps"] = round(time.perf_counter() - start, 3)
        return result
    result["robot"] = robot_dict(planner.scene, table_from_input)
    result["grasp_candidates"] = len(planner.grasps)
    # Placement quality per type (score × support width, planner.placement_quality): the
    # planner's preference among equally short plans.
    result["type_quality"] = {str(k): round(v, 4) for k, v in planner.quality.items()}
    result["timings"]["grasps"] = round(time.perf_counter() - start, 3)
    result["initial"] = _pose_dict(rotation_in, position_in, planner, goal_id)
    try:
        start = time.perf_counter()
        pivot = None
        try:
            plan = plan_with_bridges(planner, rotation_in, position_in, goal_id,
                                     config.hull_bridges)
        except PlanningError as error:
            pivot, why = _pivot_first(planner, rotation_in, position_in, goal_id, rng,
                                      config, error)
            if pivot is None:
                result.update(plan=None, one_step=None, success=False,
                              reason=f"{error}{why}")
                return result
            plan = pivot.then
        finally:
            result["timings"]["plan"] = round(time.perf_counter() - start, 3)
            # Bridges from the cloud's hull (plan_with_bridges) are types planned with.
            result["types"] = [t.to_dict() for t in planner.types.values()]
        result["plan"] = plan.to_dict()
        result["plan"]["pivot"] = None if pivot is None else pivot.to_dict()
        # A move within the part's type that brings the pivot into the arm's reach.
        before = None if pivot is None else pivot.before
        result["plan"]["before_pivot"] = None if before is None else before.to_dict()
        result["one_step"] = plan.one_step
        result["reason"] = ""
        if trajectories:
            start = time.perf_counter()
            _add_phases(result["plan"], planner, plan, rng, config, table_from_input)
            if before is not None:
                _add_phases(result["plan"]["before_pivot"], planner, before, rng, config,
                            table_from_input)
            result["timings"]["trajectories"] = round(time.perf_counter() - start, 3)
        if execute and not (only_constrained and plan.one_step["possible"]):
            start = time.perf_counter()
            _execute(obj, planner, plan, rotation_in, position_in, goal_id, result, gui,
                     config, mesh_pose, recorder,
                     pivot=pivot)
            result["timings"]["execute"] = round(time.perf_counter() - start, 3)
        return result
    finally:
        planner.close()


def plan_with_bridges(planner: RegraspPlanner, rotation, position, goal: int,
                      bridges: bool = True):
    """``planner.plan``; where it has no plan and ``bridges``, once more with the cloud's
    own resting faces that no type covers added as bridge types
    (:func:`~stableplace.regrasp.placements.hull_bridges`, added to the planner for good:
    later replans use them too). Raises :class:`PlanningError` with both reasons.

    A predictor can leave out the narrow rest a flip goes through: of the demo T-nut's 20
    observations of ``benchmarks/bench_flip_robustness.py`` lying on its flange, two
    predicted neither long side, the only placements whose grasps link the flange to its
    other face for this hand."""
    try:
        return planner.plan(rotation, position, goal)
    except PlanningError as error:
        added = hull_bridges(list(planner.types.values()), planner.points,
                             planner.config.type_tolerance_deg) if bridges else []
        if not added:
            raise
        planner.add_types(added)
        try:
            return planner.plan(rotation, position, goal)
        except PlanningError as again:
            raise PlanningError(f"{error}; with {len(added)} resting faces of the cloud's "
                                f"hull as bridge types: {again}") from None


def _pivot_first(planner: RegraspPlanner, rotation, position, goal: int,
                 rng: np.random.Generator, config: RegraspConfig, error: PlanningError):
    """(a pivot-first plan (:mod:`stableplace.regrasp.pivot_plan`) where pick-and-place
    has none, or None; "" or why not, to append to the planner's reason)."""
    if not config.pivots:
        return None, ""
    try:
        pivot = plan_with_pivot(planner, rotation, position, goal, rng)
    except PlanningError as why:
        return None, f"; {why}"
    pivot.then.one_step = {"possible": False, "reason": str(error)}
    return pivot, ""


def _add_phases(plan_data: dict, planner: RegraspPlanner, plan, rng: np.random.Generator,
                config: RegraspConfig, table_from_input: Pose | None) -> None:
    """Every step's phases into the plan dict (``phases`` per step), or, when a transit
    or carry has no collision-free path, ``trajectory_reason``. A child of ``rng`` draws
    the transits' searches: the planner's own draws, and so a closed loop's replans,
    stay what they were without them."""
    plan_data["phases_order"] = list(PHASES)
    plan_data["max_joint_step_rad"] = MAX_JOINT_STEP
    try:
        phases = plan_phases(planner.scene, plan.steps, rng.spawn(1)[0], config.execution)
    except PlanningError as error:
        plan_data["trajectory_reason"] = str(error)
        for step in plan_data["steps"]:
            step["phases"] = None
        return
    plan_data["trajectory_reason"] = ""
    for step, step_phases in zip(plan_data["steps"], phases):
        step["phases"] = [phase_dict(phase, table_from_input) for phase in step_phases]
        collisions = [p["collision"] for p in step["phases"] if p["collision"]]
        step["collision_free"] = not collisions


def _execute_pivot(executor: Executor, pivot, steps: list, result: dict,
                   config: RegraspConfig, key: str = "pivot_outcome") -> list:
    """Run a pivot (:mod:`stableplace.regrasp.pivot_execute`): the plan's, first, its
    outcome into ``result["pivot_outcome"]``, or one planned when a replan found no
    pick-and-place (``key="replan_pivots"``: the pivot and its outcome appended to that
    list). The steps after it, or none (replanned from where the part lies) when it left
    the part off its planned end pose, which the steps start from (the executor runs the
    pivot from the tracked pose, so a part that had moved ends elsewhere too)."""
    outcome = execute_pivot(executor, pivot)
    if key == "pivot_outcome":
        result[key] = outcome.to_dict()
    else:
        result.setdefault(key, []).append({"pivot": pivot.to_dict(),
                                           "outcome": outcome.to_dict()})
    end = pivot.end_pose
    near = (np.linalg.norm(outcome.position - end[:3, 3]) <= config.node_distance
            and geodesic_distance(outcome.rotation, end[:3, :3])
            <= np.deg2rad(config.node_angle_deg))
    return steps if near else []


def _at_node(outcome, node, config: RegraspConfig) -> bool:
    """Whether a placed object rests at its planned node, within the tolerances."""
    return bool(not outcome.tipped
                and np.linalg.norm(outcome.position - node.position) <= config.node_distance
                and geodesic_distance(outcome.rotation, node.rotation)
                <= np.deg2rad(config.node_angle_deg))


def _execute(obj, planner: RegraspPlanner, plan, rotation, position, goal: int, result: dict,
             gui: bool, config: RegraspConfig, mesh_pose: Pose | None = None,
             recorder=None, pivot=None) -> None:
    if obj is None:
        raise StableplaceError("--execute needs the object's mesh to simulate")
    executed = []
    with Scene(gui=gui, base=planner.scene.base) as scene:
        body = scene.world.add_object(obj, visual=gui,
                                      collision="pieces" if config.convex_pieces else "hull")
        if mesh_pose is None:
            scene.world.set_pose(body, rotation, position)
        else:               # the mesh where its observation put it, in the object frame
            sim = Pose(rotation, position) @ mesh_pose
            scene.world.set_pose(body, sim.rotation, sim.translation)
        settle(scene.world, body, RestConfig(max_time=2.0))
        if recorder is not None:
            recorder.attach(scene, body)
        executor = Executor(scene, body, planner.scene, config.execution, points=planner.points,
                            object_frame=None if mesh_pose is None else mesh_pose.matrix)
        reason = ""
        steps = list(plan.steps)
        # The plan's pivot (a PivotFirst): run now, or queued after its move within the
        # part's type; the loop runs a queued pivot (a PivotPlan) where it comes up.
        plan_pivot = None if pivot is None else pivot.pivot
        if pivot is not None and pivot.before is None:
            steps = _execute_pivot(executor, pivot.pivot, steps, result, config)
        elif pivot is not None:
            steps = pivot.actions()
        grasp_failed = False              # the last step's grasp failed on the table
        tips: dict[int, int] = {}         # placement type → times the part tipped out of it
        falls: dict[int, int] = {}        # tilted release → times it fell elsewhere
        for index in range(config.max_executed_steps):
            rotation, position = executor.object_pose()
            if planner.in_type(rotation, goal):
                break
            if not steps and grasp_failed and config.pivots:
                # A grasp has already failed on the table here: a pivot straight into
                # the goal type, where there is one, needs no grasp that lifts the part
                # (the 10 mm T-nut slipped out of every grasp across its 6.9 mm stem).
                try:
                    direct = plan_with_pivot(planner, rotation, position, goal,
                                             executor.rng, into_goal_only=True)
                except PlanningError:
                    direct = None
                if direct is not None:
                    steps = direct.actions()
                    grasp_failed = False
            if not steps:
                try:
                    steps = list(plan_with_bridges(planner, rotation, position, goal,
                                                   config.hull_bridges).steps)
                except PlanningError as error:
                    # No pick-and-place from where the part lies now (its grasps failed
                    # on the table, say): a pivot from here, as at the start. It counts
                    # as a step of the loop's budget.
                    later, why = _pivot_first(planner, rotation, position, goal,
                                              executor.rng, config, error)
                    if later is None:
                        reason = f"replanning after step {index}: {error}{why}"
                        break
                    steps = later.actions()
            step = steps.pop(0)
            if isinstance(step, PivotPlan):
                steps = _execute_pivot(executor, step, steps, result, config,
                                       key="pivot_outcome" if step is plan_pivot
                                       else "replan_pivots")
                continue
            outcome = executor.pick_and_place(step)
            executed.append({**step.to_dict(), "outcome": outcome.to_dict()})
            if outcome.retry:
                # Knocked before the grasp, the grasp missed, or the part fell from the
                # hand: on the table, so wait until it rests and plan again from where
                # the tracker sees it, with another grasp (the same one is the same
                # motion relative to the part: a T-nut was knocked by one grasp twice
                # so). The loop's step budget bounds the retries.
                settle(scene.world, body, RestConfig(max_time=4.0))
                if outcome.failure in CONTACT_FAILURES:
                    # The contacts failed, not the way there: none of their grasps again.
                    planner.avoid_contacts(step.grasp.index)
                else:
                    planner.avoid_grasp(step.grasp.index)
                steps = []
                grasp_failed = True
                continue
            grasp_failed = False
            if not outcome.ok:
                reason = outcome.reason
                break
            # Tipped out of its type, not rolled within it (a ring on its side rolls and
            # is still on its side: tipped by the gravity direction, not by the type).
            if outcome.tipped and step.place.type != goal \
                    and not planner.in_type(outcome.rotation, step.place.type):
                tips[step.place.type] = tips.get(step.place.type, 0) + 1
                if 0 < config.avoid_after_tips <= tips[step.place.type]:
                    planner.avoid(step.place.type)
            # A tilted release that let the part fall onto another face: as a type above.
            if outcome.tipped and step.place.tilted and not planner.in_type(outcome.rotation,
                                                                            goal):
                falls[step.place.release] = falls.get(step.place.release, 0) + 1
                if 0 < config.avoid_after_tips <= falls[step.place.release]:
                    planner.avoid_release(step.place.release)
            if not _at_node(outcome, step.place, config):
                # Off the planned node (tipped, or settled elsewhere): replan from where
                # the tracker sees it. Close to it, the rest of the plan stays valid: its
                # grasps were checked at the node, and a few mm are within the opening
                # margin of the fingers (a replan would check only a random subset of the
                # grasps at the new pose and could miss the planned one).
                steps = []
        rotation, position = executor.object_pose()
        # A failed step ends the run wherever the part is: in the hand, say, turned into
        # the goal's orientation (that was once counted as a success).
        resting = executor.part_rests_on_table()
        success = not reason and resting and planner.in_type(rotation, goal)
        tipped = sum(bool(e["outcome"]["tipped"]) for e in executed)
        if not success and not reason:
            off = np.rad2deg(planner.types[goal].angle_to(gravity_direction(rotation)))
            reason = f"object ended {off:.0f}° from the goal type after {len(executed)} steps" \
                if resting else "the object did not end resting on the table"
        if not success and tipped:
            reason += f" ({tipped} placement{'s' if tipped > 1 else ''} tipped over on release)"
        failures = [e["outcome"]["failure"] for e in executed]
        knocked = failures.count(KNOCKED)
        if not success and knocked:
            reason += f" (the arm knocked the part {knocked} time{'s' if knocked > 1 else ''}" \
                      " before a grasp)"
        fell = failures.count(FELL)
        if not success and fell:
            reason += f" (the part fell from the hand {fell} time{'s' if fell > 1 else ''})"
        result.update(executed=executed, steps=len(executed), success=bool(success),
                      tipped_placements=tipped, knocked=knocked,
                      reason="" if success else reason,
                      final=_pose_dict(rotation, position, planner, goal))
