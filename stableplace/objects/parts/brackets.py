"""Formed sheet and plate parts: the two-hole pipe clamp and the angle bracket."""

from __future__ import annotations

from collections.abc import Mapping

import trimesh

from stableplace.objects.parts import _shapes as sh


@sh.finished
def build_clamp(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Two-hole pipe clamp (saddle / omega strap): a half ring over the pipe, straight legs
    down to the mounting surface and a bolt tab with a hole on each side.

    The profile is drawn in xy (pipe axis along z, mounting surface at y = -leg height)
    and extruded over the strap width.

    Params: ``pipe_diameter`` (m); ``thickness_ratio`` strap thickness / pipe diameter;
    ``width_ratio`` strap width / pipe diameter; ``tab_ratio`` tab length / pipe
    diameter; ``leg_ratio`` leg height / pipe radius; ``hole_ratio`` bolt hole diameter
    / the smaller of tab length and strap width.
    """
    inner = p["pipe_diameter"] / 2
    thickness = p["thickness_ratio"] * p["pipe_diameter"]
    outer = inner + thickness
    width = p["width_ratio"] * p["pipe_diameter"]
    tab = p["tab_ratio"] * p["pipe_diameter"]
    foot = -p["leg_ratio"] * inner
    arch = (sh.circle(outer, sections=48) - sh.circle(inner, sections=48)
            - sh.rectangle(-2 * outer, 2 * outer, -2 * outer, 0.0))
    profile = arch
    for side in (1.0, -1.0):
        leg = sh.rectangle(*sorted((side * inner, side * outer)), foot, 1e-4)
        flat = sh.rectangle(*sorted((side * inner, side * (outer + tab))), foot,
                            foot + thickness)
        profile = profile + leg + flat
    strap = sh.extrude(profile, 0.0, width)
    hole_radius = 0.5 * p["hole_ratio"] * min(tab, width)
    holes = [sh.translated(sh.z_to_y(sh.cylinder(hole_radius, -sh.OVERSHOOT,
                                                 thickness + sh.OVERSHOOT, sections=20)),
                           (side * (outer + tab / 2), foot, width / 2))
             for side in (1.0, -1.0)]
    return sh.difference(strap, *holes)


@sh.finished
def build_angle_bracket(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Angle bracket: an L of plate with bolt holes in both legs and an optional
    triangular stiffening gusset in the corner.

    The horizontal leg lies on z = 0 along +x, the vertical leg stands at x = 0 along
    +z; the width runs along y.

    Params: ``leg`` horizontal leg length (m); ``leg_ratio`` vertical / horizontal leg;
    ``width_ratio`` width / leg; ``thickness_ratio`` plate thickness / leg;
    ``holes`` holes per leg (1 or 2); ``gusset`` 1 for a gusset.
    """
    leg_x = p["leg"]
    leg_z = p["leg_ratio"] * leg_x
    width = p["width_ratio"] * leg_x
    thickness = p["thickness_ratio"] * leg_x
    holes = int(p["holes"])
    horizontal = sh.box(0.0, leg_x, 0.0, width, 0.0, thickness)
    vertical = sh.box(0.0, thickness, 0.0, width, 0.0, leg_z)
    parts = [horizontal, vertical]
    if int(p["gusset"]):
        # The gusset stops short of the holes (they sit beyond 0.4 of each free leg).
        reach_x = thickness + 0.35 * (leg_x - thickness)
        reach_z = thickness + 0.35 * (leg_z - thickness)
        triangle = sh.polygon([(0.0, 0.0), (reach_x, 0.0), (0.0, reach_z)])
        gusset = sh.xy_to_xz(sh.extrude(triangle, -thickness / 2, thickness / 2))
        parts.append(sh.translated(gusset, (0.0, width / 2, 0.0)))
    body = sh.union(*parts)
    hole_ys = [width / 2] if holes == 1 else [width / 4, 3 * width / 4]
    free_x, free_z = leg_x - thickness, leg_z - thickness
    radius = min(0.18 * min(free_x, free_z), 0.35 * width / (2 * holes))
    cutters = []
    for y in hole_ys:
        cutters.append(sh.through_hole(radius, 0.0, thickness,
                                       (thickness + 0.6 * free_x, y), sections=20))
        cutters.append(sh.translated(
            sh.z_to_x(sh.cylinder(radius, -sh.OVERSHOOT, thickness + sh.OVERSHOOT, sections=20)),
            (0.0, y, thickness + 0.6 * free_z)))
    return sh.difference(body, *cutters)
