"""The procedural catalog of mechanical parts and its train/test split.

Each :class:`Category` is a kind of real part (a T-nut, a clevis pin, ...) with named
shape parameters. Every parameter has a *train* and a *test* range, and at least one
shape-defining parameter per category has disjoint ranges, so test parts come from
proportions never seen in training. Three categories are held out of training entirely.

Splits:

* ``"train"``: every category except the held-out ones, parameters from train ranges;
* ``"test"``: the twelve test categories of the paper, parameters from test ranges.

A part is a pure function of ``(category, seed, split)``; see :func:`make_part`.
Lengths are in metres; ``*_ratio`` parameters are unitless fractions (see each builder's
docstring in :mod:`stableplace.objects.parts` for what a ratio is relative to).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import trimesh

from stableplace.errors import MeshError, StableplaceError, UnknownNameError
from stableplace.objects.parts import (
    assemblies,
    bearings,
    brackets,
    fasteners,
    fittings,
    nuts,
    pins,
    rings,
    transmission,
)
from stableplace.objects.rigid import RigidObject, prepare_mesh
from stableplace.seeding import name_key

SPLITS = ("train", "test")
#: Part of the RNG seed, so a category's train and test parts never share a stream.
_SPLIT_INDEX = {"train": 0, "test": 1}

#: The paper's twelve test categories, in the paper's order.
PAPER_TEST_CATEGORIES = (
    "square_nut", "standard_fitting", "conventional_rivet", "collar", "tapping_screw",
    "flanged_block_bearing", "cylindrical_pin", "clamp", "bush", "locknut", "t_nut", "key",
)
#: Never in training: they measure generalisation to unseen kinds of part.
HELD_OUT_CATEGORIES = ("clamp", "flanged_block_bearing", "key")
#: Random shapes rather than a kind of part: in a dataset only when named (``categories``),
#: so the default training set stays the named parts (docs/objects.md).
ON_REQUEST_CATEGORIES = ("block_assembly",)


@dataclass(frozen=True)
class Param:
    """One shape parameter: a closed train interval and a closed test interval.

    ``integer`` parameters (counts, on/off flags) are drawn uniformly from the integers in
    the interval; others uniformly from the real interval.
    """

    train: tuple[float, float]
    test: tuple[float, float]
    integer: bool = False

    def __post_init__(self):
        for interval in (self.train, self.test):
            if len(interval) != 2 or interval[0] > interval[1]:
                raise ValueError(f"bad parameter interval {interval}")

    @property
    def disjoint(self) -> bool:
        """True when no value can be drawn in both splits."""
        return self.train[1] < self.test[0] or self.test[1] < self.train[0]

    def interval(self, split: str) -> tuple[float, float]:
        return self.train if split == "train" else self.test


def _p(train: tuple[float, float], test: tuple[float, float] | None = None,
       integer: bool = False) -> Param:
    """Shorthand: a parameter whose test range is its train range unless given."""
    return Param(train=train, test=train if test is None else test, integer=integer)


def _flag() -> Param:
    """An on/off feature (0 or 1), sampled alike in both splits."""
    return _p((0, 1), integer=True)


@dataclass(frozen=True, eq=False)
class Category:
    """A kind of mechanical part.

    Attributes:
        name: snake_case identifier, e.g. ``"t_nut"``.
        title: human-readable name.
        description: one sentence on what the part is.
        params: parameter name -> ranges; the builder reads exactly these names.
        build: parameters -> closed mesh in metres.
        paper_test: one of the paper's twelve test categories.
        held_out: never in the training split.
        on_request: listed in a dataset only when named (:func:`catalog_entries`).
    """

    name: str
    title: str
    description: str
    params: dict[str, Param]
    build: Callable[[Mapping[str, float]], trimesh.Trimesh]
    paper_test: bool = False
    held_out: bool = False
    on_request: bool = False

    @property
    def splits(self) -> tuple[str, ...]:
        """The splits this category appears in."""
        return tuple(s for s, member in (("train", not self.held_out),
                                         ("test", self.paper_test)) if member)


def _category(name: str, title: str, description: str,
              build: Callable[[Mapping[str, float]], trimesh.Trimesh],
              **params: Param) -> Category:
    return Category(name=name, title=title, description=description, params=params,
                    build=build, paper_test=name in PAPER_TEST_CATEGORIES,
                    held_out=name in HELD_OUT_CATEGORIES,
                    on_request=name in ON_REQUEST_CATEGORIES)


# The registry. Ranges keep every dependent size safe (holes as fractions of the outside,
# etc.), so any draw from either range builds a valid part of 5-120 mm.
_CATEGORIES: tuple[Category, ...] = (
    # --- the paper's test categories ---
    _category("square_nut", "Square nut", "DIN 557/562 square nut with a threaded hole.",
              nuts.build_square_nut,
              width=_p((0.006, 0.024)), height_ratio=_p((0.35, 0.6), (0.65, 0.9)),
              hole_ratio=_p((0.4, 0.6)), chamfered=_flag()),
    _category("standard_fitting", "Standard fitting (hex nipple)",
              "Straight pipe fitting: two threaded ends and a hex in the middle, bored "
              "through.", fittings.build_standard_fitting,
              pipe_diameter=_p((0.008, 0.03)), reducer_ratio=_p((0.7, 1.0)),
              hex_ratio=_p((1.15, 1.4)), hex_length_ratio=_p((0.35, 0.6)),
              end_length_ratio=_p((0.6, 1.0), (1.1, 1.6)), bore_ratio=_p((0.55, 0.75))),
    _category("conventional_rivet", "Conventional rivet",
              "Solid round-head rivet.", fasteners.build_conventional_rivet,
              shank_diameter=_p((0.003, 0.012)), length_ratio=_p((1.5, 4.0), (4.5, 7.0)),
              head_ratio=_p((1.6, 1.9)), head_height_ratio=_p((0.5, 0.7))),
    _category("collar", "Shaft collar", "Set collar with a radial set-screw hole.",
              rings.build_collar,
              bore=_p((0.004, 0.04)), outer_ratio=_p((1.6, 2.2)),
              width_ratio=_p((0.3, 0.45), (0.5, 0.7)), screw_ratio=_p((0.15, 0.25))),
    _category("tapping_screw", "Tapping screw",
              "Self-tapping screw, pan or countersunk head with a cross recess, pointed.",
              fasteners.build_tapping_screw,
              diameter=_p((0.0029, 0.0063)), length_ratio=_p((2.0, 4.0), (4.5, 7.0)),
              head_ratio=_p((1.8, 2.1)), countersunk=_flag()),
    _category("flanged_block_bearing", "Flanged block bearing",
              "Two-bolt flanged bearing unit: rhombic flange, housing boss, bearing insert.",
              bearings.build_flanged_block_bearing,
              bore=_p((0.01, 0.018)), housing_ratio=_p((2.4, 2.8)),
              span_ratio=_p((4.2, 4.8), (5.0, 5.6)), flange_ratio=_p((0.45, 0.65)),
              boss_ratio=_p((0.5, 0.9)), insert_ratio=_p((1.3, 1.7))),
    _category("cylindrical_pin", "Cylindrical pin", "Parallel dowel pin, chamfered ends.",
              pins.build_cylindrical_pin,
              diameter=_p((0.003, 0.012)), length_ratio=_p((2.0, 5.0), (5.5, 9.0)),
              chamfer_ratio=_p((0.05, 0.15))),
    _category("clamp", "Pipe clamp",
              "Two-hole saddle clamp: a half ring over the pipe with a bolt tab each side.",
              brackets.build_clamp,
              pipe_diameter=_p((0.01, 0.036)), thickness_ratio=_p((0.06, 0.12)),
              width_ratio=_p((0.35, 0.7)), tab_ratio=_p((0.4, 0.6), (0.7, 1.0)),
              leg_ratio=_p((0.3, 1.0)), hole_ratio=_p((0.35, 0.55))),
    _category("bush", "Bush", "Plain or flanged sleeve bush.", rings.build_bush,
              bore=_p((0.004, 0.04)), wall_ratio=_p((0.1, 0.25)),
              length_ratio=_p((0.6, 1.2), (1.4, 2.2)), flanged=_flag(),
              flange_ratio=_p((1.25, 1.6)), flange_thickness_ratio=_p((0.1, 0.25))),
    _category("locknut", "Lock nut", "Nylon-insert hex lock nut with its domed collar.",
              nuts.build_locknut,
              across_flats=_p((0.006, 0.03)), hex_ratio=_p((0.5, 0.62)),
              crown_ratio=_p((0.2, 0.3), (0.33, 0.45)), hole_ratio=_p((0.55, 0.65))),
    _category("t_nut", "T-slot nut", "T-shaped slot nut with a threaded through-hole.",
              nuts.build_t_nut,
              thread_diameter=_p((0.005, 0.02)), neck_ratio=_p((1.2, 1.5)),
              foot_ratio=_p((1.4, 1.75), (1.85, 2.2)), length_ratio=_p((0.9, 1.4)),
              foot_height_ratio=_p((0.5, 0.9)), neck_height_ratio=_p((0.5, 1.0))),
    _category("key", "Parallel key", "Rectangular key bar with round or square ends.",
              pins.build_key,
              width=_p((0.003, 0.014)), height_ratio=_p((0.55, 0.9)),
              length_ratio=_p((2.0, 4.5), (5.0, 8.0)), round_ends=_p((0, 2), integer=True)),
    # --- further training categories ---
    _category("hex_nut", "Hex nut", "Hexagon nut chamfered on both faces.",
              nuts.build_hex_nut,
              across_flats=_p((0.005, 0.036)), height_ratio=_p((0.7, 0.9), (0.45, 0.62)),
              hole_ratio=_p((0.55, 0.65))),
    _category("flange_nut", "Flange nut", "Hexagon nut with a wide washer flange.",
              nuts.build_flange_nut,
              across_flats=_p((0.007, 0.024)), height_ratio=_p((0.7, 0.95)),
              flange_ratio=_p((1.3, 1.45), (1.5, 1.7)),
              flange_thickness_ratio=_p((0.08, 0.15)), hole_ratio=_p((0.55, 0.65))),
    _category("castle_nut", "Castle nut", "Slotted hex nut with a crown for a split pin.",
              nuts.build_castle_nut,
              across_flats=_p((0.008, 0.03)), height_ratio=_p((0.9, 1.2)),
              crown_ratio=_p((0.28, 0.38), (0.42, 0.55)),
              slot_pairs=_p((2, 3), integer=True), slot_ratio=_p((0.25, 0.4)),
              hole_ratio=_p((0.55, 0.62))),
    _category("wing_nut", "Wing nut", "Round boss with two wings for turning by hand.",
              nuts.build_wing_nut,
              thread_diameter=_p((0.004, 0.016)), boss_ratio=_p((1.8, 2.2)),
              span_ratio=_p((3.6, 4.4), (4.8, 5.8)), wing_height_ratio=_p((1.6, 2.2)),
              wing_thickness_ratio=_p((0.3, 0.45))),
    _category("hex_bolt", "Hex bolt", "Hexagon head bolt with a plain shank.",
              fasteners.build_hex_bolt,
              diameter=_p((0.004, 0.014)), length_ratio=_p((2.5, 5.0), (5.5, 8.0)),
              head_ratio=_p((1.5, 1.75)), head_height_ratio=_p((0.6, 0.72))),
    _category("thumb_screw", "Thumb screw", "Screw with a tall fluted head for the fingers.",
              fasteners.build_thumb_screw,
              diameter=_p((0.003, 0.01)), length_ratio=_p((1.5, 4.0)),
              head_ratio=_p((2.4, 3.1), (3.3, 4.2)), head_height_ratio=_p((0.7, 1.2)),
              flutes=_p((10, 18), integer=True)),
    _category("eye_bolt", "Eye bolt", "Lifting eye: a ring on a collar over a shank.",
              fasteners.build_eye_bolt,
              diameter=_p((0.006, 0.012)), length_ratio=_p((1.2, 2.5)),
              eye_ratio=_p((1.8, 2.4), (2.6, 3.2)), section_ratio=_p((0.8, 1.1))),
    _category("hex_standoff", "Hex standoff", "Hexagon spacer, female-female or male-female.",
              fasteners.build_hex_standoff,
              across_flats=_p((0.004, 0.012)), length_ratio=_p((1.0, 3.0), (3.5, 6.0)),
              hole_ratio=_p((0.5, 0.6)), male=_flag()),
    _category("taper_pin", "Taper pin", "Conical pin with domed ends.", pins.build_taper_pin,
              diameter=_p((0.003, 0.012)), length_ratio=_p((3.0, 8.0)),
              taper=_p((0.02, 0.06), (0.08, 0.125))),
    _category("spring_pin", "Spring pin", "Slotted rolled tube pin, chamfered ends.",
              pins.build_spring_pin,
              diameter=_p((0.003, 0.012)), length_ratio=_p((2.0, 5.0), (5.5, 8.0)),
              wall_ratio=_p((0.08, 0.16)), slot_ratio=_p((0.1, 0.25))),
    _category("clevis_pin", "Clevis pin", "Headed pin with a split-pin cross hole.",
              pins.build_clevis_pin,
              diameter=_p((0.004, 0.016)), length_ratio=_p((2.0, 4.0), (4.5, 6.5)),
              head_ratio=_p((1.5, 1.8)), head_height_ratio=_p((0.3, 0.45)),
              cross_hole_ratio=_p((0.2, 0.32))),
    _category("flat_washer", "Flat washer", "Plain round washer.", rings.build_flat_washer,
              bore=_p((0.005, 0.03)), outer_ratio=_p((1.8, 2.2), (2.5, 3.2)),
              thickness_ratio=_p((0.12, 0.2))),
    _category("retaining_ring", "Retaining ring", "External circlip with two plier lugs.",
              rings.build_retaining_ring,
              bore=_p((0.012, 0.06)), band_ratio=_p((0.06, 0.1)),
              thickness_ratio=_p((0.045, 0.07)), gap_deg=_p((25.0, 40.0), (45.0, 60.0))),
    _category("spur_gear", "Spur gear", "Straight-toothed gear with a bore and optional hub.",
              transmission.build_spur_gear,
              module=_p((0.0005, 0.0025)), teeth=_p((12, 28), (30, 44), integer=True),
              face_ratio=_p((3.0, 10.0)), bore_ratio=_p((0.15, 0.4)), hub=_flag()),
    _category("v_pulley", "V-belt pulley", "Pulley with V grooves, web and hub.",
              transmission.build_v_pulley,
              diameter=_p((0.03, 0.12)), grooves=_p((1, 2), (3, 4), integer=True),
              groove_ratio=_p((0.2, 0.32)), bore_ratio=_p((0.1, 0.2)),
              hub_ratio=_p((0.0, 0.5))),
    _category("shaft_coupling", "Shaft coupling",
              "Rigid sleeve coupling with a set-screw hole over each shaft.",
              transmission.build_shaft_coupling,
              bore=_p((0.004, 0.016)), outer_ratio=_p((1.8, 2.5)),
              length_ratio=_p((1.2, 1.8), (2.0, 2.8)), step_ratio=_p((0.7, 1.0))),
    _category("angle_bracket", "Angle bracket", "L-shaped plate bracket with bolt holes.",
              brackets.build_angle_bracket,
              leg=_p((0.02, 0.08)), leg_ratio=_p((0.5, 0.9), (1.0, 1.5)),
              width_ratio=_p((0.3, 0.8)), thickness_ratio=_p((0.06, 0.12)),
              holes=_p((1, 2), integer=True), gusset=_flag()),
    _category("pipe_elbow", "Pipe elbow", "Bent tube with socket ends.",
              fittings.build_pipe_elbow,
              pipe_diameter=_p((0.01, 0.035)), wall_ratio=_p((0.08, 0.18)),
              bend_ratio=_p((0.8, 1.2), (1.4, 2.0)), angle_deg=_p((45.0, 90.0)),
              socket_ratio=_p((0.4, 0.8))),
    _category("block_assembly", "Block assembly",
              "Random base solid with smaller solids fused on and through holes (training "
              "only: shapes no other category has).", assemblies.build_block_assembly,
              size=_p((0.015, 0.07), (0.075, 0.1)), aspect_y=_p((0.3, 1.0)),
              aspect_z=_p((0.12, 0.8)), features=_p((1, 3), integer=True),
              holes=_p((0, 2), integer=True), layout=_p((0, 999_999), integer=True)),
)
_BY_NAME: dict[str, Category] = {category.name: category for category in _CATEGORIES}


def _check_split(split: str, allowed: tuple[str, ...] = SPLITS) -> str:
    if split not in allowed:
        raise StableplaceError(f"unknown split {split!r}; expected one of: {', '.join(allowed)}")
    return split


def categories(split: str | None = None) -> list[Category]:
    """Categories in a split (``"train"``, ``"test"``), or all of them (``None``/``"all"``)."""
    if split is None or _check_split(split, (*SPLITS, "all")) == "all":
        return list(_CATEGORIES)
    return _members(split)


def _members(split: str) -> list[Category]:
    return [category for category in _CATEGORIES if split in category.splits]


def get_category(name: str) -> Category:
    try:
        return _BY_NAME[name]
    except KeyError:
        raise UnknownNameError(
            f"unknown category {name!r}; known: {', '.join(_BY_NAME)}") from None


def sample_params(category: Category, split: str, rng: np.random.Generator
                  ) -> dict[str, float]:
    """Draw one value per parameter, in declaration order, from the split's ranges."""
    _check_split(split)
    values: dict[str, float] = {}
    for name, param in category.params.items():
        low, high = param.interval(split)
        if param.integer:
            values[name] = int(rng.integers(int(low), int(high), endpoint=True))
        else:
            values[name] = float(rng.uniform(low, high))
    return values


