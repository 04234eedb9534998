"""Pivots in regrasp planning: where no pick-and-place sequence reaches the goal type, a
pivot on the table (:mod:`stableplace.regrasp.pivot`) from the part's current pose, onto
the goal type or onto a placement from which pick-and-place reaches it.

Cost: a pivot counts as one step, like a pick-and-place; of the reachable pivots, one
that lands in the goal type is taken first (one step), else the first whose end pose the
planner links to the goal (1 + its steps; at most ``max_followups`` are tried, each a
full :meth:`~stableplace.regrasp.planner.RegraspPlanner.plan`, of pivots that leave the
start type). Where none from the part's pose does, the same from the placements of its
own type one pick-and-place away (other yaws and table positions:
:meth:`~stableplace.regrasp.planner.RegraspPlanner.moves_within_type`, at most
``max_moves`` of them): a pivot about an axis that points at the robot's base is out of
the wrist's reach, turned by a yaw it is not. Tip-overs
(:func:`~stableplace.regrasp.pivot.plan_tip`) are pivots here.

Frames: world = table (z up, z = 0); object poses object frame → world.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stableplace.regrasp.graph import PlanningError
from stableplace.regrasp.pivot import PivotConfig, PivotPlan, candidate_pivots
from stableplace.regrasp.pivot_execute import joint_path
from stableplace.regrasp.planner import Plan, RegraspPlanner


@dataclass
class PivotFirst:
    """A pivot, its joint path (the planning scene's IK along its TCP path), the
    pick-and-place plan from where it leaves the part (no steps when it lands in the goal
    type), and the move within the part's type that comes before it (None: the pivot
    starts where the part lies)."""

    pivot: PivotPlan
    joint_path: list
    then: Plan
    before: Plan | None = None
    #: the placement type the pivot leaves the part in
    end_type: int | None = None

    @property
    def steps(self) -> int:
        return len(self.before_steps) + 1 + len(self.then.steps)

    @property
    def before_steps(self) -> list:
        return [] if self.before is None else list(self.before.steps)

    def actions(self) -> list:
        """What to execute, in order: the steps before the pivot, the pivot, the steps
        after it."""
        return [*self.before_steps, self.pivot, *self.then.steps]

    def to_dict(self) -> dict:
        return {**self.pivot.to_dict(),
                "joint_path": np.round(np.array(self.joint_path), 6).tolist(),
                "end_type": self.end_type}


def plan_with_pivot(planner: RegraspPlanner, rotation: np.ndarray, position: np.ndarray,
                    goal_type: int, rng: np.random.Generator,
                    config: PivotConfig | None = None, max_followups: int = 4,
                    into_goal_only: bool = False, max_moves: int = 6) -> PivotFirst:
    """The cheapest pivot-first plan from the part at (``rotation``, ``position``) to
    ``goal_type``, from there or after a move within its type (see the module's
    docstring); raises :class:`PlanningError` when no pivot of the cloud is reachable or
    none leads to the goal (with ``into_goal_only``: none lands in the goal type
    itself), from there and from each move tried."""
    try:
        return _pivot_from(planner, rotation, position, goal_type, rng, config,
                           max_followups, into_goal_only)
    except PlanningError as error:
        here = error
    if max_moves <= 0:
        raise here
    moves = planner.moves_within_type(rotation, position)
    for move in moves[:max_moves]:
        place = move.steps[0].place
        try:
            found = _pivot_from(planner, place.rotation, place.position, goal_type, rng,
                                config, max_followups, into_goal_only)
        except PlanningError:
            continue
        found.before = move
        return found
    tried = min(len(moves), max_moves)
    raise PlanningError(f"{here}; nor from {tried} placement{'s' if tried != 1 else ''} of "
                        "its type one pick-and-place away")


def _pivot_from(planner: RegraspPlanner, rotation: np.ndarray, position: np.ndarray,
                goal_type: int, rng: np.random.Generator, config: PivotConfig | None,
                max_followups: int, into_goal_only: bool) -> PivotFirst:
    """:func:`plan_with_pivot` from the part's pose itself."""
    rotation, position = np.asarray(rotation, float), np.asarray(position, float)
    candidates = candidate_pivots(planner.points, planner.com, rotation, float(position[2]),
                                  xy=position[:2], config=config)
    reachable = []
    for pivot in candidates:
        path = joint_path(planner.scene, pivot, rng)
        if path is not None:
            reachable.append((pivot, path))
    if not candidates:
        raise PlanningError("no pivot: none of the cloud's passes the checks of the hand "
                            "model, the table and the grip-force window")
    if not reachable:
        raise PlanningError(f"no pivot: {len(candidates)} candidate pivots of the cloud, "
                            "none within the arm's reach along its arc")
    for pivot, path in reachable:
        if planner.in_type(pivot.end_pose[:3, :3], goal_type):
            done = Plan(goal_type, [], {"possible": False, "reason": "a pivot"},
                        [goal_type])
            return PivotFirst(pivot, path, done, end_type=goal_type)
    if into_goal_only:
        raise PlanningError(f"no pivot into goal type {goal_type}: {len(reachable)} "
                            "reachable pivots, none into it")
    # A pivot that leaves the part in the type it starts in (a roll by a few degrees
    # onto a noisy face of the cloud) changes nothing the planner has not tried.
    start_type, _ = planner.type_of(rotation)
    # The rest onto the surest placements first (the planner's placement quality: score
    # times support width): a 10 mm T-nut tipped onto a leaning rest had no grasp that
    # held it there, on its flange it has.
    onward = []
    for pivot, path in reachable:
        end_type, _ = planner.type_of(pivot.end_pose[:3, :3])
        if not planner.in_type(pivot.end_pose[:3, :3], start_type):
            onward.append((-planner.quality.get(end_type, 0.0), len(onward), pivot, path))
    onward = [(pivot, path) for *_, pivot, path in sorted(onward, key=lambda o: o[:2])]
    last = None
    for pivot, path in onward[:max_followups]:
        end = pivot.end_pose
        try:
            then = planner.plan(end[:3, :3], end[:3, 3], goal_type)
        except PlanningError as error:
            last = error
            continue
        return PivotFirst(pivot, path, then, end_type=planner.type_of(end[:3, :3])[0])
    raise PlanningError(f"no pivot leads to goal type {goal_type}: {len(reachable)} "
                        f"reachable pivots, none into it, none to a placement linked to it"
                        + (f" ({last})" if last else ""))
