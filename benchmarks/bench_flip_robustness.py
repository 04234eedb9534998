"""How often the demo T-nut flips from random initial placements, executed closed loop.

    .venv/bin/python benchmarks/bench_flip_robustness.py [--seeds 0-19]
        [--placements predicted|oracle] [--threads 1] [--noises 1024]

For each seed: ``t_nut-test-0000`` (what ``stableplace demo`` flips) is dropped and
observed with ``observe(obj, seed=seed)`` (the seed picks the drop, the cameras and the
planner's random draws, as in benchmarks/bench_regrasp.py), its placement types come from
the pipeline (or the mesh: ``oracle``), and :func:`stableplace.regrasp.task.run_regrasp`
plans and executes the flip in PyBullet. Prints each seed's outcome (planned and executed
steps, knocks before a grasp, placements that tipped over, the failure's reason) and the
count of flips. Every seed is a task, whether one pick-and-place would do or not. Wall
seconds on a machine shared with other jobs are upper bounds.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from stableplace.objects.catalog import make_part
from stableplace.observation import observe
from stableplace.regrasp.task import placement_types, run_regrasp


def parse_seeds(text: str) -> list[int]:
    """``"0-19"`` or ``"0,3,5"`` (or a mix, ``"0-3,7"``) → the seeds."""
    seeds: list[int] = []
    for part in text.split(","):
        low, _, high = part.partition("-")
        seeds += list(range(int(low), int(high) + 1)) if high else [int(low)]
    return seeds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--placements", default="predicted", choices=("predicted", "oracle"))
    parser.add_argument("--seeds", default="0-19")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--noises", type=int, default=1024)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    obj = make_part("t_nut", 0, "test")
    seeds = parse_seeds(args.seeds)
    print(f"flip {obj.name} from {len(seeds)} initial placements, {args.placements} "
          f"placements, {args.threads} thread(s)")
    print(f"{'seed':>4} {'start':>5} {'goal':>4} {'one step':>8} {'planned':>7} "
          f"{'executed':>8} {'knocked':>7} {'tipped':>6} {'wall s':>7}  outcome")
    flips = 0
    for seed in seeds:
        start = time.perf_counter()
        cloud, pose = observe(obj, seed=seed)
        types = placement_types(args.placements, obj, cloud, pose, noises=args.noises,
                                seed=seed)
        result = run_regrasp(obj, pose.to_local(cloud.points), types, pose, "flip",
                             np.random.default_rng(seed), execute=True, trajectories=False)
        flips += bool(result.get("success"))
        planned = len(result["plan"]["steps"]) if result.get("plan") else 0
        one_step = (result.get("one_step") or {}).get("possible")
        outcome = "flipped" if result.get("success") else f"failed: {result['reason']}"
        start_type = (result.get("initial") or {}).get("type")
        print(f"{seed:>4} {str(start_type):>5} {result['goal_type']:>4} "
              f"{'-' if one_step is None else 'yes' if one_step else 'no':>8} {planned:>7} "
              f"{result.get('steps', 0):>8} {result.get('knocked', 0):>7} "
              f"{result.get('tipped_placements', 0):>6} {time.perf_counter() - start:7.1f}  "
              f"{outcome}", flush=True)
    print(f"flipped {flips} of {len(seeds)}")


if __name__ == "__main__":
    main()
