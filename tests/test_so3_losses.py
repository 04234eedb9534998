"""Torch SO(3) operations, the Eq. (2) polynomial, the planes of Eq. (4)/(6) and the losses."""

import math

import numpy as np
import pytest
import torch

from stableplace.geometry.planes import (align_plane_to_table, height_above_plane,
                                         plane_vector_from_points)
from stableplace.geometry.rotations import (random_rotations, rotation_about_z,
                                            shortest_arc as shortest_arc_numpy)
from stableplace.geometry.so3_torch import (GEODESIC_POLY_COEFFS, GEODESIC_POLY_MAX_ERROR,
                                            fit_geodesic_polynomial, geodesic_distance,
                                            geodesic_polynomial, geodesic_polynomial_max_error,
                                            gravity_direction, matrix_to_sixd, relative_trace,
                                            shortest_arc_rotation, sixd_to_matrix,
                                            yaw_invariant_cosine_distance, yaw_invariant_distance)
from stableplace.models.losses import (chamfer_euclidean_loss, chamfer_geodesic_loss,
                                       chamfer_l2g_loss, chamfer_yaw_invariant_loss,
                                       matched_geodesic_loss, refine_loss,
                                       refined_plane_vector)

DOUBLE = torch.float64


def random_rotation_tensor(count: int, seed: int = 0) -> torch.Tensor:
    return torch.from_numpy(random_rotations(count, np.random.default_rng(seed)))


def turn_about_z(angle: float) -> torch.Tensor:
    return torch.from_numpy(rotation_about_z(angle))


# ---------------------------------------------------------------------------------- 6D


def test_sixd_round_trip_and_orthonormality():
    sixd = torch.randn(4, 5, 6, dtype=DOUBLE, generator=torch.Generator().manual_seed(1))
    rotation = sixd_to_matrix(sixd)
    eye = torch.eye(3, dtype=DOUBLE).expand(4, 5, 3, 3)
    assert torch.allclose(rotation @ rotation.transpose(-1, -2), eye, atol=1e-12)
    assert torch.allclose(torch.linalg.det(rotation), torch.ones(4, 5, dtype=DOUBLE))
    # Columns: the first column is the normalised first 3-vector.
    assert torch.allclose(rotation[..., :, 0], torch.nn.functional.normalize(sixd[..., :3], dim=-1))
    assert torch.allclose(sixd_to_matrix(matrix_to_sixd(rotation)), rotation, atol=1e-12)

    known = random_rotation_tensor(16)
    assert torch.allclose(sixd_to_matrix(matrix_to_sixd(known)), known, atol=1e-12)


# ---------------------------------------------------------------------------------- Eq. (1)


def test_geodesic_distance_of_itself_and_of_known_turns():
    rotations = random_rotation_tensor(32)
    assert torch.allclose(geodesic_distance(rotations, rotations), torch.zeros(32, dtype=DOUBLE),
                          atol=1e-6)
    for angle in (0.3, 1.2, 2.9, math.pi):
        turned = turn_about_z(angle) @ rotations
        assert torch.allclose(geodesic_distance(turned, rotations),
                              torch.full((32,), angle, dtype=DOUBLE), atol=1e-6)
    assert torch.allclose(relative_trace(rotations, rotations), torch.full((32,), 3.0, dtype=DOUBLE))


# ---------------------------------------------------------------------------------- Eq. (2)


def test_polynomial_constants_are_the_fit():
    assert np.allclose(fit_geodesic_polynomial(), np.array(GEODESIC_POLY_COEFFS),
                       rtol=1e-9, atol=1e-12)


def test_polynomial_max_error_is_the_documented_one():
    assert abs(geodesic_polynomial_max_error() - GEODESIC_POLY_MAX_ERROR) < 1e-6
    assert abs(GEODESIC_POLY_MAX_ERROR - 0.06647072545886) < 1e-6   # as the docstring states
    # The torch evaluation (Horner) agrees with the NumPy one, also in float32.
    traces = torch.linspace(-1.0, 3.0, 100001, dtype=DOUBLE)
    exact = torch.arccos(((traces - 1.0) / 2.0).clamp(-1.0, 1.0))
    error64 = (geodesic_polynomial(traces) - exact).abs().max().item()
    error32 = (geodesic_polynomial(traces.float()).double() - exact).abs().max().item()
    assert abs(error64 - GEODESIC_POLY_MAX_ERROR) < 1e-6
    assert abs(error32 - GEODESIC_POLY_MAX_ERROR) < 1e-5


