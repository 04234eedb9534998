"""The fast prediction path against its naive twins, on a real observed cloud.

The predictor runs prediction copies of R and D (batch norms folded, shared MLPs as matrix
products: stableplace.models.inference), samples and groups G's rotated copies of the
cloud once (``rigid``), builds D's inputs in one batched call and scores every candidate
in one pass. Each piece is checked against the plain per-item computation here. Float
rounding is all that may differ; D's farthest point sampling over its regular table grid
can turn a last-bit change of its input into another sample (and another score), so D's
inputs are built bit for bit as training builds them, and the end-to-end twin below uses a
smooth scorer where it compares R's candidates.
"""

import time

import numpy as np
import pytest
import torch
from torch import nn

from stableplace.console import StatusLine, status
from stableplace.dataset.samples import placed_input, placed_inputs
from stableplace.errors import StableplaceError
from stableplace.geometry.planes import align_plane_to_table
from stableplace.models.inference import for_inference
from stableplace.models.losses import refined_plane_vector
from stableplace.models.pointnet2 import SetAbstraction, shared_mlp_2d
from stableplace.objects.catalog import make_part
from stableplace.observation import observe
from stableplace.predict import Pipeline, PredictConfig
from stableplace.predict.filters import prefer_higher_score
from stableplace.predict.orientations import (
    limit_correction,
    lowest_point_plane,
    rest_on_lowest_point,
)
from stableplace.threads import free_cores, resolve_threads, usable_cores
from stableplace.weights import load_pipeline

TOLERANCE = 1e-4


@pytest.fixture(scope="module")
def stages():
    return load_pipeline()


@pytest.fixture(scope="module")
def real(stages):
    """A T-nut observed by the default cameras, G's distinct orientations of it."""
    cloud, _ = observe(make_part("t_nut", 0, "test"), seed=0)
    pipeline = Pipeline(stages)
    inputs = pipeline.normalised_input(cloud)
    rotations = pipeline.generate_distinct(inputs.points)
    return cloud, inputs, rotations


def _random_batch_norms(network: nn.Module, seed: int) -> nn.Module:
    """Non-trivial running statistics and affine parameters, so folding has work to do."""
    generator = torch.Generator().manual_seed(seed)
    for module in network.modules():
        if isinstance(module, (nn.BatchNorm1d, nn.BatchNorm2d)):
            count = module.num_features
            module.running_mean.copy_(torch.randn(count, generator=generator) * 0.3)
            module.running_var.copy_(torch.rand(count, generator=generator) + 0.5)
            module.weight.data.copy_(torch.rand(count, generator=generator) + 0.5)
            module.bias.data.copy_(torch.randn(count, generator=generator) * 0.2)
    return network.eval()


# -- prediction copies --------------------------------------------------------------------
def test_a_prediction_copy_of_a_set_abstraction_is_the_set_abstraction():
    torch.manual_seed(0)  # the layers' initial weights
    level = _random_batch_norms(SetAbstraction(64, 0.3, 16, 2, (16, 24, 32)), 1)
    copy = for_inference(level)
    generator = torch.Generator().manual_seed(0)
    xyz = torch.rand(5, 300, 3, generator=generator) * 2 - 1
    features = torch.rand(5, 300, 2, generator=generator)
    with torch.no_grad():
        centres, expected = level(xyz, features)
        copy_centres, got = copy(xyz, features)
    assert torch.equal(centres, copy_centres)
    assert torch.allclose(got, expected, atol=TOLERANCE, rtol=TOLERANCE)
    assert not any(isinstance(m, nn.BatchNorm2d) for m in copy.modules())
    assert any(isinstance(m, nn.BatchNorm2d) for m in level.modules())  # original untouched


