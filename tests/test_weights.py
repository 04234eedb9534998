"""The bundled weights: each network's files agree with each other, load into eval-mode
modules from any folder, fail clearly when missing, and the discriminators they hold tell
a box lying on a face from one tilted onto an edge."""

import json
import shutil
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from clouds import box_cloud
from stableplace import load_pipeline
from stableplace.dataset.samples import placed_input
from stableplace.errors import StableplaceError
from stableplace.models.discriminator import PointNet2Discriminator
from stableplace.models.generator import OrientationGenerator
from stableplace.models.refiner import PlacementRefiner
from stableplace.training.stages import SampleSizes, make_stage
from stableplace.weights import BUNDLED, weight_folder

#: The networks the package ships (stableplace.weights' docstring).
NAMES = ("generator", "refiner", "discriminator", "generator_cd", "generator_l2g",
         "discriminator_pn2", "generator_interim")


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


def built_from_config(folder):
    """The untrained network ``config.json`` describes (stage, variant, preset), with the
    training config's own fields, not through the loader under test."""
    train = json.loads((folder / "config.json").read_text())["train"]
    stage = make_stage(train["stage"], train["variant"], SampleSizes(**train["sizes"]))
    return stage.build_model(train["preset"])


def test_every_shipped_network_is_bundled():
    assert {p.parent.name for p in BUNDLED.glob("*/model.pt")} == set(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_each_bundled_config_describes_its_state_dict(name):
    """``config.json`` rebuilds a network whose parameters and buffers have exactly the
    names and shapes stored in ``model.pt``, and whose sizes are the ones it records."""
    folder = BUNDLED / name
    config = json.loads((folder / "config.json").read_text())
    model = built_from_config(folder)
    state = torch.load(folder / "model.pt", map_location="cpu", weights_only=True)
    expected = model.state_dict()
    assert set(state) == set(expected)
    for key, value in state.items():
        assert value.shape == expected[key].shape, key
        assert value.dtype == expected[key].dtype, key
        assert torch.isfinite(value.float()).all(), key
    recorded = json.loads(json.dumps(asdict(model.config), default=list))
    assert config["model"] == recorded


def test_load_pipeline_loads_the_asked_networks_from_their_files_in_eval_mode():
    stages = load_pipeline(generator="generator_cd", discriminator="discriminator_pn2")
    kinds = {"generator": OrientationGenerator, "refiner": PlacementRefiner,
             "discriminator": PointNet2Discriminator}
    for role, name in (("generator", "generator_cd"), ("refiner", "refiner"),
                       ("discriminator", "discriminator_pn2")):
        model = getattr(stages, role)
        assert isinstance(model, kinds[role])
        assert not any(module.training for module in model.modules())   # BN, dropout too
        stored = torch.load(BUNDLED / name / "model.pt", map_location="cpu", weights_only=True)
        loaded = model.state_dict()
        assert all(torch.equal(loaded[key], value) for key, value in stored.items()), name
        # The trained weights, not the initialisation the config alone gives.
        fresh = built_from_config(BUNDLED / name).state_dict()
        assert any(not torch.equal(fresh[key], value) for key, value in stored.items()
                   if value.is_floating_point())


def outputs(stages, seed=0):
    """G's, R's and D's outputs on one fixed random input each."""
    generator = torch.Generator().manual_seed(seed)
    cloud = torch.randn(2, 300, 3, generator=generator) * 0.4
    noise = stages.generator.sample_noise(2, 16, generator)
    placed = torch.cat([torch.rand(2, 300, 3, generator=generator),
                        torch.ones(2, 300, 1)], dim=-1)
    with torch.no_grad():
        return (stages.generator(cloud, noise), stages.refiner(cloud),
                stages.discriminator(placed))


def test_a_copied_weights_folder_loads_alike(tmp_path):
    """``config.json`` and ``model.pt`` are all a network needs: copied anywhere (as
    ``stableplace train -o`` lays them out), they give the outputs of the bundled ones."""
    for name in ("generator", "refiner", "discriminator"):
        (tmp_path / name).mkdir()
        for file in ("config.json", "model.pt"):
            shutil.copy(BUNDLED / name / file, tmp_path / name / file)
    copied, bundled = load_pipeline(tmp_path), load_pipeline()
    assert copied.folders == {role: tmp_path / role for role in copied.folders}
    for ours, theirs in zip(outputs(copied), outputs(bundled)):
        assert torch.isfinite(ours).all()
        torch.testing.assert_close(ours, theirs, rtol=0, atol=0)


def test_a_missing_or_mismatched_network_fails_clearly(tmp_path):
    with pytest.raises(StableplaceError, match="no trained generator in") as error:
        load_pipeline(tmp_path)
    assert str(tmp_path) in str(error.value)
    with pytest.raises(StableplaceError, match="no trained nonesuch"):
        weight_folder("nonesuch")
    # A config.json without its model.pt is no trained network either.
    (tmp_path / "lonely").mkdir()
    shutil.copy(BUNDLED / "refiner" / "config.json", tmp_path / "lonely" / "config.json")
    with pytest.raises(StableplaceError, match="no trained lonely"):
        weight_folder("lonely", tmp_path)
    # Weights under another network's config: refused, not half loaded.
    for role, name in (("generator", "generator"), ("refiner", "refiner"),
                       ("discriminator", "discriminator")):
        (tmp_path / role).mkdir()
        shutil.copy(BUNDLED / name / "config.json", tmp_path / role / "config.json")
        shutil.copy(BUNDLED / name / "model.pt", tmp_path / role / "model.pt")
    shutil.copy(BUNDLED / "discriminator_pn2" / "model.pt",
                tmp_path / "discriminator" / "model.pt")
    with pytest.raises((RuntimeError, StableplaceError), match="state_dict|model"):
        load_pipeline(tmp_path)


def box_placements(tilts_deg, yaws_deg=(0.0, 140.0)):
    """D's inputs (placed_input) of a 50 × 30 × 15 mm box at each tilt about the world x
    axis after each yaw: 0° lies on its largest face, the others balance on an edge."""
    points = box_cloud([0.05, 0.03, 0.015], 1024, seed=0)
    clouds = []
    for tilt in tilts_deg:
        for yaw in yaws_deg:
            rotated = points @ Rotation.from_euler("zx", [yaw, tilt], degrees=True).as_matrix().T
            clouds.append(placed_input(rotated - [0.0, 0.0, rotated[:, 2].min()]))
    return torch.tensor(np.stack(clouds), dtype=torch.float32)


def test_the_bundled_discriminators_tell_a_box_on_a_face_from_one_on_an_edge():
    """A part they never saw, exactly on a face or tilted 20–50° onto an edge. Measured:
    D scores the face ≥ 0.999 and an edge ≤ 0.25; D_PN2, the weaker baseline, ≥ 0.995 and
    ≤ 0.68; the bars below leave wide margins, far beyond what rounding could move."""
    flat, tilted = box_placements([0.0]), box_placements([20.0, 50.0])
    for name, bar in (("discriminator", 0.5), ("discriminator_pn2", None)):
        network = load_pipeline(discriminator=name).discriminator
        with torch.no_grad():
            on_face = network.score(network(flat))
            on_edge = network.score(network(tilted))
        assert on_face.min() > on_edge.max() + 0.2, name
        if bar is not None:
            assert on_face.min() > 0.9 and on_edge.max() < bar, name


def test_unusable_weight_folders_are_one_line_errors(tmp_path):
    """A corrupt, truncated or foreign model.pt and a broken config.json each raise one
    StableplaceError line naming the file."""
    import shutil

    from stableplace.errors import StableplaceError
    from stableplace.training.checkpoints import load_model
    from stableplace.weights import BUNDLED
    weights = (BUNDLED / "generator" / "model.pt").read_bytes()
    rng = np.random.default_rng(0)
    # Random bytes that start like a pickle reach the unpickler's opcode loop, which fails
    # with arbitrary exceptions: several draws, and a pickle protocol header on some.
    noise = {f"random {i}": (b"\x80\x02" if i % 2 else b"") + rng.bytes(3000)
             for i in range(8)}
    cases = {name: (lambda f, b=b: (f / "model.pt").write_bytes(b),
                    "not a readable PyTorch file") for name, b in noise.items()}
    cases |= {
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
