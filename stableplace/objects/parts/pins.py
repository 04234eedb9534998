"""Pins and keys: dowel pin, taper pin, slotted spring pin, clevis pin, parallel key.

Pins lie along z from z = 0. Parameters named ``*_ratio`` are fractions of the diameter
(or, for the key, of the width) unless the docstring says otherwise.
"""

from __future__ import annotations

from collections.abc import Mapping

import trimesh

from stableplace.objects.parts import _shapes as sh


@sh.finished
def build_cylindrical_pin(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Parallel (dowel) pin (ISO 2338 / ISO 8734) with chamfered ends.

    Params: ``diameter`` (m); ``length_ratio`` length / diameter; ``chamfer_ratio``
    45° chamfer depth / diameter.
    """
    radius = p["diameter"] / 2
    length = p["length_ratio"] * p["diameter"]
    face = radius - p["chamfer_ratio"] * p["diameter"]
    return sh.chamfered_cylinder(radius, 0.0, length, bottom_radius=face, top_radius=face,
                                 sections=32)


@sh.finished
def build_taper_pin(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Taper pin (ISO 2339 type; real ones taper 1:50, here up to 1:8 so that the taper is
    a visible shape feature) with slightly domed ends.

    Params: ``diameter`` small-end diameter (m); ``length_ratio`` length / small
    diameter; ``taper`` diameter increase per unit length.
    """
    small = p["diameter"] / 2
    length = p["length_ratio"] * p["diameter"]
    large = small + p["taper"] * length / 2
    dome = 0.12 * p["diameter"]
    profile = [(0.0, -dome), (0.6 * small, -0.7 * dome), (small, 0.0), (large, length),
               (0.6 * large, length + 0.7 * dome), (0.0, length + dome)]
    return sh.revolve(profile, sections=32)


@sh.finished
def build_spring_pin(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Slotted spring (roll) pin (ISO 8752): a rolled tube with an axial slot and chamfered
    ends.

    Params: ``diameter`` outer diameter (m); ``length_ratio`` length / diameter;
    ``wall_ratio`` wall thickness / diameter; ``slot_ratio`` slot width / diameter.
    """
    diameter = p["diameter"]
    radius = diameter / 2
    length = p["length_ratio"] * diameter
    inner = radius - p["wall_ratio"] * diameter
    slot = p["slot_ratio"] * diameter
    section = (sh.circle(radius, sections=36) - sh.circle(inner, sections=36)
               - sh.rectangle(0.0, radius * 1.5, -slot / 2, slot / 2))
    sleeve = sh.extrude(section, 0.0, length)
    chamfer = 0.5 * (radius - inner)
    ends = sh.chamfered_cylinder(radius + sh.OVERSHOOT, 0.0, length,
                                 bottom_radius=radius - chamfer, top_radius=radius - chamfer,
                                 angle_deg=30.0, sections=36)
    return sh.intersection(sleeve, ends)


@sh.finished
def build_clevis_pin(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Clevis pin with head (ISO 2341 type B): a headed pin with a cross hole for a split
    pin near its tip.

    Params: ``diameter`` (m); ``length_ratio`` shank length / diameter; ``head_ratio``
    head diameter / diameter; ``head_height_ratio`` head height / diameter;
    ``cross_hole_ratio`` split-pin hole diameter / diameter.
    """
    diameter = p["diameter"]
    radius = diameter / 2
    length = p["length_ratio"] * diameter
    head_radius = p["head_ratio"] * radius
    head_top = length + p["head_height_ratio"] * diameter
    chamfer = 0.1 * diameter
    profile = [(0.0, 0.0), (radius - chamfer, 0.0), (radius, chamfer), (radius, length),
               (head_radius, length), (head_radius, head_top - chamfer),
               (head_radius - chamfer, head_top), (0.0, head_top)]
    body = sh.revolve(profile, sections=32)
    hole_radius = p["cross_hole_ratio"] * radius
    hole_z = max(0.9 * diameter, hole_radius + 2 * chamfer)
    cross = sh.translated(sh.z_to_x(sh.cylinder(hole_radius, -diameter, diameter, sections=16)),
                          (0.0, 0.0, hole_z))
    return sh.difference(body, cross)


@sh.finished
def build_key(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Parallel key (DIN 6885 / ISO 773): a rectangular bar along x, with round ends
    (form A), square ends (form B) or one of each (form C), long edges chamfered.

    Params: ``width`` (m); ``height_ratio`` height / width; ``length_ratio`` length /
    width; ``round_ends`` 0, 1 or 2 rounded ends.
    """
    width = p["width"]
    height = p["height_ratio"] * width
    length = p["length_ratio"] * width
    round_ends = int(p["round_ends"])
    half = length / 2
    if round_ends == 2:
        outline = sh.stadium(length, width, sections=32)
    elif round_ends == 1:
        outline = sh.hull(sh.rectangle(-half, 0.0, -width / 2, width / 2),
                          sh.circle(width / 2, (half - width / 2, 0.0), 32))
    else:
        outline = sh.rectangle(-half, half, -width / 2, width / 2)
    # Real keys have their edges broken; the outline is convex, so a hull of the outline
    # and its inset at the faces gives the chamfered bar in one step.
    edge = min(0.06 * width, 0.1 * height)
    inset = sh.inset(outline, edge)
    return sh.convex_loft([(inset, 0.0), (outline, edge), (outline, height - edge),
                           (inset, height)])
