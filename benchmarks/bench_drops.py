"""Drops per second for a catalog part on one core (the figure quoted in the README).

    .venv/bin/python benchmarks/bench_drops.py [--category t_nut] [--drops 200]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from stableplace.objects.catalog import make_part
from stableplace.sim.drops import drop_object


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--category", default="t_nut")
    parser.add_argument("--split", default="test")
    parser.add_argument("--drops", type=int, default=200)
    args = parser.parse_args()
    part = make_part(args.category, 0, args.split)
    start = time.perf_counter()
    records = drop_object(part, args.drops, np.random.default_rng(0))
    seconds = time.perf_counter() - start
    simulated = float(records.sim_time.sum())
    print(f"{part.name}: {args.drops / seconds:.1f} drops/s on one core "
          f"({1000 * seconds / args.drops:.1f} ms per drop, {simulated / args.drops:.2f} s "
          f"simulated per drop, {simulated / seconds:.0f}x real time, "
          f"{100 * records.settled.mean():.1f} % settled)")


if __name__ == "__main__":
    main()
