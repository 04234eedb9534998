"""Seconds per object of ``stableplace predict`` (1024 noises), by stage, bundled weights.

    .venv/bin/python benchmarks/bench_predict.py [--threads 0,1,2] [--repeats 3]
        [--object t_nut] [--max-orientations 64]

Observes one catalog part (test split) with the default cameras, then, for each thread
count of ``--threads`` (0: what ``predict`` takes by default, the cores free now,
:mod:`stableplace.threads`), runs the pipeline ``--repeats`` times after a warm-up and
prints the median wall time of each stage (generate, refine, hull, discriminate, types)
and in all, the process's CPU time, and the load average before the run. On a machine
shared with other jobs the wall time is the one to distrust; ``--max-orientations 256``
is what ``regrasp`` sends to R and D.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from dataclasses import replace

import torch

from stableplace.objects.catalog import make_part
from stableplace.observation import observe
from stableplace.predict import Pipeline, PredictConfig
from stableplace.threads import use_threads


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", default="0,1,2",
                        help="comma-separated thread counts (0: predict's default)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--object", default="t_nut")
    parser.add_argument("--noises", type=int, default=1024)
    parser.add_argument("--max-orientations", type=int, default=None)
    args = parser.parse_args()
    cloud, _ = observe(make_part(args.object, 0, "test"), seed=0)
    config = PredictConfig(noises=args.noises)
    if args.max_orientations is not None:
        config = replace(config, max_orientations=args.max_orientations)
    pipeline = Pipeline(config=config)
    for requested in (int(t) for t in args.threads.split(",")):
        load = os.getloadavg()[0]
        threads = use_threads(requested)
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
        label = f"--threads {requested}" + (f" ({threads})" if requested == 0 else "")
        print(f"predict {args.object}: {args.noises} noises -> {len(candidates) - from_hull} "
              f"orientations to R and D, {from_hull} hull proposals to D, "
              f"{len(prediction.placements)} kept in {len(prediction.types())} types "
              f"({label}, torch {torch.__version__}, median of {args.repeats}, "
              f"load {load:.1f} on {os.cpu_count()} cores)")
        for stage in runs[0]:
            print(f"  {stage:<13} {statistics.median(r[stage] for r in runs):7.3f} s")
        print(f"  {'total':<13} {statistics.median(walls):7.3f} s wall, "
              f"{statistics.median(cpus):.3f} s CPU")


if __name__ == "__main__":
    main()
