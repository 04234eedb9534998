"""PointNet++ ops against their naive twins, their invariants, and the modules built on them."""

import pytest
import torch
from torch import nn

from stableplace.models.ops import (
    ball_query,
    ball_query_naive,
    farthest_point_sample,
    farthest_point_sample_naive,
    group_points,
    group_points_naive,
    inverse_distance_weights,
    pairwise_distance,
    square_distances,
    three_interpolate,
    three_interpolate_naive,
    three_nn,
    three_nn_naive,
)
from stableplace.models.pointnet2 import (
    FeaturePropagation,
    PointNet2Config,
    PointNet2Encoder,
    PointNet2PerPoint,
    SetAbstraction,
    SetAbstractionSpec,
)

SEEDS = [0, 1, 2]
BATCH, POINTS = 2, 200


def seeded(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def cloud(generator: torch.Generator, batch=BATCH, points=POINTS, dtype=torch.float64):
    """Random (B, N, 3) cloud in the unit cube; float64 so that both twins compute alike."""
    return torch.rand(batch, points, 3, generator=generator, dtype=dtype)


def tiny_config() -> PointNet2Config:
    """A fast network for 64-point clouds in the unit sphere."""
    return PointNet2Config(
        set_abstractions=(
            SetAbstractionSpec(32, 0.4, 16, (16, 16, 32)),
            SetAbstractionSpec(8, 0.8, 16, (32, 32, 64)),
            SetAbstractionSpec(None, None, None, (64, 64)),
        ),
        feature_propagations=((64,), (32,), (32, 16)),
    )


# --- ops against their naive twins -----------------------------------------------------

@pytest.mark.parametrize("seed", SEEDS)
def test_fps_matches_naive(seed):
    xyz = cloud(seeded(seed))
    for start in (0, 17, torch.tensor([5, 199])):
        fast = farthest_point_sample(xyz, 40, start_index=start)
        assert fast.dtype == torch.long
        assert torch.equal(fast, farthest_point_sample_naive(xyz, 40, start_index=start))


@pytest.mark.parametrize("seed", SEEDS)
def test_ball_query_matches_naive(seed):
    generator = seeded(seed)
    xyz, new_xyz = cloud(generator), cloud(generator, points=30)
    # A radius so small that some balls are empty exercises the nearest-point rule too.
    for radius, nsample in ((0.3, 16), (0.05, 4), (0.02, 8), (2.0, 250)):
        fast = ball_query(radius, nsample, xyz, new_xyz)
        assert fast.shape == (BATCH, 30, nsample)
        assert torch.equal(fast, ball_query_naive(radius, nsample, xyz, new_xyz))


@pytest.mark.parametrize("seed", SEEDS)
def test_square_distances_match_naive(seed):
    generator = seeded(seed)
    points, queries = cloud(generator), cloud(generator, points=30)
    naive = torch.tensor([[[_square_distance(q, p) for p in item_points] for q in item_queries]
                          for item_points, item_queries in zip(points.tolist(),
                                                               queries.tolist())],
                         dtype=torch.float64)
    torch.testing.assert_close(square_distances(queries, points), naive)
    torch.testing.assert_close(square_distances(queries, points),
                               pairwise_distance(queries, points).square())


def _square_distance(a, b) -> float:
    return sum((x - y) ** 2 for x, y in zip(a, b))


@pytest.mark.parametrize("seed", SEEDS)
def test_group_points_matches_naive(seed):
    generator = seeded(seed)
    features = torch.randn(BATCH, POINTS, 5, generator=generator)
    idx = torch.randint(POINTS, (BATCH, 7, 9), generator=generator)
    assert torch.equal(group_points(features, idx), group_points_naive(features, idx))


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("known_points", [1, 2, 50])
def test_three_nn_and_interpolate_match_naive(seed, known_points):
    generator = seeded(seed)
    unknown, known = cloud(generator), cloud(generator, points=known_points)
    dist, idx = three_nn(unknown, known)
    dist_naive, idx_naive = three_nn_naive(unknown, known)
    assert torch.equal(idx, idx_naive)
    torch.testing.assert_close(dist, dist_naive)
    features = torch.randn(BATCH, known_points, 6, generator=generator, dtype=torch.float64)
    weight = inverse_distance_weights(dist)
    torch.testing.assert_close(
        three_interpolate(features, idx, weight), three_interpolate_naive(features, idx, weight)
    )


# --- op invariants ---------------------------------------------------------------------

def min_pairwise_distance(points: torch.Tensor) -> float:
    distances = torch.cdist(points, points)
    distances.fill_diagonal_(float("inf"))
    return float(distances.min())


@pytest.mark.parametrize("seed", SEEDS)
def test_fps_invariants(seed):
    generator = seeded(seed)
    xyz = cloud(generator, dtype=torch.float32)
    picked = farthest_point_sample(xyz, 32, start_index=torch.tensor([3, 150]))
    assert picked[:, 0].tolist() == [3, 150]
    for b in range(BATCH):
        assert len(set(picked[b].tolist())) == 32
        random_subset = torch.randperm(POINTS, generator=generator)[:32]
        fps_spacing = min_pairwise_distance(xyz[b, picked[b]])
        assert fps_spacing >= min_pairwise_distance(xyz[b, random_subset])
    everything = farthest_point_sample(xyz, POINTS)
    assert torch.equal(everything.sort(dim=1).values, torch.arange(POINTS).expand(BATCH, -1))


def test_fps_generator_start_is_seeded_and_default_is_deterministic():
    xyz = cloud(seeded(0), dtype=torch.float32)
    assert farthest_point_sample(xyz, 10)[:, 0].tolist() == [0, 0]
    first = farthest_point_sample(xyz, 10, generator=seeded(5))
    again = farthest_point_sample(xyz, 10, generator=seeded(5))
    assert torch.equal(first, again)
    with pytest.raises(ValueError):
        farthest_point_sample(xyz, 10, start_index=1, generator=seeded(5))
    with pytest.raises(ValueError):
        farthest_point_sample(xyz, POINTS + 1)


def test_ball_query_within_radius_and_padding():
    xyz = cloud(seeded(3), dtype=torch.float32)
    new_xyz = xyz[:, :20]
    radius, nsample = 0.15, 8
    idx = ball_query(radius, nsample, xyz, new_xyz)
    neighbours = group_points(xyz, idx)  # (B, 20, K, 3), group_points checked separately
    assert bool(((neighbours - new_xyz[:, :, None]).norm(dim=-1) <= radius + 1e-6).all())
    inside = (pairwise_distance(new_xyz, xyz) <= radius).sum(-1)
    for b in range(BATCH):
        for s in range(20):
            found = min(int(inside[b, s]), nsample)
            row = idx[b, s].tolist()
            assert row[:found] == sorted(row[:found])  # first found, in index order
            assert row[found:] == [row[0]] * (nsample - found)


def test_ball_query_empty_ball_takes_nearest_point():
    xyz = torch.tensor([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 3.0, 0.0]]])
    new_xyz = torch.tensor([[[0.9, 0.2, 0.0], [0.05, 0.0, 0.0]]])
    idx = ball_query(0.1, 3, xyz, new_xyz)
    assert idx.tolist() == [[[1, 1, 1], [0, 0, 0]]]


