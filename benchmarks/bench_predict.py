"""Seconds per object of ``stableplace predict`` (1024 noises), by stage, bundled weights.

    .venv/bin/python benchmarks/bench_predict.py [--threads 2] [--repeats 3] [--object t_nut]

Observes one catalog part (test split) with the default cameras, then runs the pipeline
``--repeats`` times after a warm-up and prints the median wall time of each stage
(generate, prune, refine, discriminate, types) and in all, plus how many of the 1024
orientations reached R and D. The CPU time is the process's; on a machine shared with
other jobs the wall time is the one to distrust.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from stableplace.objects.catalog import make_part
from stableplace.observation import observe
from stableplace.predict import Pipeline, PredictConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--object", default="t_nut")
    parser.add_argument("--noises", type=int, default=1024)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cloud, _ = observe(make_part(args.object, 0, "test"), seed=0)
    pipeline = Pipeline(config=PredictConfig(noises=args.noises))
    pipeline.predict(cloud)                      # warm-up
    runs, walls, cpus = [], [], []
    for _ in range(args.repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        prediction = pipeline.predict(cloud)
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
        runs.append(prediction.timings)
    candidates = prediction.placements + prediction.rejected
    from_hull = sum(p.origin == "hull" for p in candidates)
    print(f"predict {args.object}: {args.noises} noises -> {len(candidates) - from_hull} "
          f"orientations to R and D, {from_hull} hull proposals to D,"
          f" {len(prediction.placements)} kept in {len(prediction.types())} types "
          f"({args.threads} threads, median of {args.repeats})")
    for stage in runs[0]:
        print(f"  {stage:<13} {statistics.median(r[stage] for r in runs):7.3f} s")
    print(f"  {'total':<13} {statistics.median(walls):7.3f} s wall, "
          f"{statistics.median(cpus):.3f} s CPU")


if __name__ == "__main__":
    main()