def test_polynomial_is_zero_at_identity_and_strictly_decreasing():
    assert geodesic_polynomial(torch.tensor(3.0, dtype=DOUBLE)).item() == 0.0
    assert geodesic_polynomial(torch.tensor(3.0)).item() == 0.0
    traces = torch.linspace(-1.0, 3.0, 400001, dtype=DOUBLE)
    values = geodesic_polynomial(traces)
    assert torch.all(values[1:] < values[:-1])
    # And the derivative has no root on [−1, 3], so monotonicity is not a grid artefact.
    polynomial = np.polynomial.Polynomial([-3.0, 1.0]) * np.polynomial.Polynomial(GEODESIC_POLY_COEFFS)
    assert np.allclose(polynomial(traces.numpy()), values.numpy(), atol=1e-12)
    roots = polynomial.deriv().roots()
    real_roots = roots[np.abs(roots.imag) < 1e-9].real
    assert not np.any((real_roots >= -1.0) & (real_roots <= 3.0))


def test_polynomial_has_finite_gradient_at_identity_through_sixd():
    sixd = torch.randn(2, 3, 6, dtype=DOUBLE, generator=torch.Generator().manual_seed(2),
                       requires_grad=True)
    rotation = sixd_to_matrix(sixd)
    loss = geodesic_polynomial(relative_trace(rotation, rotation.detach())).sum()
    loss.backward()
    assert loss.item() == pytest.approx(0.0, abs=1e-12)
    assert torch.all(torch.isfinite(sixd.grad))
    # The slope in the trace at identity is Σ a_i 3^i, finite.
    trace = torch.tensor(3.0, dtype=DOUBLE, requires_grad=True)
    geodesic_polynomial(trace).backward()
    assert trace.grad.item() == pytest.approx(sum(a * 3.0 ** i for i, a in enumerate(GEODESIC_POLY_COEFFS)))


# ---------------------------------------------------------------------------------- shortest arc


def unit(vectors: torch.Tensor) -> torch.Tensor:
    return torch.nn.functional.normalize(vectors, dim=-1)


def test_shortest_arc_maps_source_to_target_with_least_angle():
    generator = torch.Generator().manual_seed(3)
    source = torch.randn(200, 3, dtype=DOUBLE, generator=generator)
    target = torch.randn(200, 3, dtype=DOUBLE, generator=generator)
    rotation = shortest_arc_rotation(source, target)
    assert torch.allclose((rotation @ unit(source)[..., None])[..., 0], unit(target), atol=1e-12)
    assert torch.allclose(rotation @ rotation.transpose(-1, -2), torch.eye(3, dtype=DOUBLE).expand(200, 3, 3),
                          atol=1e-12)
    assert torch.allclose(torch.linalg.det(rotation), torch.ones(200, dtype=DOUBLE))
    # Least angle: the turn is the angle between the directions.
    between = torch.arccos((unit(source) * unit(target)).sum(-1).clamp(-1, 1))
    identity = torch.eye(3, dtype=DOUBLE).expand(200, 3, 3)
    assert torch.allclose(geodesic_distance(rotation, identity), between, atol=1e-6)
    numpy_rotation = np.stack([shortest_arc_numpy(a, b) for a, b in zip(source.numpy(), target.numpy())])
    assert np.allclose(rotation.numpy(), numpy_rotation, atol=1e-10)


def test_shortest_arc_parallel_near_parallel_and_antiparallel():
    direction = unit(torch.tensor([[0.3, -0.5, 0.8], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]], dtype=DOUBLE))
    eye = torch.eye(3, dtype=DOUBLE).expand(3, 3, 3)
    assert torch.allclose(shortest_arc_rotation(direction, direction), eye, atol=1e-15)

    nudge = torch.tensor([1e-9, -2e-9, 0.5e-9], dtype=DOUBLE)
    for sign in (1.0, -1.0):
        target = unit(sign * direction + nudge)
        rotation = shortest_arc_rotation(direction, target)
        assert torch.all(torch.isfinite(rotation))
        assert torch.allclose((rotation @ direction[..., None])[..., 0], target, atol=1e-12)
        assert torch.allclose(rotation @ rotation.transpose(-1, -2), eye, atol=1e-12)

    half_turn = shortest_arc_rotation(direction, -direction)
    assert torch.allclose((half_turn @ direction[..., None])[..., 0], -direction, atol=1e-12)
    assert torch.allclose(half_turn @ half_turn.transpose(-1, -2), eye, atol=1e-12)
    assert torch.allclose(torch.linalg.det(half_turn), torch.ones(3, dtype=DOUBLE))
    assert torch.allclose(geodesic_distance(half_turn, eye), torch.full((3,), math.pi, dtype=DOUBLE))
    # Deterministic and the same half turn as the NumPy version.
    numpy_half_turns = np.stack([shortest_arc_numpy(d, -d) for d in direction.numpy()])
    assert np.allclose(half_turn.numpy(), numpy_half_turns, atol=1e-12)


