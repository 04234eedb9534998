"""The bundled weights load with no arguments and say what made them."""

import json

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
