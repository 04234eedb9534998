"""The procedural part catalog: registry, split hygiene, determinism and mesh validity."""

import json
import zlib

import numpy as np
import pytest

from stableplace.errors import StableplaceError, UnknownNameError
from stableplace.objects import catalog
from stableplace.objects.rigid import RigidObject

PAPER_TEST = {"square_nut", "standard_fitting", "conventional_rivet", "collar",
              "tapping_screw", "flanged_block_bearing", "cylindrical_pin", "clamp", "bush",
              "locknut", "t_nut", "key"}
HELD_OUT = {"clamp", "flanged_block_bearing", "key"}

CATEGORY_SPLITS = [(category.name, split) for category in catalog.categories()
                   for split in category.splits]


def test_registry_has_the_paper_categories_and_enough_others():
    names = {category.name for category in catalog.categories()}
    assert len(names) >= 25
    assert PAPER_TEST <= names
    assert {c.name for c in catalog.categories() if c.paper_test} == PAPER_TEST


def test_held_out_categories_never_appear_in_training():
    held_out = {c.name for c in catalog.categories() if c.held_out}
    assert held_out == HELD_OUT
    train = {c.name for c in catalog.categories("train")}
    assert not held_out & train
    assert {c.name for c in catalog.categories("test")} == PAPER_TEST
    assert len(catalog.categories("all")) == len(catalog.categories())


@pytest.mark.parametrize("name,split", CATEGORY_SPLITS)
def test_every_category_builds_a_valid_part_in_each_of_its_splits(name, split):
    part = catalog.make_part(name, 0, split)
    mesh = part.mesh
    assert isinstance(part, RigidObject)
    assert part.name == f"{name}-{split}-0000"
    assert (part.category, part.split, part.source) == (name, split, "catalog")
    assert not part.mass_from_hull
    assert mesh.is_watertight
    assert len(mesh.split(only_watertight=False)) == 1
    assert np.all(np.isfinite(mesh.vertices))
    assert mesh.volume > 0
    assert 0.003 <= part.extent <= 0.2
    assert len(mesh.faces) < 8000


@pytest.mark.parametrize("name", sorted(PAPER_TEST - HELD_OUT))
def test_same_triple_gives_the_same_mesh(name):
    first = catalog.make_part(name, 7, "train")
    again = catalog.make_part(name, 7, "train")
    np.testing.assert_array_equal(first.mesh.vertices, again.mesh.vertices)
    np.testing.assert_array_equal(first.mesh.faces, again.mesh.faces)
    assert first.params == again.params


def test_different_seeds_and_splits_give_different_params():
    for category in catalog.categories():
        split = category.splits[0]
        assert catalog.make_part(category.name, 0, split).params != \
            catalog.make_part(category.name, 1, split).params
    assert catalog.make_part("t_nut", 0, "train").params != \
        catalog.make_part("t_nut", 0, "test").params


def test_seeding_uses_a_stable_hash_of_the_category():
    # crc32 is the same in every process; Python's hash() is salted per run.
    category = catalog.get_category("collar")
    rng = np.random.default_rng([5, zlib.crc32(b"collar"), 1])
    assert catalog.make_part("collar", 5, "test").params == \
        catalog.sample_params(category, "test", rng)


@pytest.mark.parametrize("category", catalog.categories(), ids=lambda c: c.name)
def test_some_shape_parameter_has_disjoint_train_and_test_ranges(category):
    assert any(param.disjoint for param in category.params.values())


@pytest.mark.parametrize("name", sorted(PAPER_TEST))
def test_test_parameters_come_from_the_test_ranges(name):
    category = catalog.get_category(name)
    disjoint = [key for key, param in category.params.items() if param.disjoint]
    for seed in range(10):
        params = catalog.sample_params(category, "test",
                                       catalog.part_rng(name, seed, "test"))
        assert set(params) == set(category.params)
        for key, value in params.items():
            low, high = category.params[key].test
            assert low <= value <= high
        for key in disjoint:
            low, high = category.params[key].train
            assert not low <= params[key] <= high


def test_train_parameters_come_from_the_train_ranges():
    for category in catalog.categories("train"):
        params = catalog.make_part(category.name, 3, "train").params
        for key, value in params.items():
            param = category.params[key]
            assert param.train[0] <= value <= param.train[1]
            if param.integer:
                assert isinstance(value, int)


