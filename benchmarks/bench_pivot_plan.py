"""Where the seconds of planning a pivot on the table go.

    .venv/bin/python benchmarks/bench_pivot_plan.py [--parts flanged_block_bearing:1,clamp:0]
        [--yaws 4]

For each test part (``category:index`` of the catalog's test split), observed once
(``observe(part, seed=0)``) with its true placement types, turned by each of ``--yaws``
yaws about its resting pose: the wall seconds of
:func:`stableplace.regrasp.pivot_plan.plan_with_pivot` into its flip goal, split into the
candidates' geometry (:func:`~stableplace.regrasp.pivot.candidate_pivots`), IK along
their arcs (:func:`~stableplace.regrasp.pivot_execute.joint_path`, with its call count),
the moves within the part's type
(:meth:`~stableplace.regrasp.planner.RegraspPlanner.moves_within_type`) and the
pick-and-place plans after a pivot (:meth:`~stableplace.regrasp.planner.RegraspPlanner.
plan`), and what it found: a pivot from where the part lies (``direct``), one after a
move (``moved``) or none. On a machine shared with other jobs the figures are upper
bounds: the load (``os.getloadavg``) is printed with them.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_plan import timed  # noqa: E402  (the benchmarks' one timing wrapper)

import stableplace.regrasp.pivot_plan as pivot_plan_module  # noqa: E402
from stableplace.geometry.rotations import gravity_direction, rotation_about_z  # noqa: E402
from stableplace.objects.catalog import make_part  # noqa: E402
from stableplace.observation import observe  # noqa: E402
from stableplace.regrasp.graph import PlanningError  # noqa: E402
from stableplace.regrasp.placements import flip_type, oracle_types  # noqa: E402
from stableplace.regrasp.planner import RegraspPlanner  # noqa: E402
from stableplace.regrasp.support import table_contact_points  # noqa: E402
from stableplace.threads import use_threads  # noqa: E402

STAGES = {
    "candidates": (pivot_plan_module, "candidate_pivots"),
    "arc IK": (pivot_plan_module, "joint_path"),
    "moves": (RegraspPlanner, "moves_within_type"),
    "follow-up plans": (RegraspPlanner, "plan"),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", default="flanged_block_bearing:1,clamp:0")
    parser.add_argument("--yaws", type=int, default=4)
    args = parser.parse_args()
    use_threads(1)
    print(f"load {os.getloadavg()[0]:.2f}")
    print("part | yaw ° | found | plan s | " + " | ".join(STAGES) + " | arc IK calls")
    for spec in args.parts.split(","):
        category, index = spec.split(":")
        part = make_part(category, int(index), "test")
        cloud, pose = observe(part, seed=0)
        points = pose.to_local(cloud.points)
        points = np.vstack([points, table_contact_points(points,
                                                         gravity_direction(pose.rotation))])
        types = oracle_types(part)
        planner = RegraspPlanner(points, types, np.random.default_rng(0))
        try:
            for yaw in np.linspace(-np.pi, np.pi, args.yaws, endpoint=False):
                turn = rotation_about_z(yaw)
                rotation, position = turn @ pose.rotation, turn @ pose.translation
                goal = flip_type(types, rotation).id
                start = time.perf_counter()
                with timed(STAGES) as (seconds, calls):
                    try:
                        found = pivot_plan_module.plan_with_pivot(
                            planner, rotation, position, goal, np.random.default_rng(1))
                        result = "moved" if found.before is not None else "direct"
                    except PlanningError:
                        result = "none"
                total = time.perf_counter() - start
                print(f"{part.name} | {np.rad2deg(yaw):.0f} | {result} | {total:.1f} | "
                      + " | ".join(f"{seconds[name]:.1f}" for name in STAGES)
                      + f" | {calls['arc IK']}", flush=True)
        finally:
            planner.close()


if __name__ == "__main__":
    main()
