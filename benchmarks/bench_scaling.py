"""Dataset-build throughput (objects per second) against workers, process pool and Ray,
and what it implies for a 50,000-object mesh collection.

    .venv/bin/python benchmarks/bench_scaling.py [--objects 6] [--drops 1000] [--workers 1 2]

Each configuration builds the same catalog objects from scratch into a temporary folder
with the dataset's default recipe (1000 drops, 200 touching placements, 4 observations),
so the figure is the real per-object cost. Ray's figure includes starting a local
instance (a few seconds), which a long job on a running cluster does not pay.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from stableplace.dataset.build import Recipe, build_dataset, catalog_specs
from stableplace.parallel import Executor

COLLECTION = 50_000


def measure(specs, recipe: Recipe, executor: Executor) -> float:
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        build_dataset(Path(folder), specs, recipe, executor, show_progress=False)
        return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=6)
    parser.add_argument("--drops", type=int, default=1000)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--executors", nargs="+", default=["process", "ray"])
    args = parser.parse_args()
    specs = catalog_specs("test", 1, None)[:args.objects]
    recipe = Recipe(drops=args.drops)
    print(f"{len(specs)} catalog objects ({', '.join(s.category for s in specs)}), "
          f"{recipe.drops} drops, {recipe.placements} placements, "
          f"{recipe.observations} observations each")
    print("| executor | workers | objects/s | s per object per worker |")
    print("| --- | --- | --- | --- |")
    best = None
    for kind in args.executors:
        for workers in args.workers:
            seconds = measure(specs, recipe, Executor(kind, workers))
            rate = len(specs) / seconds
            per_worker = seconds * workers / len(specs)
            print(f"| {kind} | {workers} | {rate:.3f} | {per_worker:.1f} |", flush=True)
            if kind == "process" and (best is None or workers > best[0]):
                best = (workers, per_worker)
    if best:
        workers, per_worker = best
        print(f"\nProjection for {COLLECTION:,} objects at {per_worker:.1f} s per object "
              f"per worker (the process pool with {workers} workers; linear scaling):")
        print(f"{COLLECTION * per_worker / 3600:,.0f} CPU hours; on this 2-core machine "
              f"{COLLECTION * per_worker / 2 / 86400:,.1f} days; on 64 CPUs "
              f"{COLLECTION * per_worker / 64 / 3600:,.1f} h; on 512 CPUs "
              f"{COLLECTION * per_worker / 512 / 3600:,.1f} h")


if __name__ == "__main__":
    main()
