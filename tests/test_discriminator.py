"""Discriminator: plane projection against its naive twin, U-Net and ResNet shapes, both
variants' outputs and gradients, their invariance to the order of the points, the planes'
equivariance to translations, and that each can overfit stable vs tilted boxes."""

import numpy as np
import pytest
import torch

from stableplace.models.discriminator import (
    DEFAULT_BOUNDS,
    DiscriminatorConfig,
    PlacementDiscriminator,
    PointNet2Discriminator,
    _project_to_planes_naive,
    build_discriminator,
    project_to_planes,
    stability_score,
)
from stableplace.models.ops import farthest_point_sample, gather_points
from stableplace.models.pointnet2 import SetAbstractionSpec
from stableplace.models.resnet import ResNet18
from stableplace.models.unet import UNet

RESOLUTION = 8


def seeded(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


# --- projection ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1])
def test_projection_matches_naive(seed):
    generator = seeded(seed)
    # Spread past the bounds on purpose so that clamping into border cells is exercised;
    # float64 so both twins put boundary points in the same cell.
    xyz = torch.rand(2, 60, 3, generator=generator, dtype=torch.float64) * 3.2
    xyz = xyz - torch.tensor([1.6, 1.6, 0.5], dtype=torch.float64)
    features = torch.randn(2, 60, 5, generator=generator, dtype=torch.float64)
    fast = project_to_planes(xyz, features, RESOLUTION, DEFAULT_BOUNDS)
    naive = _project_to_planes_naive(xyz, features, RESOLUTION, DEFAULT_BOUNDS)
    for fast_plane, naive_plane in zip(fast, naive):
        assert fast_plane.shape == (2, 5, RESOLUTION, RESOLUTION)
        torch.testing.assert_close(fast_plane, naive_plane)


def test_projection_empty_cells_are_zero_and_means_are_means():
    bounds = ((0.0, 4.0), (0.0, 4.0), (0.0, 4.0))
    # Two points share cell x=1, y=2, z=3; nothing else anywhere.
    xyz = torch.tensor([[[1.5, 2.5, 3.5], [1.2, 2.9, 3.1]]])
    features = torch.tensor([[[2.0, -1.0], [4.0, 3.0]]])
    xy, xz, yz = project_to_planes(xyz, features, 4, bounds)
    expected_mean = torch.tensor([3.0, 1.0])
    for plane, (row, col) in ((xy, (2, 1)), (xz, (3, 1)), (yz, (3, 2))):
        torch.testing.assert_close(plane[0, :, row, col], expected_mean)
        mask = torch.ones(4, 4, dtype=torch.bool)
        mask[row, col] = False
        assert torch.count_nonzero(plane[0][:, mask]) == 0


def test_projection_known_cell_and_clamping():
    resolution = 32
    (x0, x1), (y0, y1), (z0, z1) = DEFAULT_BOUNDS
    cell = (x1 - x0) / resolution
    # Centre of cell (col 5, row 20) in xy, z in row 9; then a point far outside the bounds.
    inside = [x0 + 5.5 * cell, y0 + 20.5 * cell, z0 + 9.5 * (z1 - z0) / resolution]
    outside = [10.0, -10.0, 50.0]
    xyz = torch.tensor([[inside], [outside]])
    features = torch.ones(2, 1, 1)
    xy, xz, yz = project_to_planes(xyz, features, resolution)
    assert xy[0, 0, 20, 5] == 1 and xz[0, 0, 9, 5] == 1 and yz[0, 0, 9, 20] == 1
    last = resolution - 1
    assert xy[1, 0, 0, last] == 1 and xz[1, 0, last, last] == 1 and yz[1, 0, last, 0] == 1
    for plane in (xy, xz, yz):
        assert plane.sum() == 2  # one cell per point, nothing else


def test_projection_is_differentiable_in_features():
    generator = seeded(3)
    xyz = torch.rand(2, 30, 3, generator=generator)
    features = torch.randn(2, 30, 4, generator=generator, requires_grad=True)
    sum(plane.sum() for plane in project_to_planes(xyz, features, RESOLUTION)).backward()
    assert features.grad is not None and torch.all(features.grad > 0)


# --- U-Net and ResNet ---------------------------------------------------------------------


@pytest.mark.parametrize(("resolution", "depth"), [(32, 3), (40, 3), (64, 3), (40, 4), (16, 1)])
def test_unet_keeps_shape(resolution, depth):
    torch.manual_seed(0)
    unet = UNet(6, depth=depth, base_channels=8)
    planes = torch.randn(2, 6, resolution, resolution, generator=seeded(0))
    assert unet(planes).shape == planes.shape


def test_unet_rejects_indivisible_resolution():
    with pytest.raises(ValueError, match="divisible by 4"):
        UNet(3, depth=3)(torch.zeros(1, 3, 30, 30))


@pytest.mark.parametrize("resolution", [32, 40])
def test_resnet_output_shape(resolution):
    torch.manual_seed(0)
    resnet = ResNet18(9, num_outputs=2, width=8)
    assert resnet(torch.randn(3, 9, resolution, resolution, generator=seeded(0))).shape == (3, 2)
    convolutions = [
        m for m in resnet.modules() if isinstance(m, torch.nn.Conv2d) and m.kernel_size == (3, 3)
    ]
    assert len(convolutions) == 1 + 16  # stem + 8 blocks of two: ResNet-18 (+ the fc layer)


# --- both discriminators --------------------------------------------------------------------


def random_placed(generator: torch.Generator, batch: int = 3, points: int = 320) -> torch.Tensor:
    xyz = torch.rand(batch, points, 3, generator=generator) * 2 - torch.tensor([1.0, 1.0, 0.0])
    indicator = (torch.arange(points) < points - 64).float().expand(batch, points)
    return torch.cat([xyz, indicator[..., None]], dim=-1)


@pytest.mark.parametrize("variant", ["ours", "pn2"])
def test_discriminator_logits_and_gradients(variant):
    torch.manual_seed(0)
    network = build_discriminator(variant, DiscriminatorConfig.cpu()).train()
    # A generator gives farthest point sampling random starts, as in training.
    logits = network(random_placed(seeded(0)), generator=seeded(5))
    assert logits.shape == (3, 2)
    scores = network.score(logits)
    assert scores.shape == (3,) and torch.all((scores >= 0) & (scores <= 1))
    torch.nn.functional.cross_entropy(logits, torch.tensor([0, 1, 1])).backward()
    missing = [
        name
        for name, p in network.named_parameters()
        if p.grad is None or not torch.any(p.grad != 0)
    ]
    assert not missing


def test_build_discriminator_variants():
    assert isinstance(build_discriminator("ours"), PlacementDiscriminator)
    assert isinstance(build_discriminator("pn2"), PointNet2Discriminator)
    with pytest.raises(ValueError, match="ours, pn2"):
        build_discriminator("giga")


def test_config_presets_and_validation():
    paper = DiscriminatorConfig.paper()
    assert paper.resnet_width == 64 and paper.resolution % 2 ** (paper.unet_depth - 1) == 0
    cpu = DiscriminatorConfig.cpu()
    assert cpu.plane_channels == cpu.set_abstraction.mlp[-1]
    with pytest.raises(ValueError, match="multiple of 4"):
        DiscriminatorConfig(resolution=30, unet_depth=3)


def test_stability_score_is_softmax_of_class_one():
    logits = torch.tensor([[0.0, 0.0], [0.0, 10.0], [10.0, 0.0]])
    torch.testing.assert_close(stability_score(logits), logits.softmax(-1)[:, 1])
    assert stability_score(logits)[1] > 0.99 > 0.01 > stability_score(logits)[2]
    # Two classes: the score is the sigmoid of the logit margin, so it lies in (0, 1),
    # grows with the stable logit, and a constant added to both logits changes nothing.
    random = torch.randn(50, 2, generator=seeded(6)) * 4
    score = stability_score(random)
    torch.testing.assert_close(score, torch.sigmoid(random[:, 1] - random[:, 0]))
    torch.testing.assert_close(stability_score(random + torch.randn(50, 1, generator=seeded(7))),
                               score)
    assert torch.all((score > 0) & (score < 1))
    assert torch.all(stability_score(random + torch.tensor([0.0, 0.5])) > score)


def spread_placed(generator: torch.Generator, batch: int = 2, points: int = 320,
                  dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Random placed clouds over the whole normalised object box [-1, 1]² × [0, 2], about
    80 % object points: sparse enough that no ball of either variant's first level holds
    more points than it groups (checked where it matters)."""
    xyz = torch.rand(batch, points, 3, generator=generator, dtype=dtype) * 2
    xyz = xyz - torch.tensor([1.0, 1.0, 0.0], dtype=dtype)
    indicator = (torch.rand(batch, points, 1, generator=generator, dtype=dtype) < 0.8)
    return torch.cat([xyz, indicator.to(dtype)], dim=-1)


def first_level(network) -> SetAbstractionSpec:
    if isinstance(network, PlacementDiscriminator):
        return network.config.set_abstraction
    return network.config.pointnet2.set_abstractions[0]


@pytest.mark.parametrize("variant", ["ours", "pn2"])
def test_discriminator_ignores_the_order_of_the_points(variant):
    """A placed cloud is a set: in eval mode (running batch-norm statistics, no dropout)
    the logits do not depend on the order of its points, as far as PointNet++ itself
    does not. Two steps of it do: farthest point sampling starts at point 0 (kept first
    here), and a ball query keeps the first ``nsample`` points of a ball in index order
    (every ball here holds fewer, checked). The rest (the sampled centroids, their order,
    max pooling, the scatter mean onto the planes, later levels) must not."""
    torch.manual_seed(0)
    network = build_discriminator(variant, DiscriminatorConfig.cpu()).eval()
    points, other = spread_placed(seeded(1)), spread_placed(seeded(4))
    count = points.shape[1]
    order = torch.cat([torch.zeros(1, dtype=torch.long),
                       1 + torch.randperm(count - 1, generator=seeded(2))])
    spec = first_level(network)
    xyz = points[..., :3]
    centres = gather_points(xyz, farthest_point_sample(xyz, spec.npoint))
    assert int((torch.cdist(centres, xyz) <= spec.radius).sum(-1).max()) <= spec.nsample
    with torch.no_grad():
        logits, shuffled = network(points), network(points[:, order])
        # Not a constant net: another cloud scores otherwise.
        assert (network(other) - logits).abs().max() > 1e-5
        if variant == "ours":
            for plane, permuted in zip(network.feature_planes(points),
                                       network.feature_planes(points[:, order])):
                torch.testing.assert_close(permuted, plane, rtol=0, atol=1e-6)
    torch.testing.assert_close(shuffled, logits, rtol=0, atol=1e-6)


def test_feature_planes_follow_a_translation_by_whole_cells():
    """Set abstraction sees only offsets from each centroid (and the indicator), so a
    cloud moved by whole cells moves its feature planes by as many cells and leaves their
    values alone: 2 cells along x and 1 along z shift the xy plane by 2 columns, the xz
    plane by 2 columns and 1 row, and the yz plane by 1 row. (Bounds of 4 units over 32
    cells: cells of 1/8, exact in binary; float64 so that no point changes cell by
    rounding. D as a whole is not translation invariant by design: the planes hold the
    table's position relative to the object.)"""
    cell = 0.125
    config = DiscriminatorConfig(set_abstraction=SetAbstractionSpec(128, 0.25, 16, (16, 16)),
                                 bounds=((-2.0, 2.0), (-2.0, 2.0), (-0.5, 3.5)))
    assert all((high - low) / config.resolution == cell for low, high in config.bounds)
    torch.manual_seed(0)
    network = PlacementDiscriminator(config).double().eval()
    points = spread_placed(seeded(3), dtype=torch.float64)
    moved = points + torch.tensor([2 * cell, 0.0, cell, 0.0], dtype=torch.float64)
    with torch.no_grad():
        xy, xz, yz = network.feature_planes(points)
        moved_xy, moved_xz, moved_yz = network.feature_planes(moved)
    assert torch.count_nonzero(xy) > 0
    torch.testing.assert_close(moved_xy[..., :, 2:], xy[..., :, :-2])
    torch.testing.assert_close(moved_xz[..., 1:, 2:], xz[..., :-1, :-2])
    torch.testing.assert_close(moved_yz[..., 1:, :], yz[..., :-1, :])
    # What moved in from the border is empty, and nothing fell off the far border.
    for plane in (moved_xy[..., :, :2], moved_xz[..., :, :2], moved_xz[..., :1, :],
                  moved_yz[..., :1, :], xy[..., :, -2:], xz[..., -1:, :], yz[..., -1:, :]):
        assert torch.count_nonzero(plane) == 0


# --- overfitting stable vs tilted boxes ------------------------------------------------------

BOX = np.array([1.0, 0.7, 0.4])
OBJECT_POINTS, TABLE_SIDE = 256, 8


def box_surface(rng: np.random.Generator, count: int, size: np.ndarray = BOX) -> np.ndarray:
    """``count`` points uniform over the surface of a centred box (area-weighted faces)."""
    areas = np.array([size[1] * size[2], size[0] * size[2], size[0] * size[1]])
    axes = rng.choice(3, size=count, p=areas / areas.sum())
    points = (rng.random((count, 3)) - 0.5) * size
    signs = rng.choice([-0.5, 0.5], size=count)
    points[np.arange(count), axes] = signs * size[axes]
    return points


def rotation(axis: int, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = [k for k in range(3) if k != axis]
    matrix = np.eye(3)
    matrix[i, i], matrix[i, j], matrix[j, i], matrix[j, j] = c, -s, s, c
    return matrix


def placed(object_points: np.ndarray) -> np.ndarray:
    """Mirror of ``stableplace.dataset.samples.placed_input`` (kept here so these tests need
    only numpy): drop onto z = 0, centre xy, add a table grid, divide by the radius, add the
    object/table indicator. (N + side², 4)."""
    object_points = object_points - [0.0, 0.0, object_points[:, 2].min()]
    centroid = object_points.mean(axis=0)
    radius = np.linalg.norm(object_points - centroid, axis=1).max()
    shifted = object_points - [centroid[0], centroid[1], 0.0]
    low, high = shifted[:, :2].min(axis=0), shifted[:, :2].max(axis=0)
    pad = 0.2 * (high - low).max()
    axes = [np.linspace(low[k] - pad, high[k] + pad, TABLE_SIDE) for k in range(2)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 2)
    table = np.c_[grid, np.zeros(len(grid))]
    xyz = np.concatenate([shifted, table]) / radius
    return np.c_[xyz, np.r_[np.ones(len(shifted)), np.zeros(len(table))]]


def box_clouds(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """4 clouds of the box flat on its largest face (label 1) and 4 of it tilted 30° about
    its long axis, resting on one edge (label 0), each at its own yaw."""
    rng = np.random.default_rng(seed)
    clouds, labels = [], []
    for label, tilt in ((1, 0.0), (0, np.radians(30.0))):
        for yaw in np.radians([0.0, 50.0, 110.0, 200.0]):
            pose = rotation(2, yaw) @ rotation(0, tilt)
            clouds.append(placed(box_surface(rng, OBJECT_POINTS) @ pose.T))
            labels.append(label)
    return torch.tensor(np.stack(clouds), dtype=torch.float32), torch.tensor(labels)


@pytest.mark.parametrize("variant", ["ours", "pn2"])
def test_discriminator_overfits_stable_vs_tilted_boxes(variant):
    """A learning test with room on every machine: over torch seeds 0-5 ours got below
    the bar in 5-8 steps and pn2 in 16-24, of the 150 allowed."""
    torch.manual_seed(0)
    network = build_discriminator(variant, DiscriminatorConfig.cpu()).train()
    points, labels = box_clouds()
    optimiser = torch.optim.Adam(network.parameters(), lr=3e-3)
    losses = []
    for _ in range(150):
        optimiser.zero_grad()
        loss = torch.nn.functional.cross_entropy(network(points), labels)
        loss.backward()
        optimiser.step()
        losses.append(loss.item())
        # Stop once three steps in a row are below the bar: dropout makes single steps noisy.
        if len(losses) >= 3 and max(losses[-3:]) < 0.1:
            break
    assert max(losses[-3:]) < 0.1, f"{variant}: last losses {losses[-3:]}, first {losses[0]:.3f}"


@pytest.mark.parametrize("variant", ["ours", "pn2"])
def test_paper_preset_forward(variant):
    torch.manual_seed(0)
    network = build_discriminator(variant, DiscriminatorConfig.paper()).eval()
    with torch.no_grad():
        logits = network(random_placed(seeded(2), batch=2, points=640))
    assert logits.shape == (2, 2) and torch.isfinite(logits).all()
