"""The bundled weights load with no arguments and say what made them."""

import json
import os
from pathlib import Path

import pytest

from stableplace import load_pipeline
from stableplace.weights import BUNDLED


def test_bundled_weights_load_with_no_arguments():
    stages = load_pipeline()
    for role in ("generator", "refiner", "discriminator"):
        model = getattr(stages, role)
        assert not model.training
        config = json.loads((stages.folders[role] / "config.json").read_text())
        assert config["train"]["stage"] == role
        assert len(config["data_fingerprint"]) == 64
        assert len(config["training_objects"]) >= 275 - 30  # paper size, less validation
        assert (stages.folders[role] / "log.csv").is_file()


def test_bundled_baselines_load():
    stages = load_pipeline(generator="generator_cd", discriminator="discriminator_pn2")
    assert stages.folders["generator"] == BUNDLED / "generator_cd"


def test_unusable_weight_folders_are_one_line_errors(tmp_path):
    """A corrupt, truncated or foreign model.pt and a broken config.json each raise one
    StableplaceError line naming the file."""
    import shutil

    from stableplace.errors import StableplaceError
    from stableplace.training.checkpoints import load_model
    from stableplace.weights import BUNDLED
    weights = (BUNDLED / "generator" / "model.pt").read_bytes()
    cases = {"random": (lambda f: (f / "model.pt").write_bytes(os.urandom(3000)),
                        "not a readable PyTorch file"),
             "truncated": (lambda f: (f / "model.pt").write_bytes(weights[:len(weights) // 2]),
                           "not a readable PyTorch file"),
             "config": (lambda f: (f / "config.json").write_text("[1, 2"),
                        "not a stableplace training config"),
             "no train": (lambda f: (f / "config.json").write_text("{}"),
                          "not a stableplace training config"),
             "stage": (lambda f: shutil.copy(BUNDLED / "discriminator" / "model.pt",
                                             f / "model.pt"), "does not match")}
    for name, (damage, message) in cases.items():
        folder = tmp_path / name
        shutil.copytree(BUNDLED / "generator", folder)
        damage(folder)
        with pytest.raises(StableplaceError, match=message) as raised:
            load_model(folder)
        assert "\n" not in str(raised.value) and str(folder) in str(raised.value), name


def test_loading_weights_imports_no_dataset_code():
    """weights → training.checkpoints must not pull in the dataset or the training loop
    (they import prediction back: a cycle)."""
    import subprocess
    import sys
    code = ("import sys, stableplace.weights; print(sorted(m for m in sys.modules if "
            "m.startswith(('stableplace.dataset', 'stableplace.training.loop', "
            "'stableplace.training.data'))))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


def test_every_bundled_weight_file_loads_with_weights_only():
    import torch
    files = sorted(BUNDLED.glob("*/model.pt"))
    assert len(files) >= 7
    for path in files:
        state = torch.load(path, weights_only=True)
        assert all(isinstance(v, torch.Tensor) for v in state.values()), path


def test_nothing_loads_with_weights_only_false():
    root = Path(__file__).resolve().parents[1]
    needle = "weights_only=" + "False"           # split: this file must not match itself
    hits = [str(p.relative_to(root)) for folder in ("stableplace", "tests", "benchmarks")
            for p in (root / folder).rglob("*.py") if needle in p.read_text()]
    assert hits == []
