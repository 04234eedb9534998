"""Nuts: square, hex, flange, castle, wing, nylon-insert lock nut and T-slot nut.

Every nut sits on the xy plane (bearing face at z = 0) with its thread axis along z.
Threads are not modelled: the threaded hole is a plain through-hole of the nominal
diameter. Parameters named ``*_ratio`` are fractions of the size parameter they name.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import trimesh

from stableplace.objects.parts import _shapes as sh

#: ISO nut chamfer: 30° from the bearing face, starting just inside the flats.
NUT_CHAMFER_DEG = 30.0
CHAMFER_START = 0.95


def _nut_chamfer_envelope(across_flats: float, corner_radius: float, z0: float, z1: float,
                          bottom: bool, top: bool) -> trimesh.Trimesh:
    """A body of revolution that, intersected with a prism, cuts the 30° nut chamfer."""
    face_radius = CHAMFER_START * across_flats / 2.0
    outer = corner_radius * 1.02
    return sh.chamfered_cylinder(outer, z0, z1,
                                 bottom_radius=face_radius if bottom else None,
                                 top_radius=face_radius if top else None,
                                 angle_deg=NUT_CHAMFER_DEG, sections=48)


def _chamfered_hex(across_flats: float, z0: float, z1: float, bottom: bool = True,
                   top: bool = True) -> trimesh.Trimesh:
    prism = sh.extrude(sh.hexagon(across_flats), z0, z1)
    envelope = _nut_chamfer_envelope(across_flats, sh.hex_corner_radius(across_flats),
                                     z0, z1, bottom, top)
    return sh.intersection(prism, envelope)


@sh.finished
def build_square_nut(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Square nut (DIN 557 / DIN 562).

    Params: ``width`` across flats (m); ``height_ratio`` height / width (DIN 562 thin
    nuts ≈ 0.4, DIN 557 ≈ 0.8); ``hole_ratio`` thread diameter / width; ``chamfered``
    1 for the DIN 557 30° chamfer on the top face, 0 for a plain block.
    """
    width = p["width"]
    height = p["height_ratio"] * width
    prism = sh.extrude(sh.rectangle(-width / 2, width / 2, -width / 2, width / 2), 0.0, height)
    if int(p["chamfered"]):
        envelope = _nut_chamfer_envelope(width, width / math.sqrt(2.0), 0.0, height,
                                         bottom=False, top=True)
        prism = sh.intersection(prism, envelope)
    return sh.difference(prism, sh.through_hole(p["hole_ratio"] * width / 2, 0.0, height))


