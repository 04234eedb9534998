"""Accuracy and speed of depth-frame fusion on simulated frames of catalog parts.

    .venv/bin/python benchmarks/bench_fusion.py [--parts t_nut,key,clamp] [--seeds 2]

For each part and seed, ``observe_frames`` writes the six default frames of the whole scene
(16-bit PNG, 0.1 mm units), without and with the depth-noise model; they are fused with the
defaults and, for comparison, without the depth smoothing (plain voxel averaging). Errors are
distances to the true scene surface (the part's mesh or the table plane, whichever is
nearer) of the points within 5 cm of the part; "object" counts the points nearer the mesh.
A single frame is each raw frame's back-projection, averaged over the frames. Outliers: the
share of points farther than 2 mm from the surface.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from stableplace.objects.spec import resolve_object
from stableplace.observation import observe_frames
from stableplace.perception import fusion
from stableplace.perception.frames import read_frames


def errors(points: np.ndarray, obj, pose) -> tuple[np.ndarray, np.ndarray]:
    """Scene and object distances (m) of the points near the part (table frame = world)."""
    centre = pose.apply(obj.com)
    near = np.linalg.norm(points[:, :2] - centre[:2], axis=1) < 0.05
    to_mesh = np.abs(trimesh.proximity.signed_distance(obj.mesh, pose.to_local(points[near])))
    to_table = np.abs(points[near, 2])
    scene = np.minimum(to_mesh, to_table)
    return scene, scene[to_mesh < to_table]


def summary(distances: np.ndarray) -> list[float]:
    return [1e3 * np.median(distances), 1e3 * np.percentile(distances, 95),
            100 * np.mean(distances > 2e-3)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", default="t_nut,key,clamp")
    parser.add_argument("--seeds", type=int, default=2)
    args = parser.parse_args()
    rows: dict[tuple[bool, str], list[list[float]]] = {}
    seconds = []
    with tempfile.TemporaryDirectory() as scratch:
        for name in args.parts.split(","):
            obj = resolve_object(f"{name}:0")
            for seed in range(args.seeds):
                for noise in (False, True):
                    folder = Path(scratch) / f"{name}_{seed}_{noise}"
                    _, pose = observe_frames(obj, folder, noise=noise, seed=seed)
                    frames = read_frames(folder)
                    start = time.perf_counter()
                    fused = fusion.fuse(frames)
                    seconds.append(time.perf_counter() - start)
                    radius = fusion.SMOOTH_RADIUS
                    fusion.SMOOTH_RADIUS = 0
                    plain = fusion.fuse(frames)
                    fusion.SMOOTH_RADIUS = radius
                    single = [errors(f.world_points(), obj, pose) for f in frames]
                    for method, (scene, on_object) in (
                            ("fused", errors(fused.points, obj, pose)),
                            ("voxel averaging only", errors(plain.points, obj, pose))):
                        rows.setdefault((noise, method), []).append(
                            summary(scene) + summary(on_object))
                    rows.setdefault((noise, "single frame"), []).append(np.mean(
                        [summary(s) + summary(o) for s, o in single], axis=0).tolist())
    print("| noise | cloud | scene median / p95 (mm) | scene > 2 mm | object median / p95 "
          "(mm) | object > 2 mm |")
    print("| --- | --- | --- | --- | --- | --- |")
    for (noise, method), values in rows.items():
        m = np.mean(values, axis=0)
        print(f"| {'on' if noise else 'off'} | {method} | {m[0]:.3f} / {m[1]:.3f} | "
              f"{m[2]:.2f} % | {m[3]:.3f} / {m[4]:.3f} | {m[5]:.2f} % |")
    print(f"fusion of 6 frames of 640 × 480: {np.median(seconds):.2f} s median "
          f"({min(seconds):.2f}–{max(seconds):.2f} s)")


if __name__ == "__main__":
    main()
