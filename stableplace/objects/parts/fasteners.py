"""Headed fasteners and spacers: rivet, tapping screw, hex bolt, thumb screw, eye bolt,
hex standoff.

Shanks run along z from z = 0 (the tip) up to the head. Threads are not modelled: a
threaded shank is a plain cylinder of the nominal diameter. Parameters named ``*_ratio``
are fractions of the diameter parameter unless the docstring says otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import trimesh

from stableplace.objects.parts import _shapes as sh


@sh.finished
def build_conventional_rivet(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Solid round-head (snap-head) rivet (DIN 660 / ISO 1051).

    Params: ``shank_diameter`` (m); ``length_ratio`` shank length / diameter;
    ``head_ratio`` head diameter / shank diameter (≈ 1.75); ``head_height_ratio`` head
    height / shank diameter (≈ 0.6).
    """
    diameter = p["shank_diameter"]
    radius = diameter / 2
    length = p["length_ratio"] * diameter
    head_radius = p["head_ratio"] * radius
    head_height = p["head_height_ratio"] * diameter
    # The tail end is slightly chamfered so it enters the hole, as delivered.
    chamfer = 0.1 * diameter
    profile = [(0.0, 0.0), (radius - chamfer, 0.0), (radius, chamfer), (radius, length)]
    profile += sh.spherical_cap_points(head_radius, head_height, length, count=8)
    return sh.revolve(profile, sections=32)


