"""Auxiliary planes of the placement refiner, paper Sec. III-B, Eq. (4) and (6), in torch.

A plane not through the origin is stored as one vector v: the plane is {x : x·v = |v|²}
(Eq. 4, a·x + b·y + c·z = a² + b² + c² with v = (a, b, c)). v is the plane's point nearest to
the origin: its direction is the plane's normal pointing away from the origin, its length the
plane's distance to the origin. The origin of the cloud's frame must therefore lie off the
plane, on the object's side; with the cloud centred on its centroid, as the refiner sees it,
that holds for any plane the object rests on.
"""

from __future__ import annotations

import torch

from stableplace.geometry.so3_torch import shortest_arc_rotation

_EPS = 1e-12


def plane_vector_from_points(point_1: torch.Tensor, point_2: torch.Tensor,
                             point_3: torch.Tensor) -> torch.Tensor:
    """v = n·d of the plane {x : x·n = d, d ≥ 0} through three points, Eq. (4); shape (..., 3).

    Args:
        point_1, point_2, point_3: (..., 3) points, broadcasting; non-collinear.

    Returns:
        (..., 3) v with x·v = |v|² for every x on the plane. This is v_GT of the refiner when
        the three contact points are given in the cloud's frame (docs/learning.md).

    v = n nᵀ p_1 with n the unit normal; the sign of n cancels, so d ≥ 0 holds without a flip.

    Degenerate cases:

    * plane through the origin (d ≈ 0): v is tiny (|v| = d) and continuous in the points, but
      its direction, and so the plane it stands for, is lost. Nothing is clamped; the caller
      must keep the origin off the plane (e.g. the cloud's centroid inside the object).
    * collinear points: the normal is undefined; the normalisation's epsilon (1e-12) makes
      n ≈ 0 and so v ≈ 0 rather than NaN.
    """
    normal = torch.linalg.cross(point_2 - point_1, point_3 - point_1, dim=-1)
    normal = torch.nn.functional.normalize(normal, dim=-1, eps=_EPS)
    offset = (normal * point_1).sum(dim=-1, keepdim=True)
    return normal * offset


def height_above_plane(points: torch.Tensor, plane_vector: torch.Tensor) -> torch.Tensor:
    """Signed height (..., N) of points above the plane v, positive on the origin's side.

    |v| − x·v̂, the distance the point keeps from the plane once the plane is the table.
    """
    length = torch.linalg.vector_norm(plane_vector, dim=-1, keepdim=True)
    unit = plane_vector / length.clamp_min(_EPS)
    return length - (points * unit[..., None, :]).sum(dim=-1)


def align_plane_to_table(points: torch.Tensor, plane_vector: torch.Tensor
                         ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Move a cloud so that its auxiliary plane becomes the table z = 0, paper Eq. (6).

    P_o = R·(P_r − v_R), with R the shortest-arc rotation taking v_R's direction to −z (world
    down): the plane's point nearest the origin, v_R, goes to the world origin and the
    plane's normal to −z, so the plane becomes z = 0. The origin's side of the plane (where
    x·v̂ < |v|, the object's side) ends up in z > 0; a point's new z is |v| − x·v̂.

    Args:
        points: (..., N, 3) cloud P_r.
        plane_vector: (..., 3) v_R, e.g. from :func:`stableplace.models.losses.refined_plane_vector`
            or :func:`plane_vector_from_points`; must not be ~0 (see there).

    Returns:
        aligned: (..., N, 3) P_o;
        rotation: (..., 3, 3) R;
        translation: (..., 3) t = −R·v_R, so that P_o = P_r Rᵀ + t (the rigid transform
        x ↦ R x + t, which callers compose with the placement's pose).
    """
    down = torch.zeros_like(plane_vector)
    down[..., 2] = -1.0
    rotation = shortest_arc_rotation(plane_vector, down)
    translation = -(rotation @ plane_vector[..., None])[..., 0]
    aligned = points @ rotation.transpose(-1, -2) + translation[..., None, :]
    return aligned, rotation, translation
