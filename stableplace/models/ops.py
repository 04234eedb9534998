"""PointNet++ point operations (Qi et al. 2017) in plain, batched, device-agnostic PyTorch.

The CUDA kernels of the original code (and of ``pointnet2_ops``) do not run on a CPU, so
these are written with tensor operations only: they run on any device, need no compilation
and loop in Python only over the ``npoint`` iterations of farthest point sampling. Every
fast op has a ``*_naive`` twin: plain Python loops, obviously correct and very slow, used
only by the tests to check the fast version.

Shapes are channel-last throughout: points are ``(B, N, 3)``, features ``(B, N, C)``.

Index outputs carry no gradient. :func:`group_points` and :func:`three_interpolate` are
differentiable with respect to the features (their backward is a scatter-add), but not with
respect to the indices or weights' provenance: like the original ``three_nn``, the
distances returned by :func:`three_nn` are constants for autograd.
"""

from __future__ import annotations

import math

import torch

#: Added to distances before inverting them, as in the original code, so that a fine point
#: lying exactly on a coarse point gets a huge but finite weight.
INVERSE_DISTANCE_EPS = 1e-8
#: Neighbours used by feature interpolation.
_NEIGHBOURS = 3


def _check_points(name: str, points: torch.Tensor) -> None:
    if points.dim() != 3 or points.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (B, N, 3), got {tuple(points.shape)}")


