"""Bridge types from the cloud's own hull: the rests the predictor left out, planned through
when the types give no plan (stableplace.regrasp.placements.hull_bridges,
stableplace.regrasp.task.plan_with_bridges)."""

import numpy as np
import pytest
from clouds import box_cloud

from stableplace.geometry.rotations import angle_between, gravity_direction
from stableplace.objects.catalog import make_part
from stableplace.observation import observe
from stableplace.regrasp.graph import PlanningError
from stableplace.regrasp.placements import PlacementType, hull_bridges, oracle_types
from stableplace.regrasp.planner import PIECE_TOLERANCE, PlannerConfig, RegraspPlanner
from stableplace.regrasp.task import plan_with_bridges
from stableplace.sim.robot import Scene

from plans import check_plan


def test_hull_bridges_of_a_box_are_its_faces_no_type_covers():
    points = box_cloud([0.06, 0.04, 0.02])
    lying = PlacementType(3, np.eye(3), 0.01, 0.9)           # on its -z face
    bridges = hull_bridges([lying], points, tolerance_deg=15.0)
    downs = np.array([b.down for b in bridges])
    # The five other faces, each once, the upside-down one (+z) included.
    expected = [[0, 0, 1], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]]
    assert len(bridges) == 5
    for face in expected:
        assert min(float(angle_between(d, face)) for d in downs) < np.deg2rad(2.0), face
    assert [b.id for b in bridges] == [4, 5, 6, 7, 8]
    for bridge in bridges:
        assert bridge.bridge and 0.02 <= bridge.score <= 1.0
        np.testing.assert_allclose(gravity_direction(bridge.rotation), bridge.down)
        np.testing.assert_allclose(bridge.rotation @ bridge.rotation.T, np.eye(3), atol=1e-9)
        # Its height puts the cloud's lowest point on the table.
        lowest = np.min(points @ bridge.rotation.T, axis=0)[2] + bridge.height
        assert abs(lowest) < 1e-9
    # The wide faces are the likelier rests: most probable first.
    assert [b.score for b in bridges] == sorted((b.score for b in bridges), reverse=True)
    # Nothing new once every face is a type.
    assert hull_bridges([lying, *bridges], points, tolerance_deg=15.0) == []


@pytest.fixture(scope="module")
def t_nut_on_its_flange():
    """The demo T-nut lying on its flange (observation seed 3) and its true types but its
    two long sides, as some predictions give them."""
    obj = make_part("t_nut", 0, "test")
    cloud, pose = observe(obj, seed=3)
    types = [t for t in oracle_types(obj) if abs(t.down[1]) < 0.5]
    return obj, pose, pose.to_local(cloud.points), types


def test_the_t_nut_on_its_flange_flips_through_a_long_side_from_its_hull(t_nut_on_its_flange):
    _, pose, points, types = t_nut_on_its_flange
    assert gravity_direction(pose.rotation) @ [0, 0, -1] > 0.99     # lying on its flange
    goal = next(t.id for t in types if t.down[2] > 0.99)              # its other face
    config = PlannerConfig(obstacle_tolerance=PIECE_TOLERANCE)
    planner = RegraspPlanner(points, types, np.random.default_rng(0), config,
                             extra_downs=gravity_direction(pose.rotation)[None])
    try:
        # Without the sides no grasp links the flange to the ends or the other face.
        with pytest.raises(PlanningError, match="no sequence of placement types"):
            planner.plan(pose.rotation, pose.translation, goal)
        plan = plan_with_bridges(planner, pose.rotation, pose.translation, goal)
        bridges = {k: t for k, t in planner.types.items() if t.bridge}
        # The cloud's hull gave back both long sides, and the plan goes through one.
        assert sum(abs(t.down[1]) > 0.95 for t in bridges.values()) == 2
        between = [step.place.type for step in plan.steps[:-1]]
        assert between and all(k in bridges for k in between)
        assert plan.steps[-1].place.type == goal
        # Each step: one grasp feasible in both nodes (joint limits, the TCP at the grasp
        # by forward kinematics, the lift above it), the chain from the initial node.
        record = {"goal_type": goal, "one_step": plan.one_step}
        with Scene(base=planner.scene.base) as scene:
            check_plan(scene, record, plan.to_dict())
        for step in plan.steps:
            assert step.grasp.index in step.pick.feasible
            assert step.grasp.index in step.place.feasible
    finally:
        planner.close()
