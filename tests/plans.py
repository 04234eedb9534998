"""What every regrasp result record must satisfy, on any machine (test helper).

Whether one seeded flip succeeds differs between machines (docs/regrasp.md, "Known
weaknesses": grasp and release contacts are chaotic, and the last bits of floating point
differ). What a record says about itself does not: the plan is a chain of shared grasps
from the observed pose to the goal type, every joint configuration is within the Panda's
limits and puts the hand where the grasp says, each executed step starts where the last
one left the part, the counts add up, and success means the part rests in the goal type.
"""

from __future__ import annotations

import numpy as np

from stableplace.geometry.pose import Pose
from stableplace.geometry.rotations import geodesic_distance
from stableplace.regrasp.execute import FAILURES, KNOCKED
from stableplace.regrasp.graph import INITIAL
from stableplace.regrasp.placements import PlacementType, flip_type
from stableplace.regrasp.planner import PlannerConfig
from stableplace.sim.robot import (IK_ANGLE_TOLERANCE, IK_POSITION_TOLERANCE, Scene,
                                       tcp_pose_for)
from stableplace.regrasp.task import PLAN_FORMAT, RegraspConfig

JOINTS = ("q_approach", "q_grasp", "q_lift")
#: Joint angles are stored to 6 decimals, poses to 8: what that rounding can move the TCP.
ROUNDING = 1e-4


def record_types(result: dict) -> list[PlacementType]:
    """The types of a record as :class:`PlacementType` (the observed one included)."""
    return [PlacementType(t["id"], np.array(t["rotation"]), t["height"], t["score"],
                          symmetric=tuple(np.array(d) for d in t["symmetric"]),
                          axis=None if t["axis"] is None else np.array(t["axis"]),
                          bridge=t["bridge"])
            for t in result["types"]]


def check_node_grasp(scene: Scene, step: dict, phase: str) -> None:
    """The stored joint configurations of one pick or place: within the limits, on the
    step's grasp, and forward kinematics puts the TCP at the grasp on the node's pose
    (within the IK check's tolerances)."""
    node = step[phase]
    joints = node["joints"]
    assert joints["grasp"] == step["grasp"]["index"], (phase, joints["grasp"])
    for name in JOINTS:
        q = np.array(joints[name])
        assert q.shape == (7,), name
        assert np.all(q >= scene.limits.lower - 1e-5) and np.all(q <= scene.limits.upper + 1e-5)
    rotation, position = tcp_pose_for(np.array(node["object_rotation"]),
                                      np.array(node["object_position"]),
                                      np.array(step["grasp"]["pose"]))
    reached_rotation, reached = scene.forward(joints["q_grasp"])
    assert np.linalg.norm(reached - position) <= IK_POSITION_TOLERANCE + ROUNDING, phase
    assert geodesic_distance(reached_rotation, rotation) <= IK_ANGLE_TOLERANCE + ROUNDING
    # The lift pose stands above the grasp (by lift_height, as far as IK reaches it).
    _, lifted = scene.forward(joints["q_lift"])
    assert lifted[2] > reached[2] + 0.05, phase


def check_plan(scene: Scene, result: dict, plan: dict) -> None:
    """A planned chain: from the initial node, each step picking where the last one placed,
    the last placing into the goal type, no longer than the planner allows."""
    steps = plan["steps"]
    assert plan["goal_type"] == result["goal_type"]
    assert 1 <= len(steps) <= PlannerConfig().max_steps
    assert steps[0]["pick"]["node"] == INITIAL
    for first, second in zip(steps, steps[1:]):
        assert first["place"]["node"] == second["pick"]["node"]
        assert first["place"]["type"] == second["pick"]["type"]
        assert first["place"]["tilt_deg"] == 0.0          # only the last may lean
        np.testing.assert_allclose(first["place"]["object_rotation"],
                                   second["pick"]["object_rotation"])
    assert steps[-1]["place"]["type"] == result["goal_type"]
    assert plan["type_sequence"][1:] == [step["place"]["type"] for step in steps]
    assert plan["tilted_release"] == (steps[-1]["place"]["tilt_deg"] > 0)
    # A plan of one plain placement is a one-step solution, which the record must admit.
    if len(steps) == 1 and not plan["tilted_release"]:
        assert result["one_step"]["possible"]
    for step in steps:
        for phase in ("pick", "place"):
            check_node_grasp(scene, step, phase)


def check_regrasp_record(result: dict, executed: bool = True,
                         config: RegraspConfig | None = None) -> None:
    """Everything a :func:`stableplace.regrasp.task.run_regrasp` record guarantees."""
    config = config or RegraspConfig()
    assert result["format"] == PLAN_FORMAT
    types = record_types(result)
    ids = [t.id for t in types]
    assert len(set(ids)) == len(ids) and result["goal_type"] in ids
    initial = result.get("initial")
    if result["goal"] == "flip" and initial is not None:
        # The goal was resolved before the observed placement joined the types.
        predicted = [t for t in types if t.id != result["observed_type"]]
        assert flip_type(predicted, np.array(initial["rotation"])).id == result["goal_type"]
    if result["plan"] is None:
        assert result["success"] is False and result["reason"]
        return
    robot = result.get("robot") or {}
    base = Pose.from_dict(robot["base"]["table"]) if "base" in robot else None
    with Scene(base=base) as scene:
        check_plan(scene, result, result["plan"])
        if not executed:
            return
        steps = result["executed"]
        assert result["steps"] == len(steps) and 1 <= len(steps) <= config.max_executed_steps
        assert result["tipped_placements"] == sum(s["outcome"]["tipped"] for s in steps)
        assert result["knocked"] == sum(s["outcome"]["failure"] == KNOCKED for s in steps)
        for step in steps:
            for phase in ("pick", "place"):
                check_node_grasp(scene, step, phase)
            outcome = step["outcome"]
            assert outcome["ok"] == (outcome["reason"] == "")
            assert not (outcome["retry"] and outcome["ok"])
            assert outcome["retry"] == (outcome["failure"] in FAILURES)
    # The closed loop: a step starts where the tracker saw the part after the one before
    # (replanned from there), or at the planned node the part came to rest near.
    for before, after in zip(steps, steps[1:]):
        assert before["outcome"]["ok"] or before["outcome"]["retry"]  # a failure ends the run
        if before["outcome"]["retry"]:
            continue          # it settled on after the outcome was read
        seen = np.array(before["outcome"]["object_rotation"])
        start = np.array(after["pick"]["object_rotation"])
        distance = np.linalg.norm(np.subtract(after["pick"]["object_position"],
                                              before["outcome"]["object_position"]))
        assert distance <= config.node_distance + 1e-6
        assert geodesic_distance(seen, start) <= np.deg2rad(config.node_angle_deg) + 1e-6
    final, last = result["final"], steps[-1]["outcome"]
    if last["ok"] and not last["retry"]:
        np.testing.assert_allclose(final["rotation"], last["object_rotation"], atol=1e-7)
        np.testing.assert_allclose(final["position"], last["object_position"], atol=1e-7)
    if result["success"]:
        # Every step placed the part, or was knocked before its grasp and picked again.
        assert result["reason"] == ""
        assert all(s["outcome"]["ok"] or s["outcome"]["retry"] for s in steps)
        assert final["angle_to_goal_deg"] <= config.planner.type_tolerance_deg
    else:
        assert result["reason"]
