"""Rings and sleeves: shaft collar, bush, flat washer, external retaining ring (circlip).

All are centred on the z axis with one face on z = 0. ``bore`` is the shaft diameter they
fit; parameters named ``*_ratio`` are fractions of it unless the docstring says otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import trimesh

from stableplace.objects.parts import _shapes as sh


@sh.finished
def build_collar(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Set collar (DIN 705 A): a thick ring with a radial tapped hole for its set screw.

    Params: ``bore`` shaft diameter (m); ``outer_ratio`` outer diameter / bore;
    ``width_ratio`` axial width / outer diameter; ``screw_ratio`` set-screw diameter /
    outer diameter.
    """
    bore_radius = p["bore"] / 2
    outer_radius = p["outer_ratio"] * bore_radius
    width = p["width_ratio"] * 2 * outer_radius
    edge = 0.06 * (outer_radius - bore_radius)
    ring = sh.revolve([(bore_radius, 0.0), (outer_radius - edge, 0.0), (outer_radius, edge),
                       (outer_radius, width - edge), (outer_radius - edge, width),
                       (bore_radius, width)], sections=40)
    # The screw must leave material either side of it across the collar's width.
    screw_radius = min(p["screw_ratio"] * outer_radius, 0.32 * width)
    screw = sh.translated(sh.z_to_x(sh.cylinder(screw_radius, 0.0, outer_radius * 1.2,
                                                sections=16)), (0.0, 0.0, width / 2))
    return sh.difference(ring, screw)


@sh.finished
def build_bush(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Plain or flanged sleeve bush (ISO 4379 / DIN 1850): a tube, optionally with a collar
    flange at one end.

    Params: ``bore`` (m); ``wall_ratio`` wall thickness / bore; ``length_ratio`` length /
    bore; ``flanged`` 1 for a flange; ``flange_ratio`` flange diameter / outer diameter;
    ``flange_thickness_ratio`` flange thickness / length.
    """
    bore_radius = p["bore"] / 2
    outer_radius = bore_radius + p["wall_ratio"] * p["bore"]
    length = p["length_ratio"] * p["bore"]
    edge = 0.25 * (outer_radius - bore_radius)
    if int(p["flanged"]):
        flange_radius = p["flange_ratio"] * outer_radius
        flange_top = p["flange_thickness_ratio"] * length
        profile = [(bore_radius + edge, 0.0), (flange_radius, 0.0), (flange_radius, flange_top),
                   (outer_radius, flange_top), (outer_radius, length - edge),
                   (outer_radius - edge, length), (bore_radius, length), (bore_radius, edge)]
    else:
        profile = [(bore_radius + edge, 0.0), (outer_radius - edge, 0.0), (outer_radius, edge),
                   (outer_radius, length - edge), (outer_radius - edge, length),
                   (bore_radius, length), (bore_radius, edge)]
    return sh.revolve(profile, sections=40)


@sh.finished
def build_flat_washer(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Plain flat washer (ISO 7089 normal, ISO 7093 large series).

    Params: ``bore`` hole diameter (m); ``outer_ratio`` outer diameter / bore;
    ``thickness_ratio`` thickness / bore.
    """
    bore_radius = p["bore"] / 2
    outer_radius = p["outer_ratio"] * bore_radius
    return sh.tube(outer_radius, bore_radius, 0.0, p["thickness_ratio"] * p["bore"],
                   sections=40)


@sh.finished
def build_retaining_ring(p: Mapping[str, float]) -> trimesh.Trimesh:
    """External retaining ring (DIN 471 circlip): an open flat ring with two lugs at the
    gap, each with a hole for the pliers.

    Params: ``bore`` shaft diameter (m); ``band_ratio`` radial band width / bore;
    ``thickness_ratio`` thickness / bore; ``gap_deg`` opening angle of the gap.
    """
    inner = 0.46 * p["bore"]  # the ring grips the groove, slightly below shaft size
    band = p["band_ratio"] * p["bore"]
    outer = inner + band
    thickness = p["thickness_ratio"] * p["bore"]
    gap = math.radians(p["gap_deg"])
    lug_radius = 1.1 * band
    lug_centre = outer + 0.25 * band
    wedge_reach = 2.0 * outer
    wedge = sh.polygon([(0.0, 0.0),
                        (wedge_reach * math.cos(-gap / 2), wedge_reach * math.sin(-gap / 2)),
                        (wedge_reach * math.cos(gap / 2), wedge_reach * math.sin(gap / 2))])
    outline = sh.circle(outer, sections=48) - sh.circle(inner, sections=48) - wedge
    lug_angle = gap / 2 + lug_radius / lug_centre
    holes = []
    for side in (1.0, -1.0):
        centre = (lug_centre * math.cos(side * lug_angle), lug_centre * math.sin(side * lug_angle))
        outline = outline + sh.circle(lug_radius, centre, 20)
        holes.append(sh.circle(0.45 * lug_radius, centre, 12))
    for hole in holes:
        outline = outline - hole
    return sh.extrude(outline, 0.0, thickness)
