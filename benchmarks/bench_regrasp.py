"""Seconds to plan and to execute a regrasp (flip) of the T-nut with the Panda.

    .venv/bin/python benchmarks/bench_regrasp.py [--placements oracle|predicted]
        [--seeds 0,1] [--threads 1] [--noises 1024]

For each seed: observes ``t_nut-test-0000`` (the seed picks the observation and the
planner's random draws), gets its placement types (the oracle's from the mesh, or the
pipeline's), then times the stages of :func:`stableplace.regrasp.task.run_regrasp`: grasp
candidates, planning and the simulated execution (wall seconds), and prints the steps and
the outcome. Prediction is timed apart (benchmarks/bench_predict.py has its stages). On a
machine shared with other jobs the wall times are upper bounds.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from stableplace.objects.catalog import make_part
from stableplace.observation import observe
from stableplace.regrasp.task import placement_types, run_regrasp


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--placements", default="oracle", choices=("oracle", "predicted"))
    parser.add_argument("--seeds", default="0,1")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--noises", type=int, default=1024)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    obj = make_part("t_nut", 0, "test")
    print(f"regrasp {obj.name} (flip), {args.placements} placements, {args.threads} thread(s)")
    print(f"{'seed':>4} {'types s':>8} {'grasps s':>9} {'plan s':>7} {'execute s':>10} "
          f"{'planned':>8} {'executed':>9}  outcome")
    for seed in (int(s) for s in args.seeds.split(",")):
        cloud, pose = observe(obj, seed=seed)
        points = pose.to_local(cloud.points)
        start = time.perf_counter()
        types = placement_types(args.placements, obj, cloud, pose, noises=args.noises,
                                seed=seed)
        types_s = time.perf_counter() - start
        result = run_regrasp(obj, points, types, pose, "flip",
                             np.random.default_rng(seed), execute=True)
        t = result["timings"]
        planned = len(result["plan"]["steps"]) if result.get("plan") else 0
        outcome = "success" if result.get("success") else f"failed: {result['reason']}"
        print(f"{seed:>4} {types_s:8.2f} {t['grasps']:9.2f} {t['plan']:7.2f} "
              f"{t.get('execute', 0.0):10.2f} {planned:>8} {result.get('steps', 0):>9}  "
              f"{outcome}")


if __name__ == "__main__":
    main()