def test_three_interpolate_reproduces_linear_function_at_coarse_points():
    generator = seeded(4)
    known = cloud(generator, points=40, dtype=torch.float32)
    slope = torch.randn(3, 2, generator=generator)
    features = known @ slope + 0.5  # a linear function of position
    unknown = known[:, torch.randperm(40, generator=generator)[:15]]
    dist, idx = three_nn(unknown, known)
    weight = inverse_distance_weights(dist)
    torch.testing.assert_close(weight.sum(-1), torch.ones(BATCH, 15))
    torch.testing.assert_close(three_interpolate(features, idx, weight), unknown @ slope + 0.5)


# --- modules ---------------------------------------------------------------------------

def test_module_shapes():
    generator = seeded(6)
    xyz = torch.rand(3, 100, 3, generator=generator)
    features = torch.randn(3, 100, 4, generator=generator)
    new_xyz, new_features = SetAbstraction(20, 0.3, 8, 4, [8, 16])(xyz, features)
    assert new_xyz.shape == (3, 20, 3) and new_features.shape == (3, 20, 16)
    origin, pooled = SetAbstraction(None, None, None, 4, [8, 12], group_all=True)(xyz, features)
    assert torch.equal(origin, torch.zeros(3, 1, 3)) and pooled.shape == (3, 1, 12)
    propagated = FeaturePropagation(16 + 4, [10])(xyz, new_xyz, features, new_features)
    assert propagated.shape == (3, 100, 10)
    encoder = PointNet2Encoder(4, tiny_config())
    assert encoder(xyz, features).shape == (3, encoder.out_channels) == (3, 64)
    per_point = PointNet2PerPoint(4, tiny_config())
    assert per_point(xyz, features).shape == (3, 100, per_point.out_channels) == (3, 100, 16)
    assert PointNet2PerPoint().out_channels == 64
    assert PointNet2Encoder(0, PointNet2Config.paper()).out_channels == 1024


def test_per_point_network_keeps_input_order():
    """Outputs follow their points under a permutation that leaves every grouping unchanged.

    FPS is order-dependent only through its start (kept in place here: point 0) and ties;
    ball queries only when a ball holds more than nsample points, so nsample covers the cloud.
    """
    generator = seeded(7)
    xyz = torch.rand(1, 100, 3, generator=generator)
    config = PointNet2Config(
        set_abstractions=(
            SetAbstractionSpec(30, 0.3, 100, (16,)),
            SetAbstractionSpec(10, 0.6, 30, (16,)),
            SetAbstractionSpec(None, None, None, (16,)),
        ),
        feature_propagations=((16,), (16,), (8,)),
    )
    net = PointNet2PerPoint(0, config).eval()  # batch statistics would couple the points
    order = torch.cat([torch.zeros(1, dtype=torch.long),
                       1 + torch.randperm(99, generator=generator)])
    with torch.no_grad():
        out, permuted = net(xyz), net(xyz[:, order])
    torch.testing.assert_close(permuted, out[:, order])