def test_shortest_arc_in_float32_and_gradients():
    source = torch.tensor([[0.0, 0.0, 1.0], [0.2, 0.1, -1.0], [1.0, 2.0, 3.0]], requires_grad=True)
    target = torch.tensor([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0], [0.0, 0.0, -1.0]])
    rotation = shortest_arc_rotation(source, target)
    assert torch.allclose((rotation @ unit(source.detach())[..., None])[..., 0], target, atol=1e-6)
    rotation.sum().backward()
    assert torch.all(torch.isfinite(source.grad))


# ---------------------------------------------------------------------------------- yaw invariance


def test_yaw_invariant_distance_is_min_over_yaw_of_geodesic():
    first = random_rotation_tensor(6, seed=4)
    second = random_rotation_tensor(6, seed=5)
    yaws = torch.linspace(-math.pi, math.pi, 100001, dtype=DOUBLE)
    turns = torch.zeros(len(yaws), 3, 3, dtype=DOUBLE)
    turns[:, 0, 0] = yaws.cos()
    turns[:, 0, 1] = -yaws.sin()
    turns[:, 1, 0] = yaws.sin()
    turns[:, 1, 1] = yaws.cos()
    turns[:, 2, 2] = 1.0
    for a, b in zip(first, second):
        grid_min = geodesic_distance(turns @ a, b).min()
        assert yaw_invariant_distance(a, b).item() == pytest.approx(grid_min.item(), abs=1e-4)
    # Unchanged by a yaw; the surrogate is 1 − cos of it.
    turned = turn_about_z(0.8) @ first
    assert torch.allclose(yaw_invariant_distance(turned, first), torch.zeros(6, dtype=DOUBLE), atol=1e-7)
    assert torch.allclose(yaw_invariant_cosine_distance(first, second),
                          1.0 - yaw_invariant_distance(first, second).cos(), atol=1e-12)
    assert torch.allclose(gravity_direction(first),
                          torch.einsum("nji,j->ni", first, torch.tensor([0.0, 0.0, -1.0], dtype=DOUBLE)))


# ---------------------------------------------------------------------------------- Chamfer losses


def test_geodesic_chamfer_is_zero_on_equal_sets_and_positive_otherwise():
    gt = random_rotation_tensor(6, seed=6).reshape(2, 3, 3, 3)
    assert chamfer_geodesic_loss(gt, gt).item() == pytest.approx(0.0, abs=1e-12)
    # Order does not matter and duplicates in the generated set cost nothing.
    shuffled = torch.cat((gt[:, [2, 0, 1]], gt[:, :1]), dim=1)
    assert chamfer_geodesic_loss(shuffled, gt).item() == pytest.approx(0.0, abs=1e-12)
    moved = turn_about_z(0.2) @ gt
    assert chamfer_geodesic_loss(moved, gt).item() > 1e-3
    per_cloud = chamfer_geodesic_loss(moved, gt, reduction="none")
    assert per_cloud.shape == (2,) and torch.all(per_cloud > 0)
    # Single pair: both Chamfer directions give d̃ once.
    single = chamfer_geodesic_loss(moved[:1, :1], gt[:1, :1]).item()
    trace = relative_trace(moved[0, 0], gt[0, 0])
    assert single == pytest.approx(2.0 * geodesic_polynomial(trace).item())


def test_geodesic_chamfer_recovers_a_ground_truth_set_by_gradient_descent():
    gt = random_rotation_tensor(3, seed=7).float()[None]
    sixd = torch.nn.Parameter(torch.randn(1, 6, 6, generator=torch.Generator().manual_seed(0)))
    optimiser = torch.optim.Adam([sixd], lr=0.05)
    start = chamfer_geodesic_loss(sixd_to_matrix(sixd), gt).item()
    steps_to_tenth = None
    for step in range(500):
        optimiser.zero_grad()
        loss = chamfer_geodesic_loss(sixd_to_matrix(sixd), gt)
        if steps_to_tenth is None and loss.item() < 0.1 * start:
            steps_to_tenth = step
        if loss.item() < 1e-3 * start:   # stop early: the test must stay fast
            break
        loss.backward()
        optimiser.step()
    assert steps_to_tenth is not None and steps_to_tenth < 500
    # Every ground-truth rotation has a generated one close to it (geodesic, Eq. 1).
    nearest = geodesic_distance(sixd_to_matrix(sixd).detach()[0, :, None], gt[0, None]).min(dim=0).values
    assert torch.all(nearest < math.radians(5.0))


