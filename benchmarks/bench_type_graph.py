"""How many flips the hand could do at all: type-graph reachability on the true types.

    .venv/bin/python benchmarks/bench_type_graph.py [--per-category 2] [--no-table-contact]

For each unseen test part (``per_category`` of every test category, as in
``evaluate-regrasp``): the first observation of the experiment's first draw, the grasp
candidates on its cloud, and the true placement types (``--placements oracle``). For every
type taken as the start, is its flip goal (the farthest type) linked in the planner's type
graph, i.e. by a chain of types whose consecutive members share a grasp that passes the
yaw-free checks (approach steep enough, hand model above the table)? No IK: an upper bound
of what the planner can do, and a cheap measure of changes to the grasps or the hand model.
Prints one line per part and the count of reachable flips.
"""

from __future__ import annotations

import argparse
import time

import networkx as nx
import numpy as np
import torch

from stableplace.geometry.rotations import gravity_direction
from stableplace.objects.catalog import catalog_entries
from stableplace.regrasp.experiment import draw_task, experiment_objects
from stableplace.regrasp.placements import flip_type, oracle_types
from stableplace.regrasp.planner import INIT_GROUP, RegraspPlanner
from stableplace.regrasp.support import table_contact_points


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-category", type=int, default=2)
    parser.add_argument("--no-table-contact", action="store_true",
                        help="do not complete the cloud with the face it rests on")
    args = parser.parse_args()
    torch.set_num_threads(1)
    names = ",".join(f"{c}:{s}" for c, _, s in catalog_entries("test", args.per_category))
    reachable = total = 0
    for obj in experiment_objects(names):
        rng = np.random.default_rng(0)
        _, points, pose = draw_task(obj, rng, 0.05, observe_seed=1)
        rotation = pose.rotation
        if not args.no_table_contact:
            points = np.vstack([points, table_contact_points(points,
                                                             gravity_direction(rotation))])
        types = oracle_types(obj)
        start = time.perf_counter()
        planner = RegraspPlanner(points, types, rng,
                                 extra_downs=gravity_direction(rotation)[None])
        try:
            graph = planner.type_graph(np.zeros(len(planner.grasps), dtype=bool))
            graph.remove_node(INIT_GROUP)
            flips = []
            for start_type in types:
                goal = flip_type(types, start_type.rotation).id
                if goal != start_type.id:
                    linked = nx.has_path(graph, start_type.id, goal)
                    flips.append(f"{start_type.id}->{goal}:{'yes' if linked else 'no'}")
                    reachable += linked
                    total += 1
        finally:
            planner.close()
        print(f"{obj.name:32s} {len(planner.grasps):6d} grasps "
              f"{time.perf_counter() - start:5.1f} s  {' '.join(flips)}", flush=True)
    print(f"reachable flips: {reachable} of {total}")


if __name__ == "__main__":
    main()