def test_unknown_category_names_the_known_ones_on_one_line():
    with pytest.raises(UnknownNameError) as error:
        catalog.get_category("sprocket")
    message = str(error.value)
    assert "\n" not in message
    assert "'sprocket'" in message and "t_nut" in message
    with pytest.raises(UnknownNameError):
        catalog.make_part("sprocket", 0)


def test_bad_split_and_out_of_split_requests_are_user_errors():
    for call in (lambda: catalog.categories("val"),
                 lambda: catalog.make_part("t_nut", 0, "val"),
                 lambda: catalog.catalog_entries("val", 1),
                 lambda: catalog.make_part("key", 0, "train"),
                 lambda: catalog.make_part("hex_nut", 0, "test"),
                 lambda: catalog.make_part("t_nut", -1, "train")):
        with pytest.raises(StableplaceError) as error:
            call()
        assert "\n" not in str(error.value)


def test_catalog_entries_list_train_then_test():
    entries = catalog.catalog_entries("all", 2)
    train = catalog.catalog_entries("train", 2)
    test = catalog.catalog_entries("test", 2)
    assert entries == train + test
    named = [c for c in catalog.categories("train") if not c.on_request]
    assert len(train) == 2 * len(named)
    assert len(test) == 2 * len(PAPER_TEST)
    assert {seed for _, _, seed in entries} == {0, 1}
    assert not {name for name, _, _ in train} & HELD_OUT
    assert catalog.catalog_entries("all", 1, ["key", "t_nut"]) == \
        [("t_nut", "train", 0), ("t_nut", "test", 0), ("key", "test", 0)]
    with pytest.raises(StableplaceError):
        catalog.catalog_entries("train", 1, ["clamp"])


def test_random_shapes_are_built_only_when_named():
    on_request = {c.name for c in catalog.categories() if c.on_request}
    assert on_request == {"block_assembly"}
    assert not on_request & {name for name, _, _ in catalog.catalog_entries("train", 1)}
    assert catalog.catalog_entries("train", 3, ["block_assembly"]) == [
        ("block_assembly", "train", seed) for seed in range(3)]


def test_entries_can_start_at_a_later_seed():
    later = catalog.catalog_entries("train", 2, ["t_nut"], first_seed=11)
    assert later == [("t_nut", "train", 11), ("t_nut", "train", 12)]
    default = {seed for _, _, seed in catalog.catalog_entries("train", 11)}
    assert not default & {seed for _, _, seed in catalog.catalog_entries("train", 3,
                                                                         first_seed=11)}


def test_block_assemblies_are_single_solids_of_varied_shape():
    meshes = [catalog.make_part("block_assembly", seed, "train").mesh for seed in range(12)]
    for mesh in meshes:
        assert mesh.is_watertight and mesh.volume > 0
        assert len(mesh.split(only_watertight=False)) == 1
    # Varied: the layout seed changes the shape, not only its size.
    shapes = {round(m.volume / m.convex_hull.volume, 2) for m in meshes}
    assert len(shapes) >= 8


def test_describe_is_json_and_reports_splits():
    described = {entry["name"]: entry for entry in catalog.describe()}
    json.dumps(list(described.values()))
    assert described["clamp"]["splits"] == ["test"]
    assert described["hex_nut"]["splits"] == ["train"]
    assert described["t_nut"]["splits"] == ["train", "test"]
    assert described["key"]["held_out"] and described["key"]["paper_test"]
    assert set(described["t_nut"]["params"]["foot_ratio"]) >= {"train", "test"}
    assert [entry["name"] for entry in catalog.describe("test")] == \
        [c.name for c in catalog.categories("test")]


def test_part_name_matches_make_part():
    assert catalog.part_name("t_nut", "test", 3) == "t_nut-test-0003"
    assert catalog.make_part("t_nut", 3, "test").name == catalog.part_name("t_nut", "test", 3)


def test_a_scaled_part_is_the_part_larger():
    part = catalog.make_part("t_nut", 0, "test")
    big = part.scaled(2.0)
    assert big.name == "t_nut-test-0000-x2" and big.params["scale"] == 2.0
    assert np.isclose(big.extent, 2 * part.extent)
    assert np.isclose(big.volume, 8 * part.volume)
    assert np.allclose(big.com, 2 * part.com)
    with pytest.raises(StableplaceError, match="scale"):
        part.scaled(0.0)