def padded_sets():
    """Two clouds: the second has only 2 of M = 4 real ground truths, padded with garbage."""
    gt = random_rotation_tensor(8, seed=8).reshape(2, 4, 3, 3).clone()
    mask = torch.tensor([[True, True, True, True], [True, True, False, False]])
    generated = turn_about_z(0.1) @ gt
    padded = gt.clone()
    padded[1, 2:] = random_rotation_tensor(2, seed=9)
    return generated, gt, padded, mask


@pytest.mark.parametrize("loss_name", ["geodesic", "euclidean", "l2g", "yaw"])
def test_masks_ignore_padded_ground_truth(loss_name):
    generated, gt, padded, mask = padded_sets()
    points = torch.randn(2, 50, 3, dtype=DOUBLE, generator=torch.Generator().manual_seed(10))

    def loss(gen, truth, truth_mask, clouds=points):
        if loss_name == "geodesic":
            return chamfer_geodesic_loss(gen, truth, truth_mask, reduction="none")
        if loss_name == "euclidean":
            return chamfer_euclidean_loss(gen, truth, truth_mask, reduction="none")
        if loss_name == "l2g":
            return chamfer_l2g_loss(gen, truth, clouds, truth_mask, reduction="none")
        return chamfer_yaw_invariant_loss(gen, truth, truth_mask, reduction="none")

    # Generated rotations of cloud 1 near its real ground truths only.
    generated = generated.clone()
    generated[1, 2:] = generated[1, :2]
    with_padding = loss(generated, padded, mask)
    truncated = loss(generated[1:], gt[1:, :2], None, points[1:])
    assert torch.allclose(with_padding[1], truncated[0], atol=1e-12)
    # Changing the padding changes nothing.
    other_padding = padded.clone()
    other_padding[1, 2:] = torch.eye(3, dtype=DOUBLE)
    assert torch.allclose(loss(generated, other_padding, mask), with_padding, atol=1e-12)
    # Without the mask the padding would count.
    assert not torch.allclose(loss(generated, padded, None)[1], with_padding[1])


def test_cloud_without_ground_truth_contributes_zero_with_finite_gradient():
    generated = random_rotation_tensor(6, seed=11).reshape(2, 3, 3, 3).requires_grad_(True)
    gt = random_rotation_tensor(4, seed=12).reshape(2, 2, 3, 3)
    mask = torch.tensor([[True, True], [False, False]])
    per_cloud = chamfer_geodesic_loss(generated, gt, mask, reduction="none")
    assert per_cloud[1].item() == 0.0
    per_cloud.sum().backward()
    assert torch.all(torch.isfinite(generated.grad))
    assert torch.all(generated.grad[1] == 0.0)


def test_baseline_chamfer_losses_zero_on_equal_sets_and_known_values():
    gt = random_rotation_tensor(6, seed=13).reshape(2, 3, 3, 3)
    points = torch.randn(2, 40, 3, dtype=DOUBLE, generator=torch.Generator().manual_seed(14))
    for squared in (True, False):
        assert chamfer_euclidean_loss(gt, gt, squared=squared).item() == pytest.approx(0.0, abs=1e-10)
        assert chamfer_l2g_loss(gt, gt, points, squared=squared).item() == pytest.approx(0.0, abs=1e-10)
    assert chamfer_yaw_invariant_loss(gt, gt).item() == pytest.approx(0.0, abs=1e-12)
    # Yaw about world z is free for the yaw-invariant loss only.
    yawed = turn_about_z(1.0) @ gt
    assert chamfer_yaw_invariant_loss(yawed, gt).item() == pytest.approx(0.0, abs=1e-12)
    assert chamfer_geodesic_loss(yawed, gt).item() > 0.1
    # Squared Frobenius of a single pair is 4(1 − cos θ); L2G squared equals its explicit form.
    angle = 0.4
    one = gt[:1, :1]
    turned = turn_about_z(angle) @ one
    assert chamfer_euclidean_loss(turned, one).item() == pytest.approx(2 * 4 * (1 - math.cos(angle)))
    centred = points[:1] - points[:1].mean(dim=1, keepdim=True)
    offsets = centred @ turned[0, 0].T - centred @ one[0, 0].T
    explicit = offsets.square().sum(-1).mean()
    assert chamfer_l2g_loss(turned, one, points[:1], squared=True).item() == pytest.approx(2 * explicit.item())
    explicit_plain = offsets.norm(dim=-1).mean()
    assert chamfer_l2g_loss(turned, one, points[:1]).item() == pytest.approx(2 * explicit_plain.item())


