"""Power-transmission parts: spur gear, V-belt pulley, rigid sleeve coupling.

All turn about the z axis and start at z = 0.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import trimesh

from stableplace.objects.parts import _shapes as sh


def _gear_outline(module: float, teeth: int):
    """Spur-gear outline with straight-flanked teeth standing in for involutes.

    Standard proportions: addendum 1 module, dedendum 1.25 modules, tooth thickness half
    the circular pitch on the pitch circle.
    """
    pitch_radius = module * teeth / 2
    tip_radius = pitch_radius + module
    root_radius = pitch_radius - 1.25 * module
    half_pitch = math.pi / teeth
    # Angular half-widths of a tooth at the root, pitch and tip circles.
    widths = ((root_radius, 0.62 * half_pitch), (pitch_radius, 0.5 * half_pitch),
              (tip_radius, 0.28 * half_pitch))
    points = []
    for k in range(teeth):
        centre = 2.0 * half_pitch * k
        flank = [(r, centre - w) for r, w in widths] + [(r, centre + w) for r, w in widths[::-1]]
        points += flank
        points.append((root_radius, centre + half_pitch))  # bottom of the gap
    polar = np.asarray(points)
    return sh.polygon(np.column_stack([polar[:, 0] * np.cos(polar[:, 1]),
                                       polar[:, 0] * np.sin(polar[:, 1])]))


@sh.finished
def build_spur_gear(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Spur gear with a bore and an optional hub boss on one face.

    Params: ``module`` (m); ``teeth`` tooth count; ``face_ratio`` face width / module;
    ``bore_ratio`` bore diameter / root diameter; ``hub`` 1 for a hub boss.
    """
    module = p["module"]
    teeth = int(p["teeth"])
    face = p["face_ratio"] * module
    root_radius = module * teeth / 2 - 1.25 * module
    bore_radius = p["bore_ratio"] * root_radius
    body = sh.extrude(_gear_outline(module, teeth), 0.0, face)
    top = face
    if int(p["hub"]):
        hub_radius = min(max(1.8 * bore_radius, bore_radius + 2 * module), 0.8 * root_radius)
        top = face + 0.6 * face
        body = sh.union(body, sh.cylinder(hub_radius, face - sh.OVERSHOOT, top, sections=32))
    return sh.difference(body, sh.through_hole(bore_radius, 0.0, top, sections=32))


@sh.finished
def build_v_pulley(p: Mapping[str, float]) -> trimesh.Trimesh:
    """V-belt pulley: a rim with one or more 38° belt grooves, a thin web and a hub that
    stands out on one side, bored for the shaft.

    Params: ``diameter`` outside diameter (m); ``grooves`` groove count; ``groove_ratio``
    groove depth / outside radius; ``bore_ratio`` bore / outside diameter;
    ``hub_ratio`` hub extension beyond the rim / rim width.
    """
    radius = p["diameter"] / 2
    depth = p["groove_ratio"] * radius
    grooves = int(p["grooves"])
    bottom = 0.25 * depth
    top = bottom + 2.0 * depth * math.tan(math.radians(19.0))
    pitch = 1.25 * top
    margin = 0.6 * top  # the rim's land outside the outer grooves
    width = 2 * margin + (grooves - 1) * pitch + top
    rim_inner = radius - depth - 0.08 * radius
    bore_radius = p["bore_ratio"] * radius
    hub_radius = min(max(1.9 * bore_radius, bore_radius + 0.1 * radius), 0.85 * rim_inner)
    hub_low = -p["hub_ratio"] * width
    web = 0.3 * width
    web_low, web_high = (width - web) / 2, (width + web) / 2
    profile = [(bore_radius, hub_low), (hub_radius, hub_low), (hub_radius, web_low),
               (rim_inner, web_low), (rim_inner, 0.0), (radius, 0.0)]
    for k in range(grooves):
        start = margin + k * pitch
        flare = (top - bottom) / 2
        profile += [(radius, start), (radius - depth, start + flare),
                    (radius - depth, start + flare + bottom), (radius, start + top)]
    profile += [(radius, width), (rim_inner, width), (rim_inner, web_high),
                (hub_radius, web_high), (hub_radius, width), (bore_radius, width)]
    return sh.revolve(profile, sections=48)


@sh.finished
def build_shaft_coupling(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Rigid sleeve coupling: a tube joining two shafts (the second bore may be smaller),
    with one radial set-screw hole over each shaft.

    Params: ``bore`` first shaft diameter (m); ``outer_ratio`` outer diameter / bore;
    ``length_ratio`` length / outer diameter; ``step_ratio`` second bore / first bore.
    """
    bore_radius = p["bore"] / 2
    outer_radius = p["outer_ratio"] * bore_radius
    length = p["length_ratio"] * 2 * outer_radius
    second_radius = p["step_ratio"] * bore_radius
    edge = 0.08 * (outer_radius - bore_radius)
    body = sh.revolve([(second_radius, 0.0), (outer_radius - edge, 0.0), (outer_radius, edge),
                       (outer_radius, length - edge), (outer_radius - edge, length),
                       (bore_radius, length), (bore_radius, length / 2),
                       (second_radius, length / 2)], sections=40)
    screw_radius = min(0.18 * outer_radius, 0.12 * length)
    screws = [sh.translated(sh.z_to_x(sh.cylinder(screw_radius, 0.0, 1.2 * outer_radius,
                                                  sections=16)), (0.0, 0.0, z))
              for z in (0.25 * length, 0.75 * length)]
    return sh.difference(body, *screws)