def test_a_prediction_copy_of_a_plain_sequence_folds_into_its_convolutions():
    torch.manual_seed(1)
    sequence = _random_batch_norms(nn.Sequential(
        nn.Conv2d(4, 8, 3, padding=1, bias=False), nn.BatchNorm2d(8), nn.ReLU(),
        nn.Conv2d(8, 6, 1, stride=2), nn.BatchNorm2d(6)), 2)
    mlp = _random_batch_norms(shared_mlp_2d(4, (8, 6)), 3)
    images = torch.randn(3, 4, 10, 10, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        for network in (sequence, mlp):
            got = for_inference(network)(images)
            assert torch.allclose(got, network(images), atol=TOLERANCE, rtol=TOLERANCE)


def test_prediction_copies_of_the_bundled_networks_compute_them(stages, real):
    _, inputs, rotations = real
    turned = inputs.points[None] @ rotations[:6].transpose(1, 2)
    _, _, placed = Pipeline(stages).place(inputs.points, rotations[:6], refine=False)
    d_input = torch.as_tensor(placed_inputs(placed.numpy()), dtype=torch.float32)
    pn2 = load_pipeline(discriminator="discriminator_pn2").discriminator
    before = {k: v.clone() for k, v in stages.refiner.state_dict().items()}
    with torch.no_grad():
        for network, x in ((stages.refiner, turned), (stages.discriminator, d_input),
                           (pn2, d_input)):
            got, expected = for_inference(network)(x), network(x)
            assert torch.allclose(got, expected, atol=TOLERANCE, rtol=TOLERANCE)
    after = stages.refiner.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)      # weights untouched


# -- R on G's rotated copies: sampled once ------------------------------------------------
def test_rigid_refinement_equals_the_refinement_of_each_copy_alone(stages, real):
    _, inputs, rotations = real
    turned = inputs.points[None] @ rotations.transpose(1, 2)
    batched = Pipeline(stages).refined_planes(turned)
    with torch.no_grad():
        alone = torch.cat([refined_plane_vector(one[None], stages.refiner(one[None]))
                           for one in turned])
    assert len(turned) >= 32
    assert torch.allclose(batched, alone, atol=TOLERANCE)


def test_rigid_batches_refuse_a_random_sampling_start(stages, real):
    _, inputs, rotations = real
    turned = inputs.points[None] @ rotations[:2].transpose(1, 2)
    with pytest.raises(ValueError, match="rigid"):
        stages.refiner.backbone(turned, generator=torch.Generator().manual_seed(0),
                                rigid=True)


# -- D's inputs ---------------------------------------------------------------------------
def test_batched_inputs_of_d_are_the_per_cloud_inputs_bit_for_bit(stages, real):
    _, inputs, rotations = real
    _, _, placed = Pipeline(stages).place(inputs.points, rotations, refine=False)
    rng = np.random.default_rng(0)
    clouds = [placed.numpy(), rng.normal(size=(7, 50, 3)) + [0, 0, 3],
              rng.normal(size=(3, 40, 3)).astype(np.float32)]
    for batch in clouds:
        for side in (4, 16):
            expected = np.stack([placed_input(cloud, side) for cloud in batch])
            got = placed_inputs(batch, side)
            assert got.shape == expected.shape and np.array_equal(got, expected)
    with pytest.raises(ValueError, match="M, N, 3"):
        placed_inputs(placed[0].numpy())


# -- the whole candidate stage against the per-item path ----------------------------------
def _smooth_score(placed: torch.Tensor) -> torch.Tensor:
    """A scorer continuous in the placed cloud (unlike D, see the module docstring)."""
    return torch.sigmoid(4.0 - 3.0 * placed[..., 2].mean(dim=-1))


def _candidates_per_item(stages, config, inputs, rotations, poses, score):
    """The candidate stage one orientation at a time: the original networks, no shared
    sampling, one scorer call per placed cloud. (rotation, height, score) per candidate;
    ``rotations`` may be empty (the hull proposals alone)."""
    points = inputs.points

    def place(rotation, refine):
        turned = points[None] @ rotation[None].transpose(1, 2)
        if refine:
            plane = refined_plane_vector(turned, stages.refiner(turned))
            plane = limit_correction(plane, turned, config.max_correction_deg)
        else:
            plane = lowest_point_plane(turned)
        placed, align, translation = align_plane_to_table(turned, plane)
        placed, translation = rest_on_lowest_point(placed, translation)
        return align @ rotation[None], translation, placed

    out = []
    with torch.no_grad():
        for rotation in rotations:
            refined, plain = place(rotation, True), place(rotation, False)
            refined = (*refined[:2], score(refined[2]))
            plain = (*plain[:2], score(plain[2]))
            total, translation, best = prefer_higher_score(refined, plain)
            out.append((total[0], translation[0, 2], best[0]))
        hull = torch.as_tensor(np.stack([p.rotation for p in poses[:config.hull_proposals]]),
                               dtype=torch.float32)
        for rotation in hull:
            total, translation, placed = place(rotation, False)
            out.append((total[0], translation[0, 2], score(placed)[0]))
    return out