def test_chamfer_losses_have_finite_gradients_at_equal_sets():
    gt = random_rotation_tensor(6, seed=15).reshape(2, 3, 3, 3)
    points = torch.randn(2, 40, 3, dtype=DOUBLE, generator=torch.Generator().manual_seed(16))
    sixd = matrix_to_sixd(gt).clone().requires_grad_(True)
    rotations = sixd_to_matrix(sixd)
    total = (chamfer_geodesic_loss(rotations, gt) + chamfer_euclidean_loss(rotations, gt)
             + chamfer_euclidean_loss(rotations, gt, squared=False)
             + chamfer_l2g_loss(rotations, gt, points) + chamfer_yaw_invariant_loss(rotations, gt))
    total.backward()
    assert torch.all(torch.isfinite(sixd.grad))


# ---------------------------------------------------------------------------------- Eq. (5)


def test_refine_loss_zero_at_the_truth_with_finite_gradient():
    generator = torch.Generator().manual_seed(17)
    points = torch.randn(3, 64, 3, dtype=DOUBLE, generator=generator) * 0.02
    plane_gt = torch.randn(3, 3, dtype=DOUBLE, generator=generator) * 0.03
    offsets = (plane_gt[:, None, :] - points).clone().requires_grad_(True)
    loss = refine_loss(points, offsets, plane_gt, alpha=1.0, beta=0.5)
    assert loss.item() == pytest.approx(0.0, abs=1e-15)
    loss.backward()
    assert torch.all(torch.isfinite(offsets.grad))
    assert torch.allclose(refined_plane_vector(points, offsets.detach()), plane_gt, atol=1e-12)

    wrong = offsets.detach() + 0.01 * torch.randn(3, 64, 3, dtype=DOUBLE, generator=generator)
    wrong.requires_grad_(True)
    loss = refine_loss(points, wrong, plane_gt)
    assert loss.item() > 0
    loss.backward()
    assert torch.all(torch.isfinite(wrong.grad))
    # A common shift of all votes costs field loss but no variance.
    shifted = offsets.detach() + torch.tensor([0.0, 0.0, 0.01], dtype=DOUBLE)
    assert refine_loss(points, shifted, plane_gt, alpha=0.0, beta=1.0).item() == pytest.approx(0.0, abs=1e-15)
    assert refine_loss(points, shifted, plane_gt, alpha=1.0, beta=0.0).item() == pytest.approx(0.5 * 0.01 ** 2)


# ---------------------------------------------------------------------------------- planes, Eq. (4) and (6)


def random_plane_triplets(count: int, seed: int):
    """Three points on planes that pass 1–5 cm from the origin, and the planes' vectors."""
    generator = torch.Generator().manual_seed(seed)
    normal = unit(torch.randn(count, 3, dtype=DOUBLE, generator=generator))
    distance = 0.01 + 0.04 * torch.rand(count, 1, dtype=DOUBLE, generator=generator)
    helper = unit(torch.randn(count, 3, dtype=DOUBLE, generator=generator))
    first_tangent = unit(torch.linalg.cross(normal, helper, dim=-1))
    second_tangent = torch.linalg.cross(normal, first_tangent, dim=-1)
    coords = 0.05 * torch.randn(count, 3, 2, dtype=DOUBLE, generator=generator)
    triplet = (normal * distance)[:, None, :] + coords[..., :1] * first_tangent[:, None] \
        + coords[..., 1:] * second_tangent[:, None]
    return triplet, normal * distance


def test_plane_vector_from_points_satisfies_eq4():
    triplet, expected = random_plane_triplets(50, seed=18)
    vector = plane_vector_from_points(triplet[:, 0], triplet[:, 1], triplet[:, 2])
    assert torch.allclose(vector, expected, atol=1e-12)
    # Every point of the plane satisfies x·v = |v|²; the order of the points does not matter.
    lhs = (triplet * vector[:, None, :]).sum(-1)
    assert torch.allclose(lhs, vector.square().sum(-1, keepdim=True).expand(50, 3), atol=1e-14)
    swapped = plane_vector_from_points(triplet[:, 1], triplet[:, 0], triplet[:, 2])
    assert torch.allclose(swapped, vector, atol=1e-12)


