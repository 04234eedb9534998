"""The real-robot path on unseen parts: camera frames of a scene → fuse → segment → predict.

    .venv/bin/python benchmarks/bench_camera_path.py [--parts t_nut,key,...] [--seed 0]
        [--voxel-size 0.001]

For each part (default: part 0 of every test category), the simulator writes the six
default camera frames, with the depth-noise model, of the part beside a cylindrical pin on
a table 0.75 m high in a world turned about z and tilted (a random table pose per part);
they are fused, segmented and predicted on (``stableplace.predict(..., segment=True)``,
``near`` the part's centre of mass).
The same part in the same pose is observed cleanly (``stableplace.observe``, no noise, the
table's pixels removed by the renderer) and predicted on as well. Printed per part: the
placement types of each (matched when their gravity directions in the part's frame lie
within 10°, both ways), the share of kept placements that hold in simulation (10° / 2 cm)
and the seconds of each stage.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

import stableplace
from stableplace.geometry.pose import Pose
from stableplace.objects.catalog import categories
from stableplace.objects.spec import resolve_object
from stableplace.observation import observe_frames, pose_from_xyz_rpy
from stableplace.sim.stability import check_placements

MATCH_DEG = 10.0


def type_downs(types: list[dict], object_from_frame: np.ndarray) -> list[np.ndarray]:
    return [np.array(t["downs"]) @ object_from_frame.T for t in types]


def matched(ours: list[np.ndarray], theirs: list[np.ndarray]) -> int:
    """How many of ``ours`` have a direction within MATCH_DEG of one of ``theirs``."""
    limit = np.cos(np.deg2rad(MATCH_DEG))
    return sum(any((a @ b.T).max() >= limit for b in theirs) for a in ours)


def run_part(spec: str, rng: np.random.Generator, seed: int, voxel_size: float) -> dict:
    part = resolve_object(spec)
    table_pose = pose_from_xyz_rpy([*rng.uniform(-0.3, 0.3, 2), 0.75,
                                    *rng.uniform(-5, 5, 2), rng.uniform(-180, 180)])
    times = {}
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        _, pose_world = observe_frames(part, Path(folder), noise=True, seed=seed,
                                       beside="cylindrical_pin", table_pose=table_pose)
        times["frames"] = time.perf_counter() - start
        start = time.perf_counter()
        scene = stableplace.fuse(Path(folder), voxel_size=voxel_size)
        times["fuse"] = time.perf_counter() - start
    start = time.perf_counter()
    # Near the part's centre of mass: a lab points at the part it means (here the part can
    # be as large as the pin beside it, and the largest cluster is then ambiguous).
    result = stableplace.predict(scene, segment=True, near=pose_world.apply(part.com))
    times["segment+predict"] = time.perf_counter() - start
    clean_cloud, pose_clean = stableplace.observe(part, seed=seed)
    clean = stableplace.predict(clean_cloud)
    scene_downs = type_downs(result.types, pose_world.rotation.T)
    clean_downs = type_downs(clean.types, pose_clean.rotation.T)
    placed = [Pose.from_matrix(p.object_in_table) @ pose_world for p in result.placements]
    stable = [r.stable for r in check_placements(part, placed)]
    clean_stable = [r.stable for r in check_placements(
        part, [p.object_pose(pose_clean) for p in clean.prediction.placements])]
    return {"part": part.name, "scene_types": len(scene_downs),
            "clean_types": len(clean_downs),
            "scene_in_clean": matched(scene_downs, clean_downs),
            "clean_in_scene": matched(clean_downs, scene_downs),
            "stable": float(np.mean(stable)) if stable else float("nan"),
            "clean_stable": float(np.mean(clean_stable)) if clean_stable else float("nan"),
            "points": len(result.object_points), "times": times}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", default=None,
                        help="comma list of parts (default: part 0 of each test category)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--voxel-size", type=float, default=1e-3, help="fusion's voxel (m)")
    args = parser.parse_args()
    parts = args.parts.split(",") if args.parts else [
        f"{category.name}:0" for category in categories("test")]
    rng = np.random.default_rng(args.seed)
    print(f"{'part':<32} {'types scene/clean':>17} {'matched':>8} {'stable scene/clean':>19}"
          f" {'points':>6}  seconds (frames, fuse, segment+predict)")
    rows = []
    for spec in parts:
        row = run_part(spec, rng, args.seed, args.voxel_size)
        rows.append(row)
        t = row["times"]
        print(f"{row['part']:<32} {row['scene_types']:>8}/{row['clean_types']:<8} "
              f"{row['scene_in_clean']:>3}/{row['clean_in_scene']:<4} "
              f"{row['stable']:>9.2f}/{row['clean_stable']:<9.2f} {row['points']:>6}  "
              f"{t['frames']:.1f}, {t['fuse']:.1f}, {t['segment+predict']:.1f}", flush=True)
    same = sum(r["scene_in_clean"] == r["scene_types"] and r["clean_in_scene"] == r["clean_types"]
               for r in rows)
    print(f"same types on {same} of {len(rows)} parts; kept placements stable: scene "
          f"{np.nanmean([r['stable'] for r in rows]):.3f}, clean "
          f"{np.nanmean([r['clean_stable'] for r in rows]):.3f}")


if __name__ == "__main__":
    main()
