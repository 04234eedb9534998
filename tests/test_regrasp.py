"""Manipulation graph, planning and execution of regrasps with the Panda (PyBullet)."""

import numpy as np
import pytest

from stableplace.geometry.rotations import angle_between, gravity_direction
from stableplace.objects.catalog import make_part
from stableplace.observation import observe
from stableplace.regrasp.placements import flip_type, oracle_types
from stableplace.regrasp.planner import RegraspPlanner
from stableplace.regrasp.task import placement_types, run_regrasp


@pytest.fixture(scope="module")
def t_nut():
    obj = make_part("t_nut", 0, "test")
    cloud, rotation, position = observe(obj, seed=0)
    return obj, cloud, rotation, position, (cloud.points - position) @ rotation


@pytest.fixture(scope="module")
def oracle_plan(t_nut):
    obj, _, rotation, position, points = t_nut
    types = oracle_types(obj)
    planner = RegraspPlanner(points, types, np.random.default_rng(0))
    goal = flip_type(types, rotation).id
    yield planner, planner.plan(rotation, position, goal), goal
    planner.close()


def test_shortest_path_uses_shared_grasps_only(oracle_plan):
    planner, plan, goal = oracle_plan
    assert len(plan.steps) >= 2
    graph = planner.graph
    for step in plan.steps:
        index = step.grasp.index
        assert graph.graph.has_edge(step.pick.id, step.place.id)
        assert index in graph.edge_grasps(step.pick.id, step.place.id)
        assert index in step.pick.feasible and index in step.place.feasible
        assert step.pick_solution is step.pick.feasible[index]
        assert step.place_solution is step.place.feasible[index]
    for first, second in zip(plan.steps, plan.steps[1:]):
        assert first.place.id == second.pick.id
    assert plan.steps[-1].place.type == goal


def test_the_flip_has_no_one_step_solution(oracle_plan):
    planner, plan, goal = oracle_plan
    assert not plan.one_step["possible"]
    assert planner.graph.one_step_goals(goal) == []


def test_an_object_already_in_the_goal_type_needs_no_step(oracle_plan, t_nut):
    planner, _, _ = oracle_plan
    _, _, rotation, position, _ = t_nut
    initial_type, _ = planner.type_of(rotation)
    assert planner.plan(rotation, position, initial_type).steps == []


@pytest.mark.slow
@pytest.mark.xfail(strict=False, reason="open (#6): the plan goes through a T-nut on its "
                   "narrow long side, which often tips back flat on release; the replan then "
                   "may push the part away (docs/regrasp.md)")
def test_oracle_t_nut_flip_is_executed_with_friction_only(t_nut):
    """Execution: the arm really picks, carries and places; the object ends flipped."""
    obj, _, rotation, position, points = t_nut
    result = run_regrasp(obj, points, oracle_types(obj), rotation, position, "flip",
                         np.random.default_rng(0), execute=True)
    assert not result["one_step"]["possible"]
    assert result["success"], result["reason"]
    assert result["steps"] >= 2
    assert result["final"]["angle_to_goal_deg"] <= 15.0


@pytest.mark.slow
@pytest.mark.xfail(strict=False, reason="open (#6): on t_nut-test-0000 the bundled "
                   "predictor finds the two flat and the end placements but not the long "
                   "sides, and only grasps via a long side link the two flat placements "
                   "with this hand (docs/regrasp.md)")
def test_predicted_t_nut_flip_is_executed_in_several_steps(t_nut):
    """Acceptance (#6): planned with *predicted* placements, executed with friction only."""
    obj, cloud, rotation, position, points = t_nut
    types = placement_types("predicted", obj, cloud, rotation, position, noises=256)
    result = run_regrasp(obj, points, types, rotation, position, "flip",
                         np.random.default_rng(0), execute=True)
    assert result["one_step"] is not None and not result["one_step"]["possible"], result["reason"]
    assert result["success"], result["reason"]
    assert result["steps"] >= 2
    final = np.array(result["final"]["rotation"])
    goal = next(t for t in types if t.id == result["goal_type"])
    assert angle_between(gravity_direction(final), goal.down) <= np.deg2rad(15)