@pytest.mark.parametrize("scorer", ["smooth", "discriminator"])
def test_one_pass_candidates_equal_the_per_item_path_on_a_real_cloud(stages, real, scorer):
    cloud, inputs, _ = real
    # 16 orientations: the per-item path is slow, and batching starts at two.
    pipeline = Pipeline(stages, PredictConfig(max_orientations=16),
                        score=_smooth_score if scorer == "smooth" else None)
    candidates = pipeline.candidates(cloud)
    rotations = pipeline.distinct(candidates.raw)
    if scorer == "smooth":
        score = _smooth_score
    else:
        def score(placed):
            x = torch.as_tensor(placed_input(placed[0].numpy(), stages.plane_side),
                                dtype=torch.float32)[None]
            return stages.discriminator.score(stages.discriminator(x))
    # With D, only the hull proposals' clouds do not pass through R: the same bits in, the
    # same score out up to D's folding. R's last-bit differences reach D's sampling (module
    # docstring), and D's score picks R's or G's orientation, so R's candidates are
    # compared with the smooth scorer.
    compared = candidates.all if scorer == "smooth" else candidates.hull
    naive = _candidates_per_item(stages, pipeline.config, inputs,
                                 rotations if scorer == "smooth" else rotations[:0],
                                 candidates.poses, score)
    assert len(compared) == len(naive) >= (len(rotations) + 3 if scorer == "smooth" else 3)
    for placement, (total, height, expected) in zip(compared, naive):
        assert np.allclose(placement.rotation, total.numpy(), atol=TOLERANCE)
        assert abs(placement.position[2] - inputs.radius * float(height)) < 1e-6
        assert abs(placement.score - float(expected)) < TOLERANCE


# -- threads ------------------------------------------------------------------------------
def test_thread_counts_resolve_from_the_free_cores():
    assert resolve_threads(3) == 3
    assert free_cores(load=0.0) == usable_cores()
    assert free_cores(load=1000.0) == 1
    assert 1 <= resolve_threads(0) <= usable_cores()
    assert resolve_threads(0, sharers=1000) == 1
    with pytest.raises(StableplaceError, match="--threads"):
        resolve_threads(-1)


# -- status line --------------------------------------------------------------------------
def test_the_status_line_is_silent_off_a_terminal(capsys):
    with status("working", delay_s=0.0) as line:
        time.sleep(0.2)
        line.update("still working")
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == ""


def test_the_status_line_shows_after_its_delay_and_goes_with_its_block():
    quick = StatusLine("quick", enabled=True, delay_s=0.1)
    quick._start()
    quick._close()                       # before the delay: never shown
    time.sleep(0.3)
    assert quick._progress is None
    slow = StatusLine("slow", enabled=True, delay_s=0.05)
    slow._start()
    deadline = time.monotonic() + 5.0
    while slow._progress is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert slow._progress is not None
    slow.update("slower")
    assert slow._progress.tasks[0].description == "slower"
    slow._close()
    assert slow._progress is None


def test_a_prediction_is_the_same_on_one_thread_and_on_two(stages, real):
    """R and D run in shares on Python threads (models.inference.map_batches), G on one
    torch thread: the thread count changes the speed, not the placements."""
    cloud, _, _ = real
    pipeline = Pipeline(stages, PredictConfig(max_orientations=40))
    threads = torch.get_num_threads()
    results = []
    try:
        for count in (1, 2):
            torch.set_num_threads(count)
            prediction = pipeline.predict(cloud)
            results.append([(p.rotation, p.position, p.score)
                            for p in prediction.placements + prediction.rejected])
            assert torch.get_num_threads() == count        # restored after the shares
    finally:
        torch.set_num_threads(threads)
    one, two = results
    assert len(one) == len(two) > 0
    for (r1, t1, s1), (r2, t2, s2) in zip(one, two):
        assert np.array_equal(r1, r2) and np.array_equal(t1, t2) and s1 == s2