def part_rng(category: str, seed: int, split: str) -> np.random.Generator:
    return np.random.default_rng([int(seed), name_key(category), _SPLIT_INDEX[split]])


def part_name(category: str, split: str, seed: int) -> str:
    """The name of catalog part ``(category, seed, split)``, e.g. ``"t_nut-test-0003"``."""
    return f"{category}-{split}-{int(seed):04d}"


def make_part(category: str, seed: int, split: str = "train") -> RigidObject:
    """Build the catalog part ``(category, seed, split)``; the same triple always gives the
    same mesh. The category must belong to the split (held-out categories have no train
    parts; only the paper's test categories have test parts)."""
    _check_split(split)
    spec = get_category(category)
    if split not in spec.splits:
        reason = "it is held out of training" if spec.held_out else \
            "only the paper's test categories are"
        raise StableplaceError(f"category {category!r} is not in the {split} split ({reason})")
    if int(seed) != seed or seed < 0:
        raise StableplaceError(f"seed must be a non-negative integer, got {seed!r}")
    params = sample_params(spec, split, part_rng(category, seed, split))
    name = part_name(category, split, seed)
    mesh, from_hull = prepare_mesh(spec.build(params), name, allow_hull_fallback=False)
    bodies = len(mesh.split(only_watertight=False))
    if bodies != 1:
        raise MeshError(f"{name}: the part came out in {bodies} pieces")
    return RigidObject(name=name, category=category, mesh=mesh, split=split, params=params,
                       source="catalog", mass_from_hull=from_hull)


