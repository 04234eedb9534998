"""Training losses of the generator G (paper Eq. 3 and baselines) and the refiner R (Eq. 5).

Shapes: B clouds per batch, K generated rotations per cloud, M ground-truth rotations per cloud
(padded to a common M, with a boolean mask (B, M) marking the real ones), N points per cloud.
Rotations are (…, 3, 3) matrices, e.g. from :func:`stableplace.geometry.so3_torch.sixd_to_matrix`.

All Chamfer losses share :func:`chamfer_from_distances`; they differ only in the pairwise
distance between a generated and a ground-truth rotation.
"""

from __future__ import annotations

import torch

from stableplace.geometry.so3_torch import geodesic_polynomial, gravity_direction

# ----------------------------------------------------------------------------------------------
# Chamfer distance over sets of rotations
# ----------------------------------------------------------------------------------------------


def chamfer_from_distances(distances: torch.Tensor, gt_mask: torch.Tensor | None = None,
                           reduction: str = "mean") -> torch.Tensor:
    """Two-sided Chamfer distance from pairwise distances, the structure of paper Eq. (3).

    Args:
        distances: (B, K, M) distance of generated k to ground truth m; must be finite, also at
            padded m (pad with any valid rotation, e.g. the identity).
        gt_mask: (B, M) bool, True for real ground-truth entries; None means all are real.
        reduction: "mean" (over clouds, scalar), "sum" (scalar) or "none" (B,).

    Returns:
        per cloud  mean_k min_{m valid} d(k, m)  +  mean_{m valid} min_k d(k, m).

    The paper writes sums; means are used so that the loss scale does not depend on K or on
    the number of ground-truth rotations of an object (a constant factor per cloud, so the
    minimisers are the same). A cloud without any valid ground truth contributes 0.
    """
    if gt_mask is None:
        gt_mask = torch.ones(distances.shape[0], distances.shape[2], dtype=torch.bool,
                             device=distances.device)
    has_gt = gt_mask.any(dim=1)

    # Padded entries must never be the nearest ground truth of a generated rotation.
    to_valid_gt = distances.masked_fill(~gt_mask[:, None, :], float("inf"))
    generated_term = to_valid_gt.min(dim=2).values.mean(dim=1)
    generated_term = torch.where(has_gt, generated_term, torch.zeros_like(generated_term))

    nearest_generated = distances.min(dim=1).values
    nearest_generated = torch.where(gt_mask, nearest_generated, torch.zeros_like(nearest_generated))
    gt_term = nearest_generated.sum(dim=1) / gt_mask.sum(dim=1).clamp_min(1)

    return _reduce(generated_term + gt_term, reduction)


def _reduce(per_cloud: torch.Tensor, reduction: str) -> torch.Tensor:
    if reduction == "mean":
        return per_cloud.mean()
    if reduction == "sum":
        return per_cloud.sum()
    if reduction == "none":
        return per_cloud
    raise ValueError(f"unknown reduction {reduction!r}; use 'mean', 'sum' or 'none'")


def pairwise_relative_trace(rotations_gen: torch.Tensor,
                            rotations_gt: torch.Tensor) -> torch.Tensor:
    """tr(R_k R_mᵀ) for every pair, (B, K, 3, 3) × (B, M, 3, 3) → (B, K, M)."""
    return torch.einsum("bkij,bmij->bkm", rotations_gen, rotations_gt)


# ----------------------------------------------------------------------------------------------
# G_ours: geodesic Chamfer, Eq. (3)
# ----------------------------------------------------------------------------------------------


def chamfer_geodesic_loss(rotations_gen: torch.Tensor, rotations_gt: torch.Tensor,
                          gt_mask: torch.Tensor | None = None,
                          reduction: str = "mean") -> torch.Tensor:
    """L_geo of paper Eq. (3): Chamfer over SO(3) with the polynomial distance d̃ of Eq. (2).

    Args:
        rotations_gen: (B, K, 3, 3) generated rotations S_g.
        rotations_gt: (B, M, 3, 3) ground-truth rotations S_T (padded).
        gt_mask: (B, M) bool or None, see :func:`chamfer_from_distances`.
        reduction: "mean", "sum" or "none".

    Returns:
        mean over K of the nearest-ground-truth d̃ plus mean over valid M of the
        nearest-generated d̃ (the paper's sums divided by the set sizes), reduced over B.
        Zero exactly when the two sets coincide; d̃ has a finite gradient there.
    """
    distances = geodesic_polynomial(pairwise_relative_trace(rotations_gen, rotations_gt))
    return chamfer_from_distances(distances, gt_mask, reduction)


