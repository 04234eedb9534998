"""The swept hand along a grasp's approach (grasping/approach.py) and the grasp-precision and
avoided-grasp rules of planning that go with it."""

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from stableplace.grasping.approach import (
    approach_clears_part,
    piece_surface_points,
    points_in_swept_hand,
    points_in_swept_hand_sampled,
)
from stableplace.grasping.candidates import Grasp
from stableplace.grasping.feasibility import FeasibilityConfig, approach_sweep_mask, prefilter
from stableplace.grasping.hand import PALM_HIGH, points_inside_hand
from stableplace.regrasp.graph import INITIAL, ManipulationGraph, Node, PlanningError


def box_surface(low, high, spacing=0.001) -> np.ndarray:
    """Points on the faces of the axis-aligned box [low, high], a grid ``spacing`` apart."""
    low, high = np.asarray(low, float), np.asarray(high, float)
    axes = [np.arange(lo, hi + 1e-9, spacing) for lo, hi in zip(low, high)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    on_face = np.any(np.isclose(grid, low) | np.isclose(grid, high), axis=1)
    return grid[on_face]


@pytest.mark.parametrize("opening", [0.03, 0.08])
@pytest.mark.parametrize("margin", [0.0, 0.002])
def test_the_exact_sweep_agrees_with_the_hand_model_at_many_shifts(opening, margin):
    rng = np.random.default_rng(0)
    points = rng.uniform([-0.07, -0.12, -0.32], [0.07, 0.12, 0.02], (6000, 3))
    exact = points_in_swept_hand(points, opening, 0.08, margin)
    sampled = points_in_swept_hand_sampled(points, opening, 0.08, margin)
    assert 500 < exact.sum() < len(points) - 500       # both kinds of point are drawn
    # The sampled twin can only miss (between its shifts), never add.
    assert not np.any(sampled & ~exact)
    assert np.sum(exact & ~sampled) <= 2


def test_the_sweep_holds_the_hand_at_the_grasp_and_what_it_passed_on_the_way():
    rng = np.random.default_rng(1)
    points = rng.uniform([-0.07, -0.12, -0.32], [0.07, 0.12, 0.02], (3000, 3))
    swept = points_in_swept_hand(points, 0.05, 0.08)
    assert np.all(swept[points_inside_hand(points, 0.05)])
    # Ahead of the fingertips (TCP z > 7.2 mm) the hand never was.
    assert not np.any(swept[points[:, 2] > 0.0073])
    assert not np.any(points_in_swept_hand(points, 0.05, 0.0) & ~points_inside_hand(points, 0.05))


def grasp_at(x: float, index: int = 0) -> Grasp:
    """A grasp 30 mm wide whose TCP frame is the object frame shifted by x."""
    pose = np.eye(4)
    pose[0, 3] = x
    return Grasp(index, pose, 0.03, np.array([[x, -0.015, 0.0], [x, 0.015, 0.0]]), 0.01)


def test_a_grasp_whose_approach_sweeps_through_the_part_is_rejected_one_that_clears_kept():
    """A bar lies behind the palm's side at the first grasp: clear of the hand there, but
    the palm came down through it from the approach pose 8 cm back. The second grasp, 10 cm
    to the side, clears it all the way; the third passes 1 mm beside the swept palm, and
    only a 2 mm margin rejects it."""
    y = PALM_HIGH[1]
    bar = box_surface([-0.02, y - 0.03, -0.19], [0.02, y - 0.005, -0.16])
    beside = box_surface([-0.02, y + 0.001, -0.19], [0.02, y + 0.02, -0.16])
    first, second = grasp_at(0.0, 0), grasp_at(0.1, 1)
    assert not points_inside_hand(bar, first.opening).any()     # clear at the grasp itself
    assert list(approach_clears_part(np.array([first.pose, second.pose]),
                                     [first.opening, second.opening], bar, 0.08, 0.0)) \
        == [False, True]
    config = FeasibilityConfig(approach_margin=0.002)
    assert list(approach_sweep_mask([first, second], bar, config)) == [False, True]
    assert list(approach_sweep_mask([first], beside, FeasibilityConfig(approach_margin=0.0))) \
        == [True]
    assert list(approach_sweep_mask([first], beside, config)) == [False]
    assert list(approach_sweep_mask([first], bar, FeasibilityConfig(approach_margin=None))) \
        == [True]
    # Stage 0 in the prefilter: rejected and counted, whatever the pose.
    mask, rejected = prefilter([first, second], np.eye(3), np.array([0.0, 0.0, 0.3]), config,
                               clear=approach_sweep_mask([first, second], bar, config))
    assert not mask[0] and rejected["approach sweeps through the part"] == 1


def test_piece_surface_points_lie_on_the_hulls_and_cover_their_faces():
    rng = np.random.default_rng(2)
    cube = rng.uniform(-0.02, 0.02, (400, 3))
    slab = rng.uniform([0.03, -0.01, -0.002], [0.07, 0.01, 0.002], (400, 3))
    samples = piece_surface_points([cube, slab], spacing=0.004)
    for piece in (cube, slab):
        hull = ConvexHull(piece)
        # Every sample of a piece is on some hull's faces: within 1e-9 of its planes.
        distance = samples @ hull.equations[:, :3].T + hull.equations[:, 3]
        on_this = np.all(distance <= 1e-9, axis=1) & np.any(np.abs(distance) <= 1e-9, axis=1)
        assert on_this.any()
        # Every point of the hull's faces has a sample near it (the grid's spacing).
        faces = piece[hull.simplices]
        weights = rng.dirichlet(np.ones(3), len(faces))
        probes = np.einsum("fk,fkj->fj", weights, faces)
        gaps = np.linalg.norm(probes[:, None] - samples[None], axis=2).min(axis=1)
        assert gaps.max() <= 0.004 * np.sqrt(3) + 1e-9


def test_a_dropped_grasp_leaves_every_node_and_the_edges_it_alone_made():
    graph = ManipulationGraph(scene=None, grasps=[])
    for node_id, type_id in ((INITIAL, 0), (1, 1), (2, 2)):
        graph.nodes[node_id] = Node(node_id, type_id, np.eye(3), np.zeros(3),
                                    feasible={0: None, 1: None} if node_id != 2 else {0: None})
        graph.graph.add_node(node_id, type=type_id)
    graph.graph.add_edge(INITIAL, 1, grasps=[0, 1])
    graph.graph.add_edge(1, 2, grasps=[0])
    assert graph.shortest_path(2) == [INITIAL, 1, 2]
    graph.drop_grasp(0)
    assert graph.edge_grasps(INITIAL, 1) == [1]
    assert not graph.graph.has_edge(1, 2)
    assert all(0 not in node.feasible for node in graph.nodes.values())
    with pytest.raises(PlanningError, match="no feasible grasp in any placement of goal type 2"):
        graph.shortest_path(2)