@pytest.mark.parametrize("network", [PointNet2Encoder, PointNet2PerPoint])
def test_gradients_reach_features_and_every_parameter(network):
    generator = seeded(8)
    xyz = torch.rand(2, 64, 3, generator=generator)
    features = torch.randn(2, 64, 3, generator=generator, requires_grad=True)
    net = network(3, tiny_config())
    out = net(xyz, features)
    (out * torch.randn(out.shape, generator=generator)).sum().backward()
    assert features.grad is not None and torch.isfinite(features.grad).all()
    assert bool((features.grad != 0).any())
    for name, parameter in net.named_parameters():
        assert parameter.grad is not None, name
        assert torch.isfinite(parameter.grad).all(), name


def sphere_and_box_clouds(generator: torch.Generator, per_class=2, points=64):
    """Points on a unit sphere (label 0) and on the surface of a cube (label 1)."""
    clouds, labels = [], []
    for _ in range(per_class):
        sphere = torch.randn(points, 3, generator=generator)
        clouds.append(sphere / sphere.norm(dim=1, keepdim=True))
        box = torch.rand(points, 3, generator=generator) * 2 - 1
        face_axis = torch.randint(3, (points,), generator=generator)
        box[torch.arange(points), face_axis] = torch.sign(box[torch.arange(points), face_axis])
        clouds.append(box * 0.6)
        labels += [0, 1]
    return torch.stack(clouds), torch.tensor(labels)


def test_encoder_overfits_two_shapes():
    xyz, labels = sphere_and_box_clouds(seeded(9))
    # nn.Module initialisation draws from the global generator: seed it without leaking.
    with torch.random.fork_rng():
        torch.manual_seed(0)
        encoder = PointNet2Encoder(0, tiny_config())
        head = nn.Linear(encoder.out_channels, 2)
    optimiser = torch.optim.Adam([*encoder.parameters(), *head.parameters()], lr=1e-2)
    for _ in range(150):
        loss = nn.functional.cross_entropy(head(encoder(xyz)), labels)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        if loss.item() < 0.01:
            break
    assert loss.item() < 0.05


# --- CUDA ------------------------------------------------------------------------------

@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_ops_on_cuda_match_cpu():
    generator = seeded(10)
    xyz = torch.rand(2, 500, 3, generator=generator)
    features = torch.randn(2, 500, 8, generator=generator)
    cuda = torch.device("cuda")
    picked = farthest_point_sample(xyz, 64)
    assert torch.equal(farthest_point_sample(xyz.to(cuda), 64).cpu(), picked)
    # A CPU generator can seed a CUDA run, and gives the same starts.
    assert torch.equal(
        farthest_point_sample(xyz.to(cuda), 64, generator=seeded(1)).cpu(),
        farthest_point_sample(xyz, 64, generator=seeded(1)),
    )
    centres = xyz[:, picked[0]]
    idx = ball_query(0.2, 16, xyz, centres)
    assert torch.equal(ball_query(0.2, 16, xyz.to(cuda), centres.to(cuda)).cpu(), idx)
    torch.testing.assert_close(
        group_points(features.to(cuda), idx.to(cuda)).cpu(), group_points(features, idx)
    )
    dist, nn_idx = three_nn(xyz, centres)
    dist_cuda, nn_idx_cuda = three_nn(xyz.to(cuda), centres.to(cuda))
    assert torch.equal(nn_idx_cuda.cpu(), nn_idx)
    torch.testing.assert_close(dist_cuda.cpu(), dist)
    coarse = features[:, :64]
    weight = inverse_distance_weights(dist)
    torch.testing.assert_close(
        three_interpolate(coarse.to(cuda), nn_idx_cuda, weight.to(cuda)).cpu(),
        three_interpolate(coarse, nn_idx, weight),
    )


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_networks_and_ball_query_memory_on_cuda():
    cuda = torch.device("cuda")
    generator = seeded(11)
    xyz = torch.rand(16, 2048, 3, generator=generator).to(cuda)
    torch.cuda.synchronize()
    torch.cuda.reset_peak_memory_stats()
    before = torch.cuda.memory_allocated()
    ball_query(0.2, 32, xyz, xyz[:, :512])
    torch.cuda.synchronize()
    assert torch.cuda.max_memory_allocated() - before < 1e9
    net = PointNet2PerPoint(0, PointNet2Config.cpu()).to(cuda)
    out = net(xyz[:, :1024])
    out.sum().backward()
    assert out.shape == (16, 1024, 64) and torch.isfinite(out).all()