def matched_geodesic_loss(rotations_gen: torch.Tensor, rotations_gt: torch.Tensor,
                          reduction: str = "mean") -> torch.Tensor:
    """Eq. (3)'s d̃ averaged over a one-to-one assignment of generated to ground truth.

    The Chamfer of Eq. (3) is blind to how many outputs sit near each target: a few
    outputs on a rare type satisfy its ground-truth term as well as many do, so G may put
    most of its outputs on the easy observed type. Matching each generated rotation to its
    own ground-truth rotation (the assignment of least total d̃, found without gradient;
    the Earth Mover's distance between the two sets) asks G for the targets' proportions,
    which :func:`stableplace.dataset.samples.generator_sample` balances across types.

    Args:
        rotations_gen: (B, K, 3, 3); rotations_gt: (B, M, 3, 3), no padding.

    Returns:
        per cloud the mean d̃ over the min(K, M) matched pairs, reduced over B.
    """
    from scipy.optimize import linear_sum_assignment
    distances = geodesic_polynomial(pairwise_relative_trace(rotations_gen, rotations_gt))
    cost = distances.detach().cpu().numpy()
    per_cloud = []
    for b in range(len(cost)):
        rows, cols = linear_sum_assignment(cost[b])
        per_cloud.append(distances[b, torch.as_tensor(rows), torch.as_tensor(cols)].mean())
    return _reduce(torch.stack(per_cloud), reduction)


# ----------------------------------------------------------------------------------------------
# Baselines of the paper's tables
# ----------------------------------------------------------------------------------------------


def chamfer_euclidean_loss(rotations_gen: torch.Tensor, rotations_gt: torch.Tensor,
                           gt_mask: torch.Tensor | None = None, squared: bool = True,
                           reduction: str = "mean") -> torch.Tensor:
    """Baseline G_CD: the Chamfer of Eq. (3) with the Euclidean distance between rotation matrices.

    The distance is the Frobenius norm ‖R_k − R_m‖_F, squared by default as in the Chamfer
    distance of Fan et al. 2017 (smooth at zero; for rotations it equals 6 − 2·tr(R_k R_mᵀ) =
    4·(1 − cos θ)). ``squared=False`` takes the norm itself (gradient 0 at zero).

    Shapes as in :func:`chamfer_geodesic_loss`. The squared form is computed as
    |A|² + |B|² − 2⟨A, B⟩ in O(B·K·M) memory; the plain norm forms the (B, K, M, 3, 3)
    differences, because the square root of the expanded form would amplify its rounding
    (1e-16 → 1e-8) near zero.
    """
    if squared:
        cross = pairwise_relative_trace(rotations_gen, rotations_gt)
        norms_gen = rotations_gen.square().sum(dim=(-2, -1))
        norms_gt = rotations_gt.square().sum(dim=(-2, -1))
        distances = (norms_gen[:, :, None] + norms_gt[:, None, :] - 2.0 * cross).clamp_min(0.0)
    else:
        differences = rotations_gen[:, :, None] - rotations_gt[:, None, :]
        distances = torch.linalg.vector_norm(differences, dim=(-2, -1))
    return chamfer_from_distances(distances, gt_mask, reduction)


def chamfer_l2g_loss(rotations_gen: torch.Tensor, rotations_gt: torch.Tensor, points: torch.Tensor,
                     gt_mask: torch.Tensor | None = None, squared: bool = False,
                     reduction: str = "mean") -> torch.Tensor:
    """Baseline G_L2G (Cheng et al. 2021 style): Chamfer of distances between transformed clouds.

    The distance between R_k and R_m is how far the cloud moves between the two poses: with
    q_n = p_n − centroid (rotations act about the cloud's centroid, as the generator's do),

        d(k, m) = mean_n ‖R_k q_n − R_m q_n‖          (squared=False, default; metres)
        d(k, m) = mean_n ‖R_k q_n − R_m q_n‖²         (squared=True)

    Unlike Eq. (1) this weighs rotations by the object's extent, and symmetric objects see
    zero distance between symmetric poses.

    Args:
        rotations_gen: (B, K, 3, 3); rotations_gt: (B, M, 3, 3); points: (B, N, 3) input cloud;
        gt_mask: (B, M) bool or None; squared, reduction: see above.

    Cost: the squared form uses the cloud's second moment and is O(B·K·M); the plain form
    forms all (B, K, M, N) point distances, so keep K·M·N moderate with it.
    """
    centred = points - points.mean(dim=1, keepdim=True)
    if squared:
        distances = _mean_squared_cloud_distance(rotations_gen, rotations_gt, centred)
    else:
        distances = _mean_cloud_distance(rotations_gen, rotations_gt, centred)
    return chamfer_from_distances(distances, gt_mask, reduction)


def _mean_squared_cloud_distance(rotations_gen, rotations_gt, centred):
    """mean_n ‖(R_k − R_m) q_n‖², (B, K, M), from the second moment S = mean_n q_n q_nᵀ.

    It equals tr(R_k S R_kᵀ) + tr(R_m S R_mᵀ) − 2 tr(R_k S R_mᵀ).
    """
    moment = torch.einsum("bni,bnj->bij", centred, centred) / centred.shape[1]
    gen_moment = rotations_gen @ moment[:, None]
    gt_moment = rotations_gt @ moment[:, None]
    self_gen = (gen_moment * rotations_gen).sum(dim=(-2, -1))
    self_gt = (gt_moment * rotations_gt).sum(dim=(-2, -1))
    cross = torch.einsum("bkij,bmij->bkm", gen_moment, rotations_gt)
    return (self_gen[:, :, None] + self_gt[:, None, :] - 2.0 * cross).clamp_min(0.0)