def pairwise_distance(queries: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Euclidean distances between every query and every point.

    Args:
        queries: (B, S, 3).
        points: (B, N, 3).

    Returns:
        (B, S, N) tensor, ``out[b, s, n] = |queries[b, s] - points[b, n]|``.
    """
    # Computed from coordinate differences, not as |a|² + |b|² - 2ab (cdist's default for
    # large inputs): the expansion loses precision exactly where it matters, for points near
    # the ball radius and fine points lying on coarse ones. The direct kernel is fused, so it
    # allocates only the (B, S, N) result.
    return torch.cdist(queries, points, compute_mode="donot_use_mm_for_euclid_dist")


def square_distances(queries: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Squared Euclidean distances, ``out[b, s, n] = |queries[b, s] - points[b, n]|²``:
    (B, S, 3), (B, N, 3) → (B, S, N).

    From coordinate differences, as :func:`pairwise_distance`, without its square root:
    three passes (one per coordinate) into one array, written in place."""
    coordinates = points.transpose(1, 2)[:, None]                 # (B, 1, 3, N)
    out = torch.sub(queries[..., :1], coordinates[..., 0, :]).square_()
    difference = torch.empty_like(out)
    for axis in (1, 2):
        torch.sub(queries[..., axis:axis + 1], coordinates[..., axis, :], out=difference)
        out.addcmul_(difference, difference)
    return out


def gather_points(points: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """Rows of ``points`` picked per batch item: (B, N, C) and (B, S) -> (B, S, C)."""
    expanded = index[:, :, None].expand(-1, -1, points.shape[-1])
    return torch.gather(points, 1, expanded)


def _start_indices(
    batch: int,
    count: int,
    device: torch.device,
    start_index: int | torch.Tensor | None,
    generator: torch.Generator | None,
) -> torch.Tensor:
    """(B,) long start indices of farthest point sampling, checked to lie in [0, count)."""
    if start_index is not None and generator is not None:
        raise ValueError("give start_index or generator, not both")
    if generator is not None:
        # Drawn on the generator's own device so that a CPU generator can seed a CUDA run.
        start = torch.randint(count, (batch,), generator=generator, device=generator.device)
    elif start_index is None:
        start = torch.zeros(batch, dtype=torch.long)
    else:
        start = torch.as_tensor(start_index, dtype=torch.long)
        if start.dim() == 0:
            start = start.expand(batch)
    start = start.to(device=device, dtype=torch.long)
    if start.shape != (batch,):
        raise ValueError(
            f"start_index must be an int or have shape ({batch},), got {tuple(start.shape)}"
        )
    if bool(((start < 0) | (start >= count)).any()):
        raise ValueError(f"start_index must lie in [0, {count})")
    return start


@torch.no_grad()
def farthest_point_sample(
    xyz: torch.Tensor,
    npoint: int,
    start_index: int | torch.Tensor | None = None,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Indices of ``npoint`` points picked greedily, each the farthest from those already picked.

    Args:
        xyz: (B, N, 3) points.
        npoint: how many to pick, 1 <= npoint <= N.
        start_index: first pick, an int for all batch items or a (B,) tensor; default 0,
            which makes the result deterministic.
        generator: if given (instead of ``start_index``), a random first pick per batch item
            is drawn from it.

    Returns:
        (B, npoint) long indices into N, all distinct. Of equally far candidates the lowest
        index wins (``argmax`` returns the first maximum).
    """
    _check_points("xyz", xyz)
    batch, count, _ = xyz.shape
    if not 1 <= npoint <= count:
        raise ValueError(f"npoint must lie in [1, {count}] for {count} points, got {npoint}")
    farthest = _start_indices(batch, count, xyz.device, start_index, generator)
    picked = torch.empty(batch, npoint, dtype=torch.long, device=xyz.device)
    batch_index = torch.arange(batch, device=xyz.device)
    # Coordinate-major copy: the per-step reduction then runs over a middle axis with
    # contiguous rows, three times faster on a CPU than summing (B, N, 3) over its last axis.
    coordinates = xyz.transpose(1, 2).contiguous()  # (B, 3, N)
    # Squared distance of every point to its nearest pick so far; picked points reach 0 and
    # are never picked again while an unpicked point lies at a positive distance.
    nearest = torch.full((batch, count), math.inf, dtype=xyz.dtype, device=xyz.device)
    # The steps write into buffers made once: a fresh (B, 3, N) array per step measured
    # 2.4 times slower for 128 clouds of 1280 points, most of it the allocation.
    offsets = torch.empty_like(coordinates)
    distances = torch.empty_like(nearest)
    for step in range(npoint):
        picked[:, step] = farthest
        centroid = xyz[batch_index, farthest]  # (B, 3)
        torch.sub(coordinates, centroid[:, :, None], out=offsets).square_()
        torch.sum(offsets, 1, out=distances)
        torch.minimum(nearest, distances, out=nearest)
        farthest = nearest.argmax(-1)
    return picked


def farthest_point_sample_naive(
    xyz: torch.Tensor, npoint: int, start_index: int | torch.Tensor | None = None
) -> torch.Tensor:
    """Loop version of :func:`farthest_point_sample` (tests only); float64 arithmetic."""
    batch = xyz.shape[0]
    starts = torch.as_tensor(0 if start_index is None else start_index).expand(batch).tolist()
    result = []
    for cloud, start in zip(xyz.tolist(), starts):
        nearest = [math.inf] * len(cloud)
        chosen = [start]
        for _ in range(npoint - 1):
            last = cloud[chosen[-1]]
            for j, point in enumerate(cloud):
                nearest[j] = min(nearest[j], _square_distance_naive(point, last))
            best = 0
            for j in range(len(cloud)):
                if nearest[j] > nearest[best]:
                    best = j
            chosen.append(best)
        result.append(chosen)
    return torch.tensor(result, dtype=torch.long)


def _square_distance_naive(a: list[float], b: list[float]) -> float:
    return (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2


@torch.no_grad()
def ball_query(
    radius: float, nsample: int, xyz: torch.Tensor, new_xyz: torch.Tensor
) -> torch.Tensor:
    """Up to ``nsample`` neighbours of each query point within ``radius``.

    Args:
        radius: ball radius; a point belongs if its squared distance is <= radius², as
            the original compares them.
        nsample: neighbours per query (K).
        xyz: (B, N, 3) points searched.
        new_xyz: (B, S, 3) query centres.

    Returns:
        (B, S, K) long indices into N: the first K points in index order that lie in the ball,
        padded with the first of them when fewer are found. When no point lies in the ball,
        all K slots hold the nearest point instead. (The original CUDA kernel leaves index 0
        there, an arbitrary point; the nearest one keeps the grouped offsets small. Inside
        :class:`SetAbstraction` this never happens: each centre is itself a point.)
    """
    _check_points("xyz", xyz)
    _check_points("new_xyz", new_xyz)
    if nsample < 1:
        raise ValueError(f"nsample must be positive, got {nsample}")
    count = xyz.shape[1]
    # Key of point n: n inside the ball, N + n outside, so the k smallest keys are the first
    # k inside points in index order (a key ≥ N marks a miss). Made in place in the squared
    # distance array, as floats (exact below 2N = 2²⁴ in float32), one batch item at a
    # time: an item's (S, N) array stays in the CPU's cache through the four passes over
    # it, where a batch's is written to memory and read back at each.
    order = torch.arange(count, dtype=xyz.dtype, device=xyz.device)
    if xyz.dtype in (torch.float16, torch.bfloat16):
        order = order.float()
    found = []
    for item in range(len(xyz)):
        keys = square_distances(new_xyz[item:item + 1], xyz[item:item + 1])
        keys = keys.gt_(radius * radius).to(order.dtype).mul_(count).add_(order)
        found.append(keys.topk(min(nsample, count), dim=-1, largest=False, sorted=True).values)
    found = torch.cat(found).long()
    if nsample > count:
        sentinels = found.new_full((*found.shape[:2], nsample - count), count)
        found = torch.cat([found, sentinels], dim=-1)
    hit = found < count  # a prefix of each row, since keys come sorted
    padded = torch.where(hit, found, found[..., :1])
    if bool(hit[..., 0].all()):   # no empty ball (always so for centres taken from xyz)
        return padded
    nearest = pairwise_distance(new_xyz, xyz).argmin(-1, keepdim=True)  # (B, S, 1)
    return torch.where(hit[..., :1], padded, nearest.expand_as(padded))


def ball_query_naive(
    radius: float, nsample: int, xyz: torch.Tensor, new_xyz: torch.Tensor
) -> torch.Tensor:
    """Loop version of :func:`ball_query` (tests only); float64 arithmetic."""
    result = []
    for cloud, centres in zip(xyz.tolist(), new_xyz.tolist()):
        rows = []
        for centre in centres:
            distances = [_square_distance_naive(point, centre) for point in cloud]
            found = [j for j, d in enumerate(distances) if d <= radius**2][:nsample]
            if not found:
                found = [distances.index(min(distances))]
            rows.append(found + [found[0]] * (nsample - len(found)))
        result.append(rows)
    return torch.tensor(result, dtype=torch.long)


def group_points(features: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Gather features of grouped neighbours: (B, N, C) and (B, S, K) -> (B, S, K, C)."""
    batch, groups, neighbours = idx.shape
    flat = gather_points(features, idx.reshape(batch, groups * neighbours))
    return flat.reshape(batch, groups, neighbours, features.shape[-1])


def group_points_naive(features: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Loop version of :func:`group_points` (tests only)."""
    batch, groups, neighbours = idx.shape
    out = features.new_empty(batch, groups, neighbours, features.shape[-1])
    for b in range(batch):
        for s in range(groups):
            for k in range(neighbours):
                out[b, s, k] = features[b, idx[b, s, k]]
    return out


@torch.no_grad()
def three_nn(unknown: torch.Tensor, known: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The three nearest known points of every unknown point.

    Args:
        unknown: (B, n, 3) points to interpolate at.
        known: (B, m, 3) points carrying features.

    Returns:
        ``(dist, idx)``, both (B, n, 3), nearest first: Euclidean (not squared) distances,
        as in the PyTorch ports of the original, and long indices into m. With m < 3 known
        points the missing neighbours repeat the nearest one (index and distance), so every
        row still holds three valid indices; for m == 1 interpolation then copies that
        point's features, for m == 2 the nearest one counts twice. Ties are broken in no
        particular order. No gradient flows through ``dist``.
    """
    _check_points("unknown", unknown)
    _check_points("known", known)
    distances = pairwise_distance(unknown, known)
    dist, idx = distances.topk(min(_NEIGHBOURS, known.shape[1]), dim=-1, largest=False, sorted=True)
    missing = _NEIGHBOURS - idx.shape[-1]
    if missing > 0:
        dist = torch.cat([dist, dist[..., :1].expand(-1, -1, missing)], dim=-1)
        idx = torch.cat([idx, idx[..., :1].expand(-1, -1, missing)], dim=-1)
    return dist, idx


def three_nn_naive(unknown: torch.Tensor, known: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Loop version of :func:`three_nn` (tests only); ties go to the lower index."""
    all_dist, all_idx = [], []
    for targets, sources in zip(unknown.tolist(), known.tolist()):
        dist_rows, idx_rows = [], []
        for target in targets:
            ranked = sorted(
                (_square_distance_naive(source, target), j) for j, source in enumerate(sources)
            )
            ranked = (ranked + [ranked[0]] * _NEIGHBOURS)[:_NEIGHBOURS]
            dist_rows.append([math.sqrt(d) for d, _ in ranked])
            idx_rows.append([j for _, j in ranked])
        all_dist.append(dist_rows)
        all_idx.append(idx_rows)
    return torch.tensor(all_dist, dtype=unknown.dtype), torch.tensor(all_idx, dtype=torch.long)


def inverse_distance_weights(dist: torch.Tensor) -> torch.Tensor:
    """Interpolation weights from :func:`three_nn` distances: (B, n, 3) -> (B, n, 3), rows sum to 1.

    ``w_i = (1 / (d_i + eps)) / sum_j (1 / (d_j + eps))`` with eps = 1e-8.
    """
    reciprocal = 1.0 / (dist + INVERSE_DISTANCE_EPS)
    return reciprocal / reciprocal.sum(-1, keepdim=True)


def three_interpolate(
    features: torch.Tensor, idx: torch.Tensor, weight: torch.Tensor
) -> torch.Tensor:
    """Weighted sum of three known points' features.

    Args:
        features: (B, m, C) features of the known points.
        idx: (B, n, 3) long indices into m, from :func:`three_nn`.
        weight: (B, n, 3) weights, normally from :func:`inverse_distance_weights`.

    Returns:
        (B, n, C), ``out[b, i] = sum_k weight[b, i, k] * features[b, idx[b, i, k]]``.
    """
    neighbours = group_points(features, idx)  # (B, n, 3, C)
    return (neighbours * weight[..., None]).sum(dim=2)


def three_interpolate_naive(
    features: torch.Tensor, idx: torch.Tensor, weight: torch.Tensor
) -> torch.Tensor:
    """Loop version of :func:`three_interpolate` (tests only)."""
    batch, count, neighbours = idx.shape
    out = features.new_zeros(batch, count, features.shape[-1])
    for b in range(batch):
        for i in range(count):
            for k in range(neighbours):
                out[b, i] += weight[b, i, k] * features[b, idx[b, i, k]]
    return out
