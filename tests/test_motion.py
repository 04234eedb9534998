"""RRT-Connect and shortcutting: paths whose every segment the check accepted."""

import numpy as np
import pytest

from stableplace.regrasp.trajectory import TRANSIT_STEP, transit_waypoints
from stableplace.regrasp.motion import rrt_connect, shortcut
from stableplace.sim.robot import HOME, Scene


def wall_with_a_gap(a, b) -> bool:
    """A point in the unit square crossing x = 0.5 only through the gap 0.8 < y < 0.9,
    checked every 1 mm along the segment."""
    count = int(np.ceil(np.max(np.abs(b - a)) / 0.001)) + 1
    for alpha in np.linspace(0.0, 1.0, count):
        x, y = a + alpha * (b - a)
        if not (0.0 <= x <= 1.0 and 0.0 <= y <= 1.0):
            return False
        if abs(x - 0.5) < 0.02 and not 0.8 < y < 0.9:
            return False
    return True


def square(rng):
    return rng.uniform(0.0, 1.0, 2)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rrt_connect_finds_the_gap_and_every_segment_is_clear(seed):
    start, goal = np.array([0.1, 0.1]), np.array([0.9, 0.1])
    assert not wall_with_a_gap(start, goal)
    rng = np.random.default_rng(seed)
    path = rrt_connect(start, goal, wall_with_a_gap, square, rng, step=0.1, max_samples=2000)
    assert path is not None
    assert np.array_equal(path[0], start) and np.array_equal(path[-1], goal)
    assert all(wall_with_a_gap(a, b) for a, b in zip(path, path[1:]))
    assert max(y for _, y in path) > 0.8          # it went through the gap
    short = shortcut(path, wall_with_a_gap, rng)
    assert np.array_equal(short[0], start) and np.array_equal(short[-1], goal)
    assert all(wall_with_a_gap(a, b) for a, b in zip(short, short[1:]))
    length = lambda p: sum(np.linalg.norm(b - a) for a, b in zip(p, p[1:]))  # noqa: E731
    assert length(short) <= length(path) + 1e-12


def test_rrt_connect_gives_up_where_there_is_no_way():
    closed = lambda a, b: wall_with_a_gap(a, b) and max(a[0], b[0]) < 0.48  # noqa: E731
    assert rrt_connect(np.array([0.1, 0.1]), np.array([0.9, 0.1]), closed, square,
                       np.random.default_rng(0), step=0.1, max_samples=200) is None


def test_a_transit_blocked_on_every_fixed_detour_is_found_around_the_obstacle():
    """A wall stands between two hand poses in front of the robot, through HOME's hand:
    the straight way and every way through HOME are blocked; the random search finds a way
    round it, every segment clear of the wall by the transit's own check."""
    with Scene() as planning:
        rng = np.random.default_rng(0)
        down = np.diag([1.0, -1.0, -1.0])
        q_a = planning.solve_ik(down, np.array([0.0, -0.25, 0.12]), rng)
        q_b = planning.solve_ik(down, np.array([0.0, 0.25, 0.12]), rng)
        assert q_a is not None and q_b is not None
        planning.set_obstacle(np.array([[x, y, z] for x in (-0.25, 0.15)
                                        for y in (-0.02, 0.02) for z in (0.0, 0.5)]))
        planning.set_obstacle_pose(np.eye(3), np.zeros(3))
        bodies = (planning.obstacle,)
        planning.set_arm(HOME)
        assert planning.collision(bodies) is not None
        assert transit_waypoints(planning, q_a, q_b, bodies) is None
        way = transit_waypoints(planning, q_a, q_b, bodies, rng=np.random.default_rng(0))
        assert way is not None and np.allclose(way[-1], q_b)
        for a, b in zip([q_a, *way], way):
            assert planning.path_collision(a, b, bodies, step=TRANSIT_STEP) is None
