"""Pipe fittings: the hex nipple (straight standard fitting) and the socket elbow."""

from __future__ import annotations

from collections.abc import Mapping

import trimesh

from stableplace.objects.parts import _shapes as sh


@sh.finished
def build_standard_fitting(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Straight hex nipple (EN 10226 / ISO 49 type, plain or reducing): two threaded
    pipe ends joined by a hexagon for the spanner, bored straight through along z.

    Params: ``pipe_diameter`` first end's outside diameter (m); ``reducer_ratio`` second
    end's diameter / first; ``hex_ratio`` hex across flats / first end; ``hex_length_ratio``
    hex length / first end; ``end_length_ratio`` each end's length / its diameter;
    ``bore_ratio`` bore / the smaller end's diameter.
    """
    first = p["pipe_diameter"] / 2
    second = p["reducer_ratio"] * first
    flats = p["hex_ratio"] * 2 * first
    hex_length = p["hex_length_ratio"] * 2 * first
    first_length = p["end_length_ratio"] * 2 * first
    second_length = p["end_length_ratio"] * 2 * second
    hex_low, hex_high = first_length, first_length + hex_length
    top = hex_high + second_length
    lower = sh.chamfered_cylinder(first, 0.0, hex_low + sh.OVERSHOOT,
                                  bottom_radius=0.9 * first, sections=36)
    upper = sh.chamfered_cylinder(second, hex_high - sh.OVERSHOOT, top,
                                  top_radius=0.9 * second, sections=36)
    prism = sh.extrude(sh.hexagon(flats), hex_low, hex_high)
    envelope = sh.chamfered_cylinder(sh.hex_corner_radius(flats) * 1.02, hex_low, hex_high,
                                     bottom_radius=0.95 * flats / 2,
                                     top_radius=0.95 * flats / 2, angle_deg=30.0, sections=48)
    body = sh.union(lower, sh.intersection(prism, envelope), upper)
    bore = p["bore_ratio"] * min(first, second)
    return sh.difference(body, sh.through_hole(bore, 0.0, top, sections=36))


@sh.finished
def build_pipe_elbow(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Pipe elbow with socket ends: a bent tube of the given angle with a wider socket on
    each end. The bend lies in the xy plane about the z axis.

    Params: ``pipe_diameter`` tube outside diameter (m); ``wall_ratio`` wall / diameter;
    ``bend_ratio`` centre-line bend radius / diameter; ``angle_deg`` bend angle;
    ``socket_ratio`` socket length / diameter.
    """
    diameter = p["pipe_diameter"]
    outer = diameter / 2
    inner = outer - p["wall_ratio"] * diameter
    socket_outer = 1.18 * outer
    bend = p["bend_ratio"] * diameter
    angle = p["angle_deg"]
    socket_length = p["socket_ratio"] * diameter
    # Sockets reach a little into the bend so the union has no coplanar faces.
    lap = 0.02 * diameter
    solid = sh.union(sh.revolve(sh.circle(outer, (bend, 0.0), 24), 64, angle),
                     *_socket_pair(socket_outer, -socket_length, lap, bend, angle))
    channel = sh.union(sh.revolve(sh.circle(inner, (bend, 0.0), 24), 64, angle),
                       *_socket_pair(inner, -socket_length - sh.OVERSHOOT, lap, bend, angle))
    return sh.difference(solid, channel)


def _socket_pair(radius: float, start: float, stop: float, bend: float,
                 angle_deg: float) -> list[trimesh.Trimesh]:
    """Straight cylinders continuing both ends of a bend, from ``start`` to ``stop`` along
    the tube's own axis (negative = away from the bend).

    The revolved bend starts in the y = 0 plane heading along +y and turns
    counter-clockwise about z, so its exit heads along the tangent at ``angle_deg``.
    """
    entry = sh.translated(sh.z_to_y(sh.cylinder(radius, start, stop, sections=24)),
                          (bend, 0.0, 0.0))
    exit_straight = sh.translated(sh.z_to_y(sh.cylinder(radius, -stop, -start, sections=24)),
                                  (bend, 0.0, 0.0))
    return [entry, sh.rotated(exit_straight, angle_deg, (0.0, 0.0, 1.0))]
