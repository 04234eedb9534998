"""Tensor operations on G's and R's outputs: de-duplication, R's tilt limit, resting
on the table. Shapes: rotations (M, 3, 3), clouds (M, N, 3), plane vectors (M, 3)."""

from __future__ import annotations

import numpy as np
import torch


def gravity_directions(rotations: torch.Tensor) -> torch.Tensor:
    """u = Rᵀ·(0, 0, −1) of (M, 3, 3) rotations: what decides a placement's type."""
    return -rotations[..., 2, :]


def prune_orientations(rotations: torch.Tensor, min_deg: float, max_count: int) -> torch.Tensor:
    """Indices of at most ``max_count`` generated rotations without near-duplicates.

    A placement's type and stability do not change with a yaw (docs/concepts.md), and R and D see
    the same cloud up to a yaw, so two outputs with close gravity directions are refined and
    scored alike. Going through G's outputs in their order (they come from i.i.d. noises,
    so the order is random), an output is kept unless a kept one lies within ``min_deg``;
    the pass stops at ``max_count``. Unlike farthest point sampling this keeps G's density:
    its dense clusters at the object's types stay well represented and its sparse outliers
    do not crowd them out.
    """
    down = gravity_directions(rotations)
    close = (down @ down.T) > np.cos(np.deg2rad(min_deg))
    keep: list[int] = []
    taken = torch.zeros(len(down), dtype=torch.bool, device=down.device)
    for index in range(len(down)):
        if len(keep) == max_count:
            break
        if not taken[index]:
            keep.append(index)
            taken |= close[index]
    return torch.tensor(keep, dtype=torch.long, device=down.device)


def limit_correction(plane: torch.Tensor, turned: torch.Tensor, max_deg: float
                     ) -> torch.Tensor:
    """Replace R's plane by the lowest-point plane where it tilts G's output by > max_deg.

    R is trained to correct tilts of up to 15° (like G's errors). On thin parts (washers)
    the plane passes near the centroid, |v_R| is small and its direction unreliable: R's
    tilts then reach 40–60°, and those placements are almost never stable, so G's own
    orientation is kept for them.
    """
    cosine = -plane[:, 2] / torch.linalg.vector_norm(plane, dim=-1).clamp_min(1e-9)
    wild = cosine < np.cos(np.deg2rad(max_deg))
    if wild.any():
        plane = plane.clone()
        plane[wild] = lowest_point_plane(turned[wild])
    return plane


def lowest_point_plane(turned: torch.Tensor) -> torch.Tensor:
    """v of the horizontal plane through each cloud's lowest point: no tilt at all."""
    plane = torch.zeros(len(turned), 3, dtype=turned.dtype, device=turned.device)
    plane[:, 2] = turned[..., 2].min(dim=-1).values
    return plane


def rest_on_lowest_point(placed: torch.Tensor, translation: torch.Tensor
                         ) -> tuple[torch.Tensor, torch.Tensor]:
    """Shift aligned clouds (M, N, 3) vertically so their lowest point is on z = 0.

    Eq. (6) puts R's auxiliary plane on the table, but the plane's offset |v_R| is the
    least precise part of R's output (about 0.13 radius units on validation objects), so
    the aligned cloud may sink into the table or float above it. A rigid object can do
    neither: R decides the orientation, the lowest point decides the height. D is trained
    on clouds that rest on their lowest point, so this also keeps its input in distribution.
    """
    lift = -placed[..., 2].min(dim=-1).values
    placed = placed.clone()
    placed[..., 2] += lift[:, None]
    translation = translation.clone()
    translation[:, 2] += lift
    return placed, translation
