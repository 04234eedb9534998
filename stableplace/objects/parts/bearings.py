"""Bearing units: the two-bolt flanged block bearing.

The mounting face is z = 0 and the shaft axis is z; the bolt holes lie on the x axis.
Parameters named ``*_ratio`` are fractions of the bore.
"""

from __future__ import annotations

from collections.abc import Mapping

import trimesh

from stableplace.objects.parts import _shapes as sh


@sh.finished
def build_flanged_block_bearing(p: Mapping[str, float]) -> trimesh.Trimesh:
    """Two-bolt flanged bearing unit (UCFL type): a rhombic cast flange with two bolt holes,
    a raised round housing boss, and the bearing insert whose wide inner ring stands out
    of the housing on both sides.

    Params: ``bore`` shaft diameter (m); ``housing_ratio`` boss diameter / bore;
    ``span_ratio`` bolt-hole spacing / bore; ``flange_ratio`` flange thickness / bore;
    ``boss_ratio`` boss height above the flange / bore; ``insert_ratio`` inner-ring width
    / bore.
    """
    bore = p["bore"]
    housing_radius = p["housing_ratio"] * bore / 2
    half_span = p["span_ratio"] * bore / 2
    flange = p["flange_ratio"] * bore
    boss_top = flange + p["boss_ratio"] * bore
    bolt_radius = 0.28 * bore
    ear_radius = bolt_radius + 0.3 * bore
    outline = sh.hull(sh.circle(housing_radius * 0.95, sections=40),
                      sh.circle(ear_radius, (half_span, 0.0), 24),
                      sh.circle(ear_radius, (-half_span, 0.0), 24))
    plate = sh.extrude(outline, 0.0, flange)
    # The housing's outside is a shallow dome over the spherical seat of the insert.
    boss = sh.revolve([(0.0, flange - sh.OVERSHOOT), (housing_radius, flange - sh.OVERSHOOT),
                       (housing_radius, flange + 0.4 * (boss_top - flange)),
                       (0.85 * housing_radius, boss_top), (0.0, boss_top)], sections=40)
    insert_radius = min(0.8 * bore, 0.8 * housing_radius)
    insert_width = max(p["insert_ratio"] * bore, 1.1 * boss_top)
    insert_mid = boss_top / 2
    insert = sh.cylinder(insert_radius, insert_mid - insert_width / 2,
                         insert_mid + insert_width / 2, sections=40)
    body = sh.union(plate, boss, insert)
    low, high = insert_mid - insert_width / 2, insert_mid + insert_width / 2
    cutters = [sh.through_hole(bore / 2, low, high, sections=40),
               sh.through_hole(bolt_radius, 0.0, flange, (half_span, 0.0), sections=20),
               sh.through_hole(bolt_radius, 0.0, flange, (-half_span, 0.0), sections=20)]
    return sh.difference(body, *cutters)
