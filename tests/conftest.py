"""Shared fixtures: simple solids with known placement types, dropped once per test worker."""

import os

import numpy as np
import pytest
import trimesh

from stableplace.objects.rigid import RigidObject, prepare_mesh
from stableplace.sim.drops import drop_object


# Files by their share of the suite's time (`pytest --durations=0`), heaviest first:
# pytest-xdist hands out whole files in collection order, and a heavy file left for the
# end would keep one worker busy while the other idles.
HEAVIEST_FIRST = ("test_regrasp.py", "test_dataset.py", "test_regrasp_cli.py",
                  "test_parallel.py", "test_training.py", "test_demo.py", "test_predict.py")


def pytest_collection_modifyitems(items):
    rank = {name: k for k, name in enumerate(HEAVIEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: file order kept


def pytest_configure(config):
    """Under pytest-xdist every worker has one core: torch's own threads would fight it."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        import torch
        torch.set_num_threads(1)


def solid(name: str, mesh: trimesh.Trimesh) -> RigidObject:
    mesh, _ = prepare_mesh(mesh, name, allow_hull_fallback=False)
    return RigidObject(name, "test-solid", mesh)


def hex_nut_mesh(across_corners=0.02, height=0.008, hole=0.0085) -> trimesh.Trimesh:
    prism = trimesh.creation.cylinder(radius=across_corners / 2, height=height, sections=6)
    bore = trimesh.creation.cylinder(radius=hole / 2, height=height * 2, sections=32)
    return trimesh.boolean.difference([prism, bore], engine="manifold")


SOLIDS = {
    # Three different side lengths: three types (each face pair is one type by symmetry).
    "box": lambda: trimesh.creation.box((0.02, 0.03, 0.05)),
    # 30 mm diameter, 40 mm long: on an end or on the side.
    "cylinder": lambda: trimesh.creation.cylinder(radius=0.015, height=0.04, sections=32),
    # On a flat face or on one of the six side faces.
    "hex_nut": hex_nut_mesh,
}
EXPECTED_TYPES = {"box": 3, "cylinder": 2, "hex_nut": 2}
DROPS = 250


@pytest.fixture(scope="package")
def solids() -> dict[str, RigidObject]:
    return {name: solid(name, make()) for name, make in SOLIDS.items()}


@pytest.fixture(scope="package")
def dropped(solids):
    """Drop records of each simple solid (seeded), shared by the physics tests."""
    return {name: drop_object(obj, DROPS, np.random.default_rng(7))
            for name, obj in solids.items()}


@pytest.fixture(scope="package")
def tiny_dataset(tmp_path_factory, solids):
    """A two-object dataset (box and hex nut) with observations, for training tests."""
    from stableplace.dataset.build import Recipe, build_dataset, object_specs
    root = tmp_path_factory.mktemp("tiny_dataset")
    objects = [solids["box"], solids["hex_nut"]]
    build_dataset(root, object_specs(objects),
                  Recipe(drops=80, placements=24, observations=2, seed=0),
                  show_progress=False)
    return root


@pytest.fixture(scope="package")
def weights_folder(tiny_dataset, tmp_path_factory):
    """G, R and D trained for two steps: enough to exercise files and the CLI."""
    from stableplace.training.checkpoints import TrainConfig
    from stableplace.training.loop import Trainer
    from stableplace.training.stages import SampleSizes
    root = tmp_path_factory.mktemp("weights")
    for stage in ("generator", "refiner", "discriminator"):
        config = TrainConfig(stage=stage, epochs=1, steps_per_epoch=2, batch_size=2,
                             validation_batches=1, sizes=SampleSizes(points=256))
        Trainer(config, tiny_dataset, root / stage).run()
    return root


@pytest.fixture(scope="package")
def mesh_folder(tmp_path_factory):
    """A folder laid out as category/file with OBJ meshes in metres."""
    root = tmp_path_factory.mktemp("meshes")
    (root / "blocks").mkdir()
    (root / "rods").mkdir()
    trimesh.creation.box((0.02, 0.03, 0.05)).export(root / "blocks" / "brick.obj")
    trimesh.creation.box((0.03, 0.03, 0.012)).export(root / "blocks" / "tile.obj")
    trimesh.creation.cylinder(radius=0.006, height=0.05, sections=24).export(
        root / "rods" / "rod.obj")
    trimesh.creation.cylinder(radius=0.02, height=0.01, sections=6).export(
        root / "rods" / "hexdisc.obj")
    return root
