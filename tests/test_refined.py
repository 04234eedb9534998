"""D's hard cases: R's outputs and the cloud hull's poses labelled by simulation, and their use
in D's samples."""

import subprocess
import sys

import numpy as np

from stableplace.dataset.refined import load_refined, refined_path
from stableplace.dataset.samples import discriminator_sample
from stableplace.training.data import load_records


def label_copy(tiny_dataset, weights_folder, tmp_path, command_name: str, per_object: int):
    """Run ``dataset <command_name>`` on a copy of the tiny dataset: (copy, command, result)."""
    import shutil
    data = tmp_path / "data"
    shutil.copytree(tiny_dataset, data)
    command = [sys.executable, "-m", "stableplace", "dataset", command_name, str(data),
               "--weights", str(weights_folder), "--per-object", str(per_object), "--quiet"]
    result = subprocess.run(command, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    return data, command, result


def test_label_refined_writes_labelled_orientations_and_resumes(tiny_dataset, weights_folder,
                                                                tmp_path):
    data, command, result = label_copy(tiny_dataset, weights_folder, tmp_path,
                                       "label-refined", 5)
    assert result.stdout.startswith("2 objects labelled, 10 placements")
    training, validation = load_records(data)
    for record in training + validation:
        refined = load_refined(data, record.obj.name)
        assert refined["quat"].shape == (5, 4) and refined["stable"].dtype == bool
        assert np.allclose(np.linalg.norm(refined["quat"], axis=1), 1.0, atol=1e-5)
        assert record.refined is not None and len(record.refined["stable"]) == 5
    # D draws them when asked to, with their labels.
    record = training[0]
    for seed in range(5):
        sample = discriminator_sample(record, np.random.default_rng(seed), points=128,
                                      refined_share=1.0)
        assert sample["label"] in (0, 1) and sample["points"].shape[1] == 4
    stamp = refined_path(data, record.obj.name).stat().st_mtime_ns
    again = subprocess.run(command, capture_output=True, text=True)
    assert again.returncode == 0 and again.stdout.startswith("0 objects labelled")
    assert refined_path(data, record.obj.name).stat().st_mtime_ns == stamp
    # Each run is listed with the objects it labelled (none the second time).
    import json
    runs = json.loads((data / "refined" / "info.json").read_text())["runs"]
    assert [len(run["objects"]) for run in runs] == [2, 0]
    assert runs[0]["weights"] == str(weights_folder) and runs[0]["per_object"] == 5


def test_refined_samples_match_the_stored_label(tiny_dataset):
    training, _ = load_records(tiny_dataset)
    record = training[0]
    # A resting orientation stored as unstable: the sample must carry the stored label.
    resting = record.drops["stable_quat"][record.drops["type"] >= 0][0]
    record.refined = {"quat": np.array([resting]), "stable": np.array([False])}
    sample = discriminator_sample(record, np.random.default_rng(0), points=64,
                                  refined_share=1.0)
    assert sample["label"] == 0          # the stored label wins, whatever the pose
    record.refined = None


def test_label_hull_labels_the_cloud_hulls_faces(tiny_dataset, weights_folder, tmp_path):
    """A box's cloud hull rests on the box's faces: every labelled pose is stable and puts
    a face normal down; a rerun skips the finished objects."""
    from stableplace.geometry.rotations import quat_to_matrix
    data, command, result = label_copy(tiny_dataset, weights_folder, tmp_path,
                                       "label-hull", 6)
    assert result.stdout.startswith("2 objects labelled") and "-> " in result.stdout
    training, validation = load_records(data)
    box = next(r for r in training + validation if "box" in r.obj.name)
    hull = load_refined(data, box.obj.name, "hull")
    assert box.hull is not None and box.refined is None
    assert 4 <= len(hull["stable"]) <= 6 and hull["stable"].all()
    down = np.stack([quat_to_matrix(q).T @ [0.0, 0.0, -1.0] for q in hull["quat"]])
    # The box is axis-aligned in its object frame: gravity along a face normal (±x, ±y, ±z).
    assert np.all(np.abs(down).max(axis=1) > np.cos(np.deg2rad(3.0)))
    again = subprocess.run(command, capture_output=True, text=True)
    assert again.returncode == 0 and again.stdout.startswith("0 objects labelled")
    assert (data / "hull" / "info.json").is_file() and not (data / "refined").exists()


def test_hull_samples_carry_their_label_and_leave_old_data_alone(tiny_dataset):
    training, _ = load_records(tiny_dataset)
    record = training[0]
    resting = record.drops["stable_quat"][record.drops["type"] >= 0][0]
    before = discriminator_sample(record, np.random.default_rng(3), points=64,
                                  refined_share=0.0)
    record.hull = {"quat": np.array([resting]), "stable": np.array([False])}
    try:
        sample = discriminator_sample(record, np.random.default_rng(0), points=64,
                                      hull_share=1.0)
        assert sample["label"] == 0          # the stored label, though the pose rests
        # Hull labels that are not asked for change no sample (no extra random draw).
        unasked = discriminator_sample(record, np.random.default_rng(3), points=64,
                                       refined_share=0.0, hull_share=0.0)
        assert np.array_equal(unasked["points"], before["points"])
        assert unasked["label"] == before["label"]
    finally:
        record.hull = None


def test_balanced_hull_samples_draw_each_label_half_the_time(tiny_dataset):
    from stableplace.dataset.samples import labelled_pick
    training, _ = load_records(tiny_dataset)
    record = training[0]
    quats = np.tile([0.0, 0.0, 0.0, 1.0], (10, 1))
    record.hull = {"quat": quats, "stable": np.arange(10) > 0}     # 9 of 10 rest
    try:
        rng = np.random.default_rng(0)
        plain = [labelled_pick(record, rng, 0.0, 1.0)[1] for _ in range(400)]
        balanced = [labelled_pick(record, rng, 0.0, 1.0, hull_balanced=True)[1]
                    for _ in range(400)]
        assert np.mean(plain) > 0.8 and 0.4 < np.mean(balanced) < 0.6
        # Outside the hull share, no labelled sample.
        assert labelled_pick(record, rng, 0.0, 0.0, hull_balanced=True) is None
    finally:
        record.hull = None


def test_train_refuses_shares_above_one(tiny_dataset, tmp_path):
    result = subprocess.run([sys.executable, "-m", "stableplace", "train", "discriminator",
                             "--data", str(tiny_dataset), "-o", str(tmp_path / "d"),
                             "--refined-share", "0.6", "--hull-share", "0.6"],
                            capture_output=True, text=True)
    assert result.returncode != 0 and "sum to ≤ 1" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not (tmp_path / "d").exists()
