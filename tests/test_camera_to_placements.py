"""The real-robot path through files only: simulated camera frames of a scene (a part
beside a smaller one, on a table 0.75 m high in a turned world) → ``fuse`` → ``predict
--segment`` gives the placement types of the clean observation, and they hold in
simulation; without ``--segment`` the scene is refused."""

import json
import subprocess
import sys

import numpy as np
import pytest

from stableplace.geometry.pose import Pose

PART, BESIDE, SEED = "t_nut", "cylindrical_pin", 0
#: The table frame in the written world: 0.75 m high, turned 35° and tilted a few degrees.
TABLE_POSE = "0.3,-0.2,0.75,4,-3,35"


def _run(*args, check=True):
    result = subprocess.run([sys.executable, "-m", "stableplace", *map(str, args)],
                            capture_output=True, text=True)
    if check:
        assert result.returncode == 0, result.stderr
    return result


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    root = tmp_path_factory.mktemp("camera_scene")
    _run("observe", PART, "--frames", root / "frames", "--depth-noise", "--beside", BESIDE,
         "--table-pose", TABLE_POSE, "--pose-out", root / "pose.json", "--seed", SEED)
    _run("fuse", root / "frames", "-o", root / "scene.ply")
    _run("predict", root / "scene.ply", "--segment", "-o", root / "placements.json",
         "--seed", SEED)
    return root


def _type_downs(types, object_from_frame: np.ndarray) -> list[np.ndarray]:
    """Per type, its gravity directions (every symmetric copy) in the object's frame."""
    return [np.array(t["downs"]) @ object_from_frame.T for t in types]


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """The smallest angle between any direction of ``a`` (K, 3) and any of ``b`` (L, 3)."""
    return float(np.degrees(np.arccos(np.clip((a @ b.T).max(), -1.0, 1.0))))


@pytest.mark.slow
def test_a_fused_and_segmented_scene_gives_the_clean_clouds_types_and_they_hold(scene):
    import stableplace
    from stableplace.objects.spec import resolve_object
    from stableplace.predict import PredictConfig
    from stableplace.sim.stability import check_placements
    data = json.loads((scene / "placements.json").read_text())
    pose_world = Pose.from_dict(json.loads((scene / "pose.json").read_text()))
    table_from_input = Pose.from_dict(data["table_from_input"])
    # Segmentation found the table: in its frame, the part stands upright as observed.
    in_table = table_from_input @ pose_world
    clean_cloud, pose_clean = stableplace.observe(PART, seed=SEED)
    assert np.degrees(np.arccos(np.clip(
        (in_table.rotation.T @ [0, 0, -1]) @ (pose_clean.rotation.T @ [0, 0, -1]), -1, 1))) < 2
    clean = stableplace.predict(clean_cloud, config=PredictConfig(seed=SEED))
    # The same placement types, compared in the part's own frame (10°, both ways).
    scene_downs = _type_downs(data["types"], pose_world.rotation.T)
    clean_downs = _type_downs(clean.types, pose_clean.rotation.T)
    for downs in scene_downs:
        assert min(_angle_deg(downs, other) for other in clean_downs) <= 10.0
    for downs in clean_downs:
        assert min(_angle_deg(downs, other) for other in scene_downs) <= 10.0
    # Every kept placement of the part as the scene showed it, re-simulated (10° / 2 cm).
    part = resolve_object(PART)
    placed = [Pose.from_dict(p["object_in_table"]) @ pose_world for p in data["placements"]]
    stable = [r.stable for r in check_placements(part, placed)]
    clean_stable = [r.stable for r in check_placements(
        part, [p.object_pose(pose_clean) for p in clean.prediction.placements])]
    assert np.mean(stable) >= min(0.9, np.mean(clean_stable)), (stable, clean_stable)
    # transform moves the input cloud onto the same table: its lowest point on the plane.
    from stableplace.geometry.cloud_io import read_cloud
    from stableplace.perception.segment import segment
    cut = segment(read_cloud(scene / "scene.ply"))
    object_input = table_from_input.to_local(cut.object_cloud.points)
    for entry in data["placements"][:3]:
        moved = Pose.from_matrix(entry["transform"]).apply(object_input)
        assert abs(table_from_input.apply(moved)[:, 2].min()) < 2e-3


def test_the_scene_without_segment_is_one_error_line_and_no_file(scene):
    out = scene / "refused.json"
    result = _run("predict", scene / "scene.ply", "-o", out, check=False)
    assert result.returncode == 2 and not out.exists()
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "--segment" in lines[0]