def test_plane_vector_degenerate_cases_stay_finite():
    through_origin = plane_vector_from_points(torch.tensor([1.0, 0.0, 0.0]), torch.tensor([0.0, 1.0, 0.0]),
                                              torch.tensor([-1.0, -1.0, 0.0]))
    assert torch.allclose(through_origin, torch.zeros(3), atol=1e-7)
    collinear = plane_vector_from_points(torch.tensor([0.0, 0.0, 1.0]), torch.tensor([1.0, 0.0, 1.0]),
                                         torch.tensor([2.0, 0.0, 1.0]))
    assert torch.all(torch.isfinite(collinear))


def pairwise_distances(points: torch.Tensor) -> torch.Tensor:
    return (points[..., :, None, :] - points[..., None, :, :]).norm(dim=-1)


def test_align_plane_to_table_puts_the_plane_on_z0_and_the_object_above():
    triplet, vector = random_plane_triplets(20, seed=19)
    generator = torch.Generator().manual_seed(20)
    # Points around the origin (σ = 6 mm), mostly on its side of planes 1–5 cm away, plus the triplet.
    cloud = 0.006 * torch.randn(20, 100, 3, dtype=DOUBLE, generator=generator)
    points = torch.cat((triplet, cloud), dim=1)
    aligned, rotation, translation = align_plane_to_table(points, vector)

    assert torch.allclose(aligned[:, :3, 2], torch.zeros(20, 3, dtype=DOUBLE), atol=1e-6)
    direction = unit(vector)
    down = torch.tensor([0.0, 0.0, -1.0], dtype=DOUBLE).expand(20, 3)
    assert torch.allclose((rotation @ direction[..., None])[..., 0], down, atol=1e-12)
    assert torch.allclose(aligned, points @ rotation.transpose(-1, -2) + translation[:, None], atol=1e-15)
    assert torch.allclose(pairwise_distances(aligned), pairwise_distances(points), atol=1e-12)
    # The new height of every point is its height above the plane; the origin's side is z > 0.
    assert torch.allclose(aligned[..., 2], height_above_plane(points, vector), atol=1e-12)
    origin_side = height_above_plane(points, vector) > 1e-9
    assert origin_side[:, 3:].float().mean() > 0.5
    assert torch.all(aligned[..., 2][origin_side] > 0)
    origin_image = translation  # where the cloud frame's origin goes
    assert torch.allclose(origin_image[:, 2], vector.norm(dim=-1), atol=1e-12)


def test_align_plane_to_table_in_float32_batched():
    triplet, vector = random_plane_triplets(12, seed=21)
    aligned, rotation, _ = align_plane_to_table(triplet.float().reshape(3, 4, 3, 3),
                                                vector.float().reshape(3, 4, 3))
    assert rotation.shape == (3, 4, 3, 3)
    assert torch.allclose(aligned[..., 2], torch.zeros(3, 4, 3), atol=1e-6)


def test_matched_loss_is_the_best_permutation_and_counts_proportions():
    """The assignment agrees with a brute force over permutations (naive twin), a permuted
    copy of the targets costs 0, and where the Chamfer of Eq. (3) is blind to proportions
    (three outputs on type A, one on B, against two targets each) the matched loss is not."""
    import itertools
    gt = random_rotation_tensor(8, seed=20).reshape(2, 4, 3, 3)
    generated = random_rotation_tensor(8, seed=21).reshape(2, 4, 3, 3)
    got = matched_geodesic_loss(generated, gt, reduction="none")
    distances = geodesic_polynomial(torch.einsum("bkij,bmij->bkm", generated, gt))
    for b in range(2):
        best = min(sum(distances[b, k, m] for k, m in enumerate(order)) / 4
                   for order in itertools.permutations(range(4)))
        assert got[b].item() == pytest.approx(best.item(), abs=1e-12)
    assert matched_geodesic_loss(gt[:, [2, 0, 3, 1]], gt).item() == pytest.approx(0.0, abs=1e-10)
    two_types = gt[:, [0, 0, 1, 1]]
    piled = gt[:, [0, 0, 0, 1]]
    assert chamfer_geodesic_loss(piled, two_types).item() == pytest.approx(0.0, abs=1e-10)
    assert matched_geodesic_loss(piled, two_types).item() > 0.1
