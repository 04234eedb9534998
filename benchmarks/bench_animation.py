"""What the report's animation of an executed flip costs: recording, frames, seconds, bytes.

    .venv/bin/python benchmarks/bench_animation.py [--seed 0] [--max-frames 60]
        [--unrecorded]

Executes the oracle flip of ``t_nut-test-0000`` (observed with ``--seed``) with an
:class:`~stableplace.regrasp.recording.ExecutionRecorder`, then times
:func:`~stableplace.regrasp.animation.write_animation` (wall and CPU seconds) and prints the
recorded states, the frames drawn and the GIF's size. ``--unrecorded`` executes the same
plan once more without the recorder and prints whether the final pose is the same to the
last digit (it must be: the recorder only reads states) and both execution times. On a
machine shared with other jobs the wall times are upper bounds; CPU seconds say more.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from stableplace.objects.catalog import make_part
from stableplace.observation import observe
from stableplace.regrasp.animation import write_animation
from stableplace.regrasp.recording import ExecutionRecorder
from stableplace.regrasp.task import placement_types, run_regrasp


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-frames", type=int, default=60)
    parser.add_argument("--unrecorded", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)
    obj = make_part("t_nut", 0, "test")
    cloud, pose = observe(obj, seed=args.seed)
    types = placement_types("oracle", obj, cloud, pose, seed=args.seed)

    def execute(recorder):
        result = run_regrasp(obj, pose.to_local(cloud.points), types, pose, "flip",
                             np.random.default_rng(args.seed), execute=True,
                             recorder=recorder)
        return result, result["timings"].get("execute", 0.0)

    recorder = ExecutionRecorder()
    result, seconds = execute(recorder)
    states = recorder.states
    print(f"{obj.name}: {result.get('steps', 0)} steps executed, success "
          f"{result.get('success')}; execution {seconds:.1f} s with the recorder")
    print(f"recorded {len(states)} states over {states[-1].time:.1f} s of simulated time "
          f"(one every {recorder.interval:g} s)")
    with tempfile.TemporaryDirectory() as work:
        wall, cpu = time.perf_counter(), time.process_time()
        animation = write_animation(obj, states, Path(work) / "flip.gif",
                                    base=None, max_frames=args.max_frames)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        size = animation.path.stat().st_size
    print(f"animation: {animation.frames} frames, {wall:.2f} s wall, {cpu:.2f} s CPU "
          f"({1000 * cpu / animation.frames:.0f} ms a frame), {size / 1e3:.0f} kB, "
          f"played {animation.speedup:g}× faster than simulated")
    if args.unrecorded:
        plain, plain_seconds = execute(None)
        same = plain["final"] == result["final"] and plain["executed"] == result["executed"]
        print(f"without the recorder: execution {plain_seconds:.1f} s; the same final pose "
              f"and step outcomes: {same}")


if __name__ == "__main__":
    main()