@sh.finished
def build_tapping_screw(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Self-tapping screw (ISO 7049 pan head / ISO 7050 countersunk) with a cross recess
    and a conical point.

    Params: ``diameter`` nominal thread diameter (m); ``length_ratio`` shank length /
    diameter; ``head_ratio`` head diameter / diameter (≈ 2); ``countersunk`` 0 for a pan
    head, 1 for a 90° countersunk head.
    """
    diameter = p["diameter"]
    radius = diameter / 2
    length = p["length_ratio"] * diameter
    head_radius = p["head_ratio"] * radius
    point_length = 1.1 * diameter
    tip_radius = 0.12 * diameter
    profile = [(0.0, 0.0), (tip_radius, 0.0), (radius, point_length), (radius, length)]
    if int(p["countersunk"]):
        head_height = head_radius - radius  # a 90° cone
        profile += [(head_radius, length + head_height), (0.0, length + head_height)]
    else:
        head_height = 0.7 * diameter
        profile += [(head_radius, length), (head_radius, length + 0.55 * head_height),
                    (0.85 * head_radius, length + 0.9 * head_height),
                    (0.6 * head_radius, length + head_height), (0.0, length + head_height)]
    body = sh.revolve(profile, sections=32)
    top = length + head_height
    depth = 0.55 * head_height
    arm = 0.55 * head_radius
    width = 0.16 * head_radius * 2
    recess = [sh.box(-arm, arm, -width / 2, width / 2, top - depth, top + 1e-3),
              sh.box(-width / 2, width / 2, -arm, arm, top - depth, top + 1e-3)]
    return sh.difference(body, *recess)


@sh.finished
def build_hex_bolt(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Hexagon head bolt / set screw (ISO 4014 / 4017), head chamfered on top.

    Params: ``diameter`` thread diameter (m); ``length_ratio`` shank length / diameter;
    ``head_ratio`` head across flats / diameter (≈ 1.6); ``head_height_ratio`` head
    height / diameter (≈ 0.65).
    """
    diameter = p["diameter"]
    length = p["length_ratio"] * diameter
    flats = p["head_ratio"] * diameter
    head_top = length + p["head_height_ratio"] * diameter
    shank = sh.chamfered_cylinder(diameter / 2, 0.0, length + sh.OVERSHOOT,
                                  bottom_radius=0.4 * diameter, sections=32)
    prism = sh.extrude(sh.hexagon(flats), length, head_top)
    chamfer = sh.chamfered_cylinder(sh.hex_corner_radius(flats) * 1.02, length, head_top,
                                    top_radius=0.95 * flats / 2, angle_deg=30.0, sections=48)
    return sh.union(shank, sh.intersection(prism, chamfer))


@sh.finished
def build_thumb_screw(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Knurled thumb screw (DIN 464): a tall fluted round head on a collar and a shank.

    Params: ``diameter`` thread diameter (m); ``length_ratio`` shank length / diameter;
    ``head_ratio`` head diameter / diameter; ``head_height_ratio`` head height /
    diameter; ``flutes`` number of grip flutes cut round the head.
    """
    diameter = p["diameter"]
    length = p["length_ratio"] * diameter
    head_radius = p["head_ratio"] * diameter / 2
    head_height = p["head_height_ratio"] * diameter
    collar_radius = 0.7 * diameter
    collar_top = length + 0.5 * diameter
    flutes = int(p["flutes"])
    # The knurl is modelled as a ring of shallow round flutes: it is what makes the head
    # roll differently from a plain cylinder.
    flute_radius = min(0.12 * head_radius, 0.8 * math.pi * head_radius / flutes)
    outline = sh.circle(head_radius, sections=48)
    for k in range(flutes):
        angle = 2.0 * math.pi * k / flutes
        outline = outline - sh.circle(flute_radius, (head_radius * math.cos(angle),
                                                     head_radius * math.sin(angle)), 10)
    head = sh.extrude(outline, collar_top - sh.OVERSHOOT, collar_top + head_height)
    shank = sh.chamfered_cylinder(diameter / 2, 0.0, length + sh.OVERSHOOT,
                                  bottom_radius=0.4 * diameter, sections=32)
    collar = sh.cylinder(collar_radius, length, collar_top, sections=32)
    return sh.union(shank, collar, head)


@sh.finished
def build_eye_bolt(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Lifting eye bolt (DIN 580 style): a round ring standing on a collar over a shank.
    The ring lies in the xz plane.

    Params: ``diameter`` thread diameter (m); ``length_ratio`` shank length / diameter;
    ``eye_ratio`` inner eye diameter / diameter; ``section_ratio`` ring bar diameter /
    diameter.
    """
    diameter = p["diameter"]
    length = p["length_ratio"] * diameter
    bar_radius = p["section_ratio"] * diameter / 2
    ring_radius = p["eye_ratio"] * diameter / 2 + bar_radius  # to the bar's centre line
    collar_radius = max(1.0 * diameter, 1.2 * bar_radius)
    collar_top = length + 0.45 * diameter
    # The ring's foot sinks half a bar radius into the collar, not through it.
    ring_centre = collar_top + ring_radius + 0.5 * bar_radius
    ring = sh.xy_to_xz(sh.revolve(sh.circle(bar_radius, (ring_radius, 0.0), 14), sections=32))
    ring = sh.translated(ring, (0.0, 0.0, ring_centre))
    collar = sh.frustum(collar_radius, 0.8 * collar_radius, length, collar_top, sections=32)
    shank = sh.chamfered_cylinder(diameter / 2, 0.0, length + sh.OVERSHOOT,
                                  bottom_radius=0.4 * diameter, sections=32)
    return sh.union(shank, collar, ring)


@sh.finished
def build_hex_standoff(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Hexagon standoff / spacer for circuit boards: female-female with a through tapped
    hole, or male-female with a threaded stud on top and a blind hole below.

    Params: ``across_flats`` (m); ``length_ratio`` body length / across flats;
    ``hole_ratio`` thread diameter / across flats; ``male`` 1 for a stud end.
    """
    flats = p["across_flats"]
    length = p["length_ratio"] * flats
    hole_radius = p["hole_ratio"] * flats / 2
    body = sh.extrude(sh.hexagon(flats), 0.0, length)
    if not int(p["male"]):
        return sh.difference(body, sh.through_hole(hole_radius, 0.0, length))
    stud_length = max(1.2 * hole_radius * 2, 0.3 * length)
    stud = sh.cylinder(hole_radius * 0.98, length - sh.OVERSHOOT, length + stud_length)
    blind = sh.cylinder(hole_radius, -sh.OVERSHOOT, 0.6 * length)
    return sh.difference(sh.union(body, stud), blind)
