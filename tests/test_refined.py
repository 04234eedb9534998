"""D's hard negatives: R's outputs labelled by simulation, and their use in D's samples."""

import subprocess
import sys

import numpy as np

from stableplace.dataset.refined import load_refined, refined_path
from stableplace.dataset.samples import discriminator_sample
from stableplace.training.data import load_records


def test_label_refined_writes_labelled_orientations_and_resumes(tiny_dataset, weights_folder,
                                                                tmp_path):
    import shutil
    data = tmp_path / "data"
    shutil.copytree(tiny_dataset, data)
    command = [sys.executable, "-m", "stableplace", "dataset", "label-refined", str(data),
               "--weights", str(weights_folder), "--per-object", "5", "--quiet"]
    result = subprocess.run(command, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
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
