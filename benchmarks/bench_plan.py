"""Where the seconds of planning the demo T-nut's flip go, and the demo's total.

    .venv/bin/python benchmarks/bench_plan.py [--placements oracle|predicted]
        [--seeds 0,1] [--no-demo] [--demo-threads N]

For each seed: observes ``t_nut-test-0000`` (the part of ``stableplace demo`` and
benchmarks/bench_regrasp.py), gets its placement types (predicted types are timed apart,
as ``types s``) and plans its flip with :func:`stableplace.regrasp.task.run_regrasp`
(no trajectories, no execution). It prints the plan's split in wall seconds: grasp
candidates (:func:`~stableplace.grasping.candidates.sample_grasps`), the rest of the
planner's set-up (obstacle, stage 1–2 masks, supports), the type graph, the
manipulation graph (feasibility of the nodes' grasps: of it, IK and PyBullet's collision
checks, with their call counts) and the path search; ``plan s`` is all of them, ``cpu s``
the process's CPU seconds meanwhile (steadier than wall time on a busy machine). Then,
unless ``--no-demo``, the wall time of the whole command
``stableplace regrasp t_nut --goal flip --execute -o plan.json`` (observe, predict, plan,
execute) in a fresh process, and its CPU seconds (``--demo-threads``: its ``--threads``).
On a machine shared with other jobs the figures are upper bounds:
the load (``os.getloadavg``) is printed with them.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections import defaultdict

import numpy as np
import torch

import stableplace.regrasp.planner as planner_module
from stableplace.objects.catalog import make_part
from stableplace.observation import observe
from stableplace.regrasp.graph import ManipulationGraph
from stableplace.regrasp.planner import RegraspPlanner
from stableplace.regrasp.task import placement_types, run_regrasp
from stableplace.sim.robot import Scene


@contextlib.contextmanager
def timed(owners: dict[str, tuple[object, str]]):
    """Wall seconds and calls of each ``name: (owner, attribute)`` while inside: the
    attribute (a function of a class or module) is wrapped, then put back."""
    seconds: dict[str, float] = defaultdict(float)
    calls: dict[str, int] = defaultdict(int)
    # An attribute the code does not have is left out (the same script times older code).
    owners = {name: spec for name, spec in owners.items() if hasattr(*spec)}
    originals = {name: getattr(owner, attribute) for name, (owner, attribute) in
                 owners.items()}

    def wrap(name, function):
        def timed_call(*args, **kwargs):
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                seconds[name] += time.perf_counter() - start
                calls[name] += 1
        return timed_call
    for name, (owner, attribute) in owners.items():
        setattr(owner, attribute, wrap(name, originals[name]))
    try:
        yield seconds, calls
    finally:
        for name, (owner, attribute) in owners.items():
            setattr(owner, attribute, originals[name])


STAGES = {
    "grasps": (planner_module, "sample_grasps"),
    "set-up": (RegraspPlanner, "__init__"),
    "type graph": (RegraspPlanner, "type_graph"),
    "manipulation graph": (ManipulationGraph, "add"),
    "batch IK": (Scene, "solve_ik_batch"),
    "PyBullet IK": (Scene, "solve_ik"),
    "collision checks": (Scene, "collision"),
    "path": (ManipulationGraph, "shortest_path"),
    "plan": (RegraspPlanner, "plan"),
}


def plan_split(obj, seed: int, source: str) -> dict:
    """Seconds and calls of each of :data:`STAGES` for one seed's plan."""
    cloud, pose = observe(obj, seed=seed)
    start = time.perf_counter()
    types = placement_types(source, obj, cloud, pose, seed=seed)
    types_s = time.perf_counter() - start
    cpu = time.process_time()
    with timed(STAGES) as (seconds, calls):
        result = run_regrasp(obj, pose.to_local(cloud.points), types, pose, "flip",
                             np.random.default_rng(seed), trajectories=False)
    cpu = time.process_time() - cpu
    steps = len(result["plan"]["steps"]) if result.get("plan") else None
    return {"types": types_s, "seconds": dict(seconds), "calls": dict(calls), "cpu": cpu,
            "steps": steps, "reason": result.get("reason", ""),
            "candidates": result.get("grasp_candidates", 0)}


def demo_seconds(options: tuple[str, ...] = ()) -> tuple[float, float, str]:
    """Wall and CPU seconds (user + system, its threads included) of ``stableplace
    regrasp t_nut --goal flip --execute`` with ``options`` (its plan written to a
    temporary file) and its last output line."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "stableplace", "regrasp", "t_nut",
                               "--goal", "flip", "--execute", "-o",
                               os.path.join(folder, "plan.json"), *options],
                              capture_output=True, text=True)
        seconds = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    lines = (done.stdout + done.stderr).strip().splitlines()
    return seconds, cpu, (lines[-1] if lines else f"exit {done.returncode}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--placements", default="oracle", choices=("oracle", "predicted"))
    parser.add_argument("--seeds", default="0,1")
    parser.add_argument("--no-demo", action="store_true")
    parser.add_argument("--demo-threads", type=int, default=None,
                        help="the demo's --threads (default: the command's own)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    obj = make_part("t_nut", 0, "test")
    print(f"plan the flip of {obj.name}, {args.placements} placements; "
          f"load {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"{'seed':>4} {'types s':>8} {'grasps s':>9} {'set-up s':>9} {'type graph s':>13} "
          f"{'manip. s':>9} {'IK s (calls)':>16} {'collisions s (calls)':>21} "
          f"{'path s':>7} {'plan s':>7} {'cpu s':>6} {'cands':>6} steps")
    for seed in (int(s) for s in args.seeds.split(",")):
        split = plan_split(obj, seed, args.placements)
        s, n = split["seconds"], split["calls"]
        ik = s.get("batch IK", 0.0) + s.get("PyBullet IK", 0.0)
        ik_calls = f"{n.get('batch IK', 0)}+{n.get('PyBullet IK', 0)}"
        # Stage 1 is sample_grasps, inside the planner's set-up; the plan is both and
        # RegraspPlanner.plan.
        setup = s.get("set-up", 0.0) - s.get("grasps", 0.0)
        total = s.get("set-up", 0.0) + s.get("plan", 0.0)
        print(f"{seed:>4} {split['types']:8.2f} {s.get('grasps', 0.0):9.2f} {setup:9.2f} "
              f"{s.get('type graph', 0.0):13.2f} {s.get('manipulation graph', 0.0):9.2f} "
              f"{ik:7.2f} ({ik_calls:>7}) "
              f"{s.get('collision checks', 0.0):10.2f} ({n.get('collision checks', 0):>7}) "
              f"{s.get('path', 0.0):7.2f} {total:7.2f} {split['cpu']:6.2f} "
              f"{split['candidates']:>6} "
              f"{split['steps'] if split['steps'] is not None else split['reason']}")
    if not args.no_demo:
        options = () if args.demo_threads is None else ("--threads", str(args.demo_threads))
        seconds, cpu, last = demo_seconds(options)
        print(f"stableplace regrasp t_nut --goal flip --execute {' '.join(options)}: "
              f"{seconds:.1f} s wall, {cpu:.1f} s CPU (load {os.getloadavg()[0]:.2f}); "
              f"{last}")


if __name__ == "__main__":
    main()