def _mean_cloud_distance(rotations_gen, rotations_gt, centred):
    """mean_n ‖R_k q_n − R_m q_n‖ for every pair, (B, K, M)."""
    moved_gen = torch.einsum("bkij,bnj->bkni", rotations_gen, centred)
    moved_gt = torch.einsum("bmij,bnj->bmni", rotations_gt, centred)
    offsets = moved_gen[:, :, None] - moved_gt[:, None, :]
    # vector_norm's gradient at a zero offset is 0, so equal poses stay finite.
    return torch.linalg.vector_norm(offsets, dim=-1).mean(dim=-1)


def chamfer_yaw_invariant_loss(rotations_gen: torch.Tensor, rotations_gt: torch.Tensor,
                               gt_mask: torch.Tensor | None = None,
                               reduction: str = "mean") -> torch.Tensor:
    """Yaw-invariant variant: Chamfer with 1 − cos of the angle between gravity directions.

    d(k, m) = 1 − u_k·u_m with u = Rᵀ(0, 0, −1), the smooth surrogate of the yaw-invariant
    distance (docs/concepts.md): it ignores rotations about world z, which do not change the
    placement type, so the generator is not asked to match the arbitrary yaw of the drops.

    Shapes as in :func:`chamfer_geodesic_loss`.
    """
    gravity_gen = gravity_direction(rotations_gen)
    gravity_gt = gravity_direction(rotations_gt)
    distances = 1.0 - torch.einsum("bki,bmi->bkm", gravity_gen, gravity_gt)
    return chamfer_from_distances(distances, gt_mask, reduction)


# ----------------------------------------------------------------------------------------------
# Refiner R, Eq. (5)
# ----------------------------------------------------------------------------------------------


def refined_plane_vector(points: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
    """v_R = mean_i (p_i + v_i^d), paper Sec. III-B; (B, N, 3), (B, N, 3) → (B, 3).

    Each point votes for the plane vector through its predicted offset v_i^d = v_R − p_i.
    """
    return (points + offsets).mean(dim=-2)


def field_loss(points: torch.Tensor, offsets: torch.Tensor, plane_vector_gt: torch.Tensor,
               smooth_l1_beta: float = 1.0) -> torch.Tensor:
    """L_field of Eq. (5) per cloud, (B,): mean_i SmoothL1(v_GT − p_i, v_i^d).

    The Smooth L1 is summed over the three coordinates of each point (the loss of one vector)
    and averaged over points. ``smooth_l1_beta`` is torch's transition point, in the cloud's
    units: with the default 1.0 and clouds in metres the loss is quadratic for every realistic
    error; a value like 0.01 makes it L1 beyond 1 cm.
    """
    target = plane_vector_gt[:, None, :] - points
    per_coordinate = torch.nn.functional.smooth_l1_loss(offsets, target, reduction="none",
                                                        beta=smooth_l1_beta)
    return per_coordinate.sum(dim=-1).mean(dim=-1)


def variance_loss(points: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
    """L_var of Eq. (5) per cloud, (B,): mean_i ‖p_i + v_i^d − mean_j (p_j + v_j^d)‖².

    Pulls the per-point votes for v_R together.
    """
    votes = points + offsets
    return (votes - votes.mean(dim=-2, keepdim=True)).square().sum(dim=-1).mean(dim=-1)


def refine_loss(points: torch.Tensor, offsets: torch.Tensor, plane_vector_gt: torch.Tensor,
                alpha: float = 1.0, beta: float = 1.0, smooth_l1_beta: float = 1.0,
                reduction: str = "mean") -> torch.Tensor:
    """L_refine of paper Eq. (5) = α·L_field + β·L_var.

    Args:
        points: (B, N, 3) cloud P_g in the frame where ``plane_vector_gt`` is expressed.
        offsets: (B, N, 3) predicted per-point vectors v_i^d (meant to be v_R − p_i).
        plane_vector_gt: (B, 3) v_GT, e.g. from
            :func:`stableplace.geometry.planes.plane_vector_from_points` of the three contact
            points carried into this pose.
        alpha, beta: weights of the field and variance terms (paper's α, β).
        smooth_l1_beta: Smooth L1 transition point, see :func:`field_loss`.
        reduction: "mean", "sum" or "none" over the B clouds.

    Zero exactly when v_i^d = v_GT − p_i for all i.
    """
    per_cloud = (alpha * field_loss(points, offsets, plane_vector_gt, smooth_l1_beta)
                 + beta * variance_loss(points, offsets))
    return _reduce(per_cloud, reduction)