def catalog_entries(split: str, objects_per_category: int,
                    categories: list[str] | None = None, first_seed: int = 0
                    ) -> list[tuple[str, str, int]]:
    """The ``(category, split, seed)`` triples of a dataset, seeds ``first_seed`` to
    ``first_seed + n − 1``.

    ``split="all"`` lists the train entries, then the test entries. ``categories``
    restricts the list (kept in catalog order); a named category is skipped in a split it
    does not belong to, and naming one that is in none of the requested splits is an error.
    Without ``categories``, the on-request ones (random shapes) are left out.
    """
    splits = SPLITS if _check_split(split, (*SPLITS, "all")) == "all" else (split,)
    if objects_per_category < 0:
        raise StableplaceError(f"objects per category must be >= 0, got {objects_per_category}")
    # ``categories`` shadows the function of that name here; _members does its job.
    wanted = None
    if categories is not None:
        wanted = {get_category(name).name for name in categories}
        for name in categories:
            if not set(splits) & set(_BY_NAME[name].splits):
                raise StableplaceError(
                    f"category {name!r} is not in the {' or '.join(splits)} split")
    entries = []
    for split_name in splits:
        for category in _members(split_name):
            if (category.name in wanted) if wanted is not None else not category.on_request:
                entries += [(category.name, split_name, seed)
                            for seed in range(first_seed, first_seed + objects_per_category)]
    return entries


def describe(split: str | None = None) -> list[dict]:
    """A JSON-able summary of the categories in a split (all when ``None``)."""
    return [{
        "name": category.name,
        "title": category.title,
        "description": category.description,
        "paper_test": category.paper_test,
        "held_out": category.held_out,
        "splits": list(category.splits),
        "params": {name: {"train": list(param.train), "test": list(param.test),
                          "integer": param.integer}
                   for name, param in category.params.items()},
    } for category in categories(split)]
