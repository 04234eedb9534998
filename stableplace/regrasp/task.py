"""One regrasping task end to end: cloud → placement types → plan → (execution) → plan JSON.

Closed loop: after every executed step the object's actual pose is read from the simulator
(what a real robot gets from a pose tracker) and the rest is replanned from it, reusing the
sampled placements and their checked grasps. A placement that settles a little differently
from the plan (a few mm, a few degrees of yaw) therefore does not break the next pick.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from stableplace.errors import StableplaceError
from stableplace.geometry.rotations import angle_between, gravity_direction
from stableplace.regrasp.execute import ExecutionConfig, Executor
from stableplace.regrasp.graph import PlanningError
from stableplace.regrasp.placements import (PlacementType, flip_type, oracle_types,
                                            predicted_types)
from stableplace.regrasp.planner import PlannerConfig, RegraspPlanner
from stableplace.regrasp.scene import Scene
from stableplace.sim.rest import RestConfig, settle

PLAN_FORMAT = "stableplace-regrasp-plan/1"


@dataclass(frozen=True)
class RegraspConfig:
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    execution: ExecutionConfig = field(default_factory=ExecutionConfig)
    noises: int = 1024             # G's outputs when the placements are predicted


def placement_types(source: str, obj, cloud, rotation_in, position_in, noises: int = 1024,
                    seed: int = 0, pipeline=None) -> list[PlacementType]:
    """``"predicted"`` (the pipeline on the cloud) or ``"oracle"`` (the true mesh)."""
    if source == "oracle":
        if obj is None:
            raise StableplaceError("oracle placements need the object's mesh")
        return oracle_types(obj)
    if source != "predicted":
        raise StableplaceError(f"unknown placement source {source!r}; use predicted or oracle")
    from stableplace.predict import Pipeline, PredictConfig
    pipeline = pipeline or Pipeline(config=PredictConfig(noises=noises, seed=seed))
    prediction = pipeline.predict(cloud)
    types = predicted_types(prediction, rotation_in, position_in)
    if not types:
        raise PlanningError("the predictor kept no placement above its score threshold")
    return types


def resolve_goal(goal: str | int, types: list[PlacementType], rotation) -> int:
    if str(goal) == "flip":
        return flip_type(types, rotation).id
    try:
        goal_id = int(goal)
    except ValueError:
        raise StableplaceError(f"goal must be 'flip' or a type id, got {goal!r}") from None
    if goal_id not in {t.id for t in types}:
        raise StableplaceError(f"no placement type {goal_id}; types: "
                               f"{', '.join(str(t.id) for t in types)}")
    return goal_id


def _pose_dict(rotation, position, planner: RegraspPlanner, goal: int) -> dict:
    type_id, angle = planner.type_of(rotation)
    to_goal = angle_between(gravity_direction(rotation), planner.types[goal].down)
    return {"rotation": np.round(rotation, 8).tolist(), "position": np.round(position, 8).tolist(),
            "type": type_id, "angle_to_type_deg": round(float(np.rad2deg(angle)), 3),
            "angle_to_goal_deg": round(float(np.rad2deg(to_goal)), 3)}


def run_regrasp(obj, points: np.ndarray, types: list[PlacementType], rotation_in: np.ndarray,
                position_in: np.ndarray, goal: str | int, rng: np.random.Generator,
                execute: bool = False, gui: bool = False,
                config: RegraspConfig | None = None, only_constrained: bool = False) -> dict:
    """Plan (and execute) the regrasp of an object observed at (rotation_in, position_in).

    Args:
        obj: the real object (needed only to execute, by the simulator).
        points: the observed cloud in the object frame.
        types: placement types to plan with.
        only_constrained: do not execute when one pick-and-place would solve the task
            (the flip experiment redraws those).

    Returns:
        The plan JSON (see docs/regrasp.md); failures are reported in it with a reason,
        not raised.
    """
    config = config or RegraspConfig()
    rotation_in, position_in = np.asarray(rotation_in, float), np.asarray(position_in, float)
    goal_id = resolve_goal(goal, types, rotation_in)
    result = {"format": PLAN_FORMAT, "object": getattr(obj, "name", None),
              "frames": {"world": "z up, table z = 0", "object": "frame of the observation "
                         "pose", "grasp": "TCP (panda_grasptarget): z approach, y closing"},
              "robot": {"urdf": "franka_panda/panda.urdf", "base_position": None,
                        "tcp_link": "panda_grasptarget"},
              "goal": str(goal), "goal_type": goal_id,
              "types": [t.to_dict() for t in types], "timings": {}}
    start = time.perf_counter()
    planner = RegraspPlanner(points, types, rng, config.planner)
    result["robot"]["base_position"] = planner.scene.base_position.tolist()
    result["grasp_candidates"] = len(planner.grasps)
    result["timings"]["grasps"] = round(time.perf_counter() - start, 3)
    result["initial"] = _pose_dict(rotation_in, position_in, planner, goal_id)
    try:
        start = time.perf_counter()
        try:
            plan = planner.plan(rotation_in, position_in, goal_id)
        except PlanningError as error:
            result.update(plan=None, one_step=None, success=False, reason=str(error))
            return result
        finally:
            result["timings"]["plan"] = round(time.perf_counter() - start, 3)
        result["plan"] = plan.to_dict()
        result["one_step"] = plan.one_step
        result["reason"] = ""
        if execute and not (only_constrained and plan.one_step["possible"]):
            start = time.perf_counter()
            _execute(obj, planner, plan, rotation_in, position_in, goal_id, result, gui,
                     config)
            result["timings"]["execute"] = round(time.perf_counter() - start, 3)
        return result
    finally:
        planner.close()


def _execute(obj, planner: RegraspPlanner, plan, rotation, position, goal: int, result: dict,
             gui: bool, config: RegraspConfig) -> None:
    if obj is None:
        raise StableplaceError("--execute needs the object's mesh to simulate")
    executed = []
    with Scene(gui=gui) as scene:
        body = scene.world.add_object(obj, visual=gui)
        scene.world.set_pose(body, rotation, position)
        settle(scene.world, body, RestConfig(max_time=2.0))
        executor = Executor(scene, body, planner.scene, config.execution)
        reason = ""
        for index in range(config.planner.max_steps):
            rotation, position = scene.world.pose(body)
            if planner.in_type(rotation, goal):
                break
            if index > 0:
                try:
                    plan = planner.plan(rotation, position, goal,
                                        max_steps=config.planner.max_steps - index)
                except PlanningError as error:
                    reason = f"replanning after step {index}: {error}"
                    break
            step = plan.steps[0]
            outcome = executor.pick_and_place(step)
            executed.append({**step.to_dict(), "outcome": outcome.to_dict()})
            if not outcome.ok:
                reason = outcome.reason
                break
        rotation, position = scene.world.pose(body)
        success = planner.in_type(rotation, goal)
        if not success and not reason:
            reason = (f"object ended {np.rad2deg(angle_between(gravity_direction(rotation), planner.types[goal].down)):.0f}° "
                      f"from the goal type after {len(executed)} steps")
        result.update(executed=executed, steps=len(executed), success=bool(success),
                      reason="" if success else reason,
                      final=_pose_dict(rotation, position, planner, goal))