@sh.finished
def build_hex_nut(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Hexagon nut (ISO 4032; thin jam nuts ISO 4035), chamfered on both faces.

    Params: ``across_flats`` (m); ``height_ratio`` height / across flats (ISO 4032 ≈ 0.8,
    jam nuts ≈ 0.5); ``hole_ratio`` thread diameter / across flats (≈ 0.6).
    """
    flats = p["across_flats"]
    height = p["height_ratio"] * flats
    body = _chamfered_hex(flats, 0.0, height)
    return sh.difference(body, sh.through_hole(p["hole_ratio"] * flats / 2, 0.0, height))


@sh.finished
def build_flange_nut(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Hexagon flange nut (ISO 4161): a hex with a wide conical washer face at the bottom.

    Params: ``across_flats`` (m); ``height_ratio`` total height / across flats;
    ``flange_ratio`` flange diameter / across flats; ``flange_thickness_ratio`` flange
    rim thickness / across flats; ``hole_ratio`` thread diameter / across flats.
    """
    flats = p["across_flats"]
    height = p["height_ratio"] * flats
    flange_radius = p["flange_ratio"] * flats / 2
    rim = p["flange_thickness_ratio"] * flats
    # The flange's top is a shallow cone rising into the hex, as on the real part.
    cone_top = rim + 0.5 * (flange_radius - flats / 2) * math.tan(math.radians(20.0))
    flange = sh.revolve([(0.0, 0.0), (flange_radius, 0.0), (flange_radius, rim),
                         (0.45 * flats, cone_top), (0.0, cone_top)], sections=40)
    hex_body = _chamfered_hex(flats, rim * 0.5, height, bottom=False, top=True)
    body = sh.union(flange, hex_body)
    return sh.difference(body, sh.through_hole(p["hole_ratio"] * flats / 2, 0.0, height))


@sh.finished
def build_castle_nut(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Slotted castle nut (DIN 935): a hex with a round crown cut by radial slots for a
    split pin.

    Params: ``across_flats`` (m); ``height_ratio`` total height / across flats;
    ``crown_ratio`` crown height / total height; ``slot_pairs`` number of slots / 2
    (opposite slots are one cut); ``slot_ratio`` slot width / thread diameter;
    ``hole_ratio`` thread diameter / across flats.
    """
    flats = p["across_flats"]
    height = p["height_ratio"] * flats
    crown_height = p["crown_ratio"] * height
    hex_top = height - crown_height
    hole_radius = p["hole_ratio"] * flats / 2
    crown_radius = 0.44 * flats
    hex_body = _chamfered_hex(flats, 0.0, hex_top + sh.OVERSHOOT, bottom=True, top=False)
    crown = sh.chamfered_cylinder(crown_radius, hex_top, height,
                                  top_radius=crown_radius * 0.93, sections=40)
    body = sh.union(hex_body, crown)
    slot_half = p["slot_ratio"] * hole_radius
    # Slots stop above the hex so the crown's teeth stay joined by a ring.
    slot_bottom = height - 0.8 * crown_height
    pairs = int(p["slot_pairs"])
    slots = [sh.rotated(sh.box(-flats, flats, -slot_half, slot_half, slot_bottom,
                               height + 1e-3), 180.0 * k / pairs, (0.0, 0.0, 1.0))
             for k in range(pairs)]
    return sh.difference(body, sh.through_hole(hole_radius, 0.0, height), *slots)


@sh.finished
def build_wing_nut(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Wing nut (DIN 315): a tapered round boss with two flat wings for finger turning.

    Params: ``thread_diameter`` (m); ``boss_ratio`` boss diameter / thread; ``span_ratio``
    wing tip-to-tip span / thread; ``wing_height_ratio`` overall height / thread;
    ``wing_thickness_ratio`` wing plate thickness / thread.
    """
    thread = p["thread_diameter"]
    boss_radius = p["boss_ratio"] * thread / 2
    boss_height = 1.1 * thread
    half_span = p["span_ratio"] * thread / 2
    height = p["wing_height_ratio"] * thread
    thickness = p["wing_thickness_ratio"] * thread
    boss = sh.frustum(boss_radius, 0.85 * boss_radius, 0.0, boss_height, sections=36)
    tip_radius = min(0.22 * height, 0.3 * (half_span - boss_radius * 0.5))
    wings = []
    for side in (1.0, -1.0):
        # The wing profile in the xz plane: rooted in the boss, rising to a round tip.
        root = sh.rectangle(0.0, side * boss_radius * 0.7, 0.05 * boss_height,
                            0.9 * boss_height)
        tip = sh.circle(tip_radius, (side * (half_span - tip_radius), height - tip_radius), 16)
        plate = sh.extrude(sh.hull(root, tip), -thickness / 2, thickness / 2)
        wings.append(sh.xy_to_xz(plate))
    body = sh.union(boss, *wings)
    # The hole runs the full height: a wing root may overhang the bore above the boss.
    return sh.difference(body, sh.through_hole(thread / 2, 0.0, height))


@sh.finished
def build_locknut(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Prevailing-torque lock nut with nylon insert (ISO 7040): a hex nut with a round,
    domed collar on top that holds the insert.

    Params: ``across_flats`` (m); ``hex_ratio`` hex height / across flats;
    ``crown_ratio`` collar height / across flats; ``hole_ratio`` thread diameter / flats.
    """
    flats = p["across_flats"]
    hex_height = p["hex_ratio"] * flats
    crown_height = p["crown_ratio"] * flats
    height = hex_height + crown_height
    crown_radius = 0.47 * flats
    fillet = min(0.5 * crown_height, 0.15 * flats)
    profile = [(0.0, hex_height - sh.OVERSHOOT), (crown_radius, hex_height - sh.OVERSHOOT),
               (crown_radius, height - fillet)]
    # A quarter-round fillet: the collar is rolled over the insert.
    for angle in (30.0, 60.0):
        a = math.radians(angle)
        profile.append((crown_radius - fillet + fillet * math.cos(a),
                        height - fillet + fillet * math.sin(a)))
    profile += [(crown_radius - fillet, height), (0.0, height)]
    crown = sh.revolve(profile, sections=40)
    hex_body = _chamfered_hex(flats, 0.0, hex_height, bottom=True, top=False)
    body = sh.union(hex_body, crown)
    return sh.difference(body, sh.through_hole(p["hole_ratio"] * flats / 2, 0.0, height))


@sh.finished
def build_t_nut(p: Mapping[str, float]) -> trimesh.Trimesh:
    """T-slot nut (DIN 508): a T-shaped block, wide foot under a narrow neck, with a
    threaded hole through both along z. The block's length runs along x.

    Params: ``thread_diameter`` (m); ``neck_ratio`` neck width / thread; ``foot_ratio``
    foot width / neck width; ``length_ratio`` length / foot width; ``foot_height_ratio``
    and ``neck_height_ratio`` heights / thread.
    """
    thread = p["thread_diameter"]
    neck = p["neck_ratio"] * thread
    foot = p["foot_ratio"] * neck
    length = p["length_ratio"] * foot
    foot_height = p["foot_height_ratio"] * thread
    height = foot_height + p["neck_height_ratio"] * thread
    profile = sh.polygon([(-foot / 2, 0.0), (foot / 2, 0.0), (foot / 2, foot_height),
                          (neck / 2, foot_height), (neck / 2, height), (-neck / 2, height),
                          (-neck / 2, foot_height), (-foot / 2, foot_height)])
    block = sh.extrude_yz_along_x(profile, -length / 2, length / 2)
    return sh.difference(block, sh.through_hole(thread / 2, 0.0, height))
