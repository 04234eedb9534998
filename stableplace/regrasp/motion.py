"""Collision-free joint-space paths for when the fixed detours of a transit are blocked.

:func:`stableplace.regrasp.trajectory.transit_waypoints` tries a straight segment and a few
ways up and over through HOME; all of them can be blocked (a tall part beside the arm's
base, the hand low beside it after a place). Then :func:`rrt_connect` searches the
joint space (RRT-Connect, Kuffner and LaValle, ICRA 2000: two trees, one grown from
each end, each extension followed by a greedy connection of the other tree to it), and
:func:`shortcut` drops the detours a random search leaves. Both only ever join two
configurations by a segment that ``segment_clear`` accepted, so the path is as
collision-free as that check.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

SegmentCheck = Callable[[np.ndarray, np.ndarray], bool]


def _steer(q_from: np.ndarray, q_to: np.ndarray, step: float) -> np.ndarray:
    """``q_to``, or the point ``step`` radians (largest joint motion) towards it."""
    delta = q_to - q_from
    largest = float(np.max(np.abs(delta)))
    return q_to.copy() if largest <= step else q_from + delta * (step / largest)


class _Tree:
    def __init__(self, root: np.ndarray):
        self.nodes = [np.asarray(root, float)]
        self.parents = [-1]

    def nearest(self, q: np.ndarray) -> int:
        return int(np.argmin(np.max(np.abs(np.array(self.nodes) - q), axis=1)))

    def add(self, q: np.ndarray, parent: int) -> int:
        self.nodes.append(q)
        self.parents.append(parent)
        return len(self.nodes) - 1

    def branch(self, index: int) -> list[np.ndarray]:
        """Configurations from the root to ``index``."""
        out = []
        while index >= 0:
            out.append(self.nodes[index])
            index = self.parents[index]
        return out[::-1]


def rrt_connect(q_from, q_to, segment_clear: SegmentCheck,
                sample: Callable[[np.random.Generator], np.ndarray],
                rng: np.random.Generator, step: float = 0.3,
                max_samples: int = 300) -> list[np.ndarray] | None:
    """A path from ``q_from`` to ``q_to`` (both included) whose consecutive configurations
    ``segment_clear`` accepts, or None after ``max_samples`` random configurations
    (``sample``). ``step``: radians of the largest joint motion per extension."""
    q_from, q_to = np.asarray(q_from, float), np.asarray(q_to, float)
    if segment_clear(q_from, q_to):
        return [q_from, q_to]
    start, goal = _Tree(q_from), _Tree(q_to)
    trees = [start, goal]
    for _ in range(max_samples):
        grow, other = trees
        target = np.asarray(sample(rng), float)
        near = grow.nearest(target)
        q_new = _steer(grow.nodes[near], target, step)
        if not segment_clear(grow.nodes[near], q_new):
            trees.reverse()
            continue
        added = grow.add(q_new, near)
        # Connect: the other tree walks straight towards the new node while it can.
        index = other.nearest(q_new)
        while True:
            q_next = _steer(other.nodes[index], q_new, step)
            if not segment_clear(other.nodes[index], q_next):
                break
            index = other.add(q_next, index)
            if np.array_equal(q_next, q_new):       # the trees meet at q_new
                from_start, from_goal = (added, index) if grow is start else (index, added)
                return start.branch(from_start) + goal.branch(from_goal)[::-1][1:]
        trees.reverse()
    return None


def shortcut(path: list[np.ndarray], segment_clear: SegmentCheck,
             rng: np.random.Generator, tries: int = 40) -> list[np.ndarray]:
    """The path with stretches between two random configurations replaced by the
    straight segment between them, where ``segment_clear`` accepts it."""
    path = list(path)
    for _ in range(tries):
        if len(path) <= 2:
            break
        i, j = sorted(rng.choice(len(path), 2, replace=False))
        if j - i > 1 and segment_clear(path[i], path[j]):
            path = path[:i + 1] + path[j:]
    return path
