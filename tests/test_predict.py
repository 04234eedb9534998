"""The prediction pipeline's geometry, with untrained networks (weights are irrelevant here)."""

import numpy as np
import pytest
import torch

from stableplace.geometry.pointcloud import PointCloud
from stableplace.geometry.rotations import rotation_about_z
from stableplace.predict import (
    Pipeline,
    PredictConfig,
    gravity_directions,
    limit_correction,
    prefer_higher_score,
    prune_orientations,
    rest_on_lowest_point,
)
from stableplace.training.stages import make_stage
from stableplace.weights import LearnedStages


@pytest.fixture(scope="module")
def untrained():
    torch.manual_seed(0)
    models = {name: make_stage(name).build_model("cpu").eval()
              for name in ("generator", "refiner", "discriminator")}
    return LearnedStages(folders={}, points=256, **models)


@pytest.fixture(scope="module")
def box_cloud():
    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 1, (256, 3)) * [0.01, 0.015, 0.025]
    # Points on the surface of a box resting on the table, xy away from the origin.
    axis = rng.integers(0, 3, len(points))
    points[np.arange(len(points)), axis] = np.sign(rng.standard_normal(len(points))) * \
        np.array([0.01, 0.015, 0.025])[axis]
    return PointCloud(points + [0.3, -0.1, 0.025])


def test_rest_on_lowest_point_touches_the_table_and_keeps_the_shape():
    generator = torch.Generator().manual_seed(3)
    placed = torch.randn(5, 100, 3, generator=generator)
    translation = torch.randn(5, 3, generator=generator)
    rested, moved = rest_on_lowest_point(placed, translation)
    assert torch.allclose(rested[..., 2].min(dim=-1).values, torch.zeros(5), atol=1e-6)
    shift = rested - placed          # a pure vertical shift, the same for every point
    assert torch.allclose(shift[..., :2], torch.zeros_like(shift[..., :2]))
    assert torch.allclose(shift[..., 2], shift[:, :1, 2].expand(-1, 100), atol=1e-6)
    assert torch.allclose(moved - translation, shift[:, 0], atol=1e-6)


def test_limit_correction_keeps_small_tilts_and_drops_wild_ones():
    turned = torch.randn(2, 50, 3, generator=torch.Generator().manual_seed(4))
    small = torch.tensor([np.sin(np.deg2rad(10)), 0.0, -np.cos(np.deg2rad(10))]) * 0.4
    wild = torch.tensor([np.sin(np.deg2rad(50)), 0.0, -np.cos(np.deg2rad(50))]) * 0.4
    plane = limit_correction(torch.stack([small, wild]).float(), turned, max_deg=30.0)
    assert torch.allclose(plane[0], small.float())
    # The wild one becomes the horizontal plane through the lowest point: no tilt at all.
    assert torch.allclose(plane[1], torch.tensor([0.0, 0.0, float(turned[1, :, 2].min())]))


def _random_rotations(count: int, seed: int) -> torch.Tensor:
    rotations = torch.linalg.qr(torch.randn(count, 3, 3,
                                            generator=torch.Generator().manual_seed(seed)))[0]
    return rotations * torch.det(rotations)[:, None, None]


def test_pruning_drops_yaw_copies_and_keeps_distinct_gravity_directions():
    rotations = _random_rotations(40, 1)
    yawed = torch.stack([torch.as_tensor(rotation_about_z(a), dtype=torch.float32)
                         for a in np.linspace(0.3, 6.0, 40)]) @ rotations
    both = torch.cat([rotations, yawed])
    keep = prune_orientations(both, min_deg=2.0, max_count=1000)
    down = gravity_directions(both[keep])
    angles = torch.rad2deg(torch.arccos((down @ down.T).clamp(-1, 1))) + torch.eye(len(keep)) * 999
    assert angles.min() >= 2.0
    # A yaw leaves the gravity direction alone: each yawed copy is pruned, the rest are
    # random (> 2° apart with this seed) and kept.
    assert len(keep) == 40


def test_pruning_is_a_greedy_pass_in_order_up_to_max_count():
    rotations = _random_rotations(300, 2)
    keep = prune_orientations(rotations, min_deg=20.0, max_count=30)
    down = gravity_directions(rotations)
    naive = []   # the same pass, written out
    for index in range(300):
        angles = [np.degrees(np.arccos(np.clip(float(down[index] @ down[k]), -1, 1)))
                  for k in naive]
        if len(naive) < 30 and all(a >= 20.0 for a in angles):
            naive.append(index)
    assert keep.tolist() == naive and len(naive) == 30


@pytest.mark.parametrize("refine", [False, True])
def test_placements_move_the_cloud_onto_the_table(untrained, box_cloud, refine):
    config = PredictConfig(noises=32, score_threshold=0.0)
    prediction = Pipeline(untrained, config, refine=refine).predict(box_cloud)
    placements = prediction.placements + prediction.rejected
    assert placements and prediction.centroid.shape == (3,)
    for p in placements:
        assert np.allclose(p.rotation @ p.rotation.T, np.eye(3), atol=1e-5)
        moved = (box_cloud.points - prediction.centroid) @ p.rotation.T + p.position
        assert np.allclose(moved.mean(axis=0)[:2], box_cloud.points.mean(axis=0)[:2])
        if not refine:
            # G + D ablation: the lowest point (all 256 are fed) touches the table.
            assert abs(moved[:, 2].min()) < 1e-6
    assert {p.type for p in prediction.placements} == set(range(len(prediction.types())))


def test_prefer_higher_score_takes_each_orientation_from_the_higher_scored_side():
    generator = torch.Generator().manual_seed(5)
    refined = (torch.randn(6, 3, 3, generator=generator), torch.randn(6, 3, generator=generator),
               torch.rand(6, generator=generator))
    unrefined = (torch.randn(6, 3, 3, generator=generator),
                 torch.randn(6, 3, generator=generator), torch.rand(6, generator=generator))
    rotations, translations, scores = prefer_higher_score(refined, unrefined)
    assert torch.equal(scores, torch.maximum(refined[2], unrefined[2]))
    for i in range(6):
        side = unrefined if unrefined[2][i] > refined[2][i] else refined
        assert torch.equal(rotations[i], side[0][i]) and torch.equal(translations[i], side[1][i])


def test_pipeline_keeps_the_better_scored_of_refined_and_unrefined(untrained, box_cloud):
    def scores_by_orientation(pipeline):
        prediction = pipeline.predict(box_cloud)
        return {p.generated.tobytes(): p.score
                for p in prediction.placements + prediction.rejected}

    # Every tilt of the untrained R is kept, so the two sides differ.
    config = PredictConfig(noises=32, score_threshold=0.0, max_correction_deg=180.0)
    both = scores_by_orientation(Pipeline(untrained, config))
    refined = scores_by_orientation(
        Pipeline(untrained, PredictConfig(**{**config.__dict__,
                                             "unrefined_when_preferred": False})))
    plain = scores_by_orientation(Pipeline(untrained, config, refine=False))
    assert both.keys() == refined.keys() == plain.keys()
    assert all(np.isclose(both[k], max(refined[k], plain[k]), atol=1e-6) for k in both)
    # The untrained D does not always prefer the same side.
    assert any(plain[k] > refined[k] for k in both) and any(refined[k] > plain[k] for k in both)


def test_predict_cli_on_a_mesh_with_verification_and_on_a_cloud(weights_folder, solids,
                                                                tmp_path):
    import json
    import subprocess
    import sys

    from stableplace.geometry.cloud_io import write_cloud
    from stableplace.observation import observe
    mesh = tmp_path / "box.obj"
    solids["box"].mesh.export(mesh)
    cli = [sys.executable, "-m", "stableplace", "predict"]
    common = ["--weights", str(weights_folder), "--noises", "24", "--threshold", "0"]
    out = tmp_path / "placements.json"
    result = subprocess.run([*cli, str(mesh), *common, "--verify", "-o", str(out)],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    data = json.loads(out.read_text())
    assert data["placements"] and data["types"]
    for entry in data["placements"]:
        assert {"rotation", "position", "score", "type", "stable"} <= set(entry)
        assert np.allclose(np.linalg.det(entry["rotation"]), 1.0, atol=1e-5)
    cloud, _ = observe(solids["box"])
    ply = tmp_path / "box.ply"
    write_cloud(cloud, ply)
    printed = subprocess.run([*cli, str(ply), *common, "--json"], capture_output=True,
                             text=True)
    assert printed.returncode == 0, printed.stderr
    assert "stable" not in json.loads(printed.stdout)["placements"][0]
    npy = tmp_path / "box.npy"
    np.save(npy, cloud.points)
    urdf = tmp_path / "box.urdf"
    urdf.write_text('<robot name="box"><link name="base"><collision><geometry>'
                    '<mesh filename="box.obj" scale="1 1 1"/></geometry></collision>'
                    '</link></robot>')
    for source in (npy, urdf):
        other = subprocess.run([*cli, str(source), *common, "--json"], capture_output=True,
                               text=True)
        assert other.returncode == 0, other.stderr
        assert json.loads(other.stdout)["placements"]
    refused = subprocess.run([*cli, str(ply), *common, "--verify"], capture_output=True,
                             text=True)
    assert refused.returncode == 2 and refused.stderr.startswith("error:")
    missing = subprocess.run([*cli, str(ply), "--weights", str(tmp_path)],
                             capture_output=True, text=True)
    assert missing.returncode == 2 and "no trained" in missing.stderr


def _lying(roll_deg: float) -> np.ndarray:
    """A z-axis cylinder laid on its side (axis along world x), rolled about its axis."""
    from scipy.spatial.transform import Rotation
    return (Rotation.from_euler("y", 90, degrees=True)
            * Rotation.from_euler("z", roll_deg, degrees=True)).as_matrix()


def test_cloud_comparer_merges_a_pins_rolls_and_keeps_a_boxs_faces():
    import trimesh

    from stableplace.dataset.types import ShapeComparer
    rng = np.random.default_rng(0)
    pin = trimesh.creation.cylinder(radius=0.005, height=0.04, sections=48)
    pin_cloud = pin.sample(3000, seed=1)
    comparer = ShapeComparer.of_cloud(pin_cloud, rng)
    lying = [comparer.signature(_lying(roll)) for roll in (0, 40, 130)]
    standing = comparer.signature(np.eye(3))
    assert comparer.same(lying[0], lying[1]) and comparer.same(lying[0], lying[2])
    assert not comparer.same(lying[0], standing)
    box_cloud = trimesh.creation.box((0.02, 0.03, 0.05)).sample(3000, seed=2)
    box = ShapeComparer.of_cloud(box_cloud, rng)
    faces = [box.signature(r) for r in (np.eye(3), _lying(0), _lying(90))]
    assert not any(box.same(faces[i], faces[j]) for i in range(3) for j in range(i))
    # The opposite face of a box is the same shape turned.
    flipped = box.signature(np.diag([1.0, -1.0, -1.0]))
    assert box.same(faces[0], flipped)


def test_predicted_types_merge_symmetric_clusters_into_one_type(untrained):
    import trimesh

    from stableplace.predict import Placement
    pin = trimesh.creation.cylinder(radius=0.005, height=0.04, sections=48)
    points = pin.sample(3000, seed=1) + [0.1, 0.0, 0.005]
    centroid = points.mean(axis=0)
    rotations = [_lying(roll) for roll in (0, 60, 120, 180)] + [np.eye(3)]
    scores = [0.99, 0.98, 0.97, 0.96, 0.95]
    placements = [Placement(r, np.zeros(3), s, -1, r) for r, s in zip(rotations, scores)]
    pipeline = Pipeline(untrained)
    prediction = pipeline.select(placements, centroid, points)
    assert [p.type for p in prediction.placements] == [0, 0, 0, 0, 1]
    types = prediction.types()
    assert len(types) == 2 and len(types[0]["downs"]) == 4 and len(types[1]["downs"]) == 1
    # Without the cloud every cluster is its own type (gravity directions differ).
    alone = pipeline.select([Placement(r, np.zeros(3), s, -1, r)
                             for r, s in zip(rotations, scores)], centroid)
    assert len(alone.types()) == 5


def test_a_half_seen_pins_rolls_are_one_type_by_its_axis(untrained):
    """A pin lying on the table shows its top half only: its clouds rolled by 130° do not
    coincide, but the cloud is a body of revolution, and both rolls lie at 90° to its
    axis. Standing on an end is another type; a box gets no axis."""
    import trimesh

    from stableplace.predict import Placement
    pin = trimesh.creation.cylinder(radius=0.004, height=0.03, sections=64)
    points, faces = trimesh.sample.sample_surface(pin, 4000, seed=3)
    lying = _lying(0)
    seen = (pin.face_normals[faces] @ lying.T)[:, 2] > -0.2
    cloud = points[seen] @ lying.T + [0.1, 0.0, 0.004]
    centroid = cloud.mean(axis=0)
    # Placements turn the observed (lying) cloud: a roll about world x keeps it lying.
    rotations = [np.eye(3), _lying(130) @ lying.T, _lying(0).T]
    placements = [Placement(r, np.zeros(3), s, -1, r) for r, s in
                  zip(rotations, [0.99, 0.98, 0.97])]
    prediction = Pipeline(untrained).select(placements, centroid, cloud)
    assert prediction.axis is not None
    assert [p.type for p in prediction.placements] == [0, 0, 1]
    off = Pipeline(untrained, PredictConfig(revolution_merge_deg=0.0)).select(
        [Placement(r, np.zeros(3), s, -1, r) for r, s in zip(rotations, [0.99, 0.98, 0.97])],
        centroid, cloud)
    assert off.axis is None and [p.type for p in off.placements] == [0, 1, 2]
    box = trimesh.creation.box((0.02, 0.03, 0.05)).sample(3000, seed=2)
    assert Pipeline(untrained).select(
        [Placement(r, np.zeros(3), s, -1, r) for r, s in zip(rotations, [0.99, 0.98, 0.97])],
        box.mean(axis=0), box).axis is None


def test_placements_off_every_hull_pose_of_the_cloud_disagree_with_it():
    """A box cloud: resting on any face agrees with its hull; tilted 30° onto an edge,
    or 12° off a face, it does not; within 10° of a face it does."""
    from scipy.spatial.transform import Rotation

    from stableplace.geometry.stable_poses import cloud_hull_poses
    from stableplace.predict import Placement, agrees_with_cloud_hull
    rng = np.random.default_rng(0)
    size = np.array([0.04, 0.03, 0.02])
    points = rng.uniform(-size / 2, size / 2, (3000, 3))
    axis = rng.integers(0, 3, len(points))
    points[np.arange(len(points)), axis] = np.sign(rng.standard_normal(len(points))) * \
        size[axis] / 2
    centroid = points.mean(axis=0)

    def placement(rotvec_deg):
        rotation = Rotation.from_rotvec(np.deg2rad(rotvec_deg)).as_matrix()
        return Placement(rotation, np.zeros(3), 1.0, -1, rotation)

    faces = [placement([0, 0, 0]), placement([90, 0, 0]), placement([0, 90, 0]),
             placement([180, 0, 0])]
    off = [placement([30, 0, 0]), placement([0, 45, 0]), placement([12, 0, 0])]
    near = [placement([7, 0, 0]), placement([90, 0, 6])]
    poses = cloud_hull_poses(points, centroid)
    agree = agrees_with_cloud_hull(faces + off + near, poses, 10.0)
    assert agree.tolist() == [True] * 4 + [False] * 3 + [True] * 2
    # A flat cloud has no hull poses and vetoes nothing.
    assert cloud_hull_poses(points * [1, 1, 0], centroid) == []
    assert agrees_with_cloud_hull(off, [], 10.0).all()


def test_select_drops_placements_off_the_cloud_hull_unless_none_is_on_it(untrained,
                                                                          box_cloud):
    from scipy.spatial.transform import Rotation

    from stableplace.predict import Placement

    def placements(*degrees):
        rotations = [Rotation.from_rotvec(np.deg2rad([d, 0, 0])).as_matrix() for d in degrees]
        return [Placement(r, np.zeros(3), 0.99 - 0.01 * k, -1, r)
                for k, r in enumerate(rotations)]

    points, centroid = box_cloud.points, box_cloud.points.mean(axis=0)
    pipeline = Pipeline(untrained)
    prediction = pipeline.select(placements(0, 30, 90), centroid, points)
    assert [round(p.score, 2) for p in prediction.placements] == [0.99, 0.97]
    assert [round(p.score, 2) for p in prediction.rejected] == [0.98]     # propped at 30°
    # Nothing on a hull pose: the veto keeps D's placements rather than none.
    assert len(pipeline.select(placements(30, 45), centroid, points).placements) == 2
    off = Pipeline(untrained, PredictConfig(hull_agreement_deg=0.0))
    assert len(off.select(placements(0, 30, 90), centroid, points).placements) == 3


def test_hull_candidates_rest_each_stable_face_of_the_cloud_on_the_table(untrained, box_cloud):
    """A box cloud's hull has 6 stable faces; capped at 4 proposals, the 4 most probable
    are placed with their gravity direction unchanged and their lowest point on z = 0."""
    from itertools import product

    from stableplace.geometry.stable_poses import cloud_hull_poses
    corners = np.array(list(product((-1, 1), repeat=3))) * [0.01, 0.015, 0.025]
    box_cloud = PointCloud(np.vstack([box_cloud.points, corners + [0.3, -0.1, 0.025]]))
    points, centroid = box_cloud.points, box_cloud.points.mean(axis=0)
    poses = cloud_hull_poses(points, centroid)
    assert len(poses) == 6
    assert [p.probability for p in poses] == sorted((p.probability for p in poses),
                                                    reverse=True)
    pipeline = Pipeline(untrained, PredictConfig(hull_proposals=4))
    inputs = pipeline.normalised_input(box_cloud)
    candidates = pipeline.hull_candidates(inputs, poses)
    assert len(candidates) == 4 and {c.origin for c in candidates} == {"hull"}
    for candidate, pose in zip(candidates, poses):
        assert np.degrees(np.arccos(np.clip(candidate.down @ pose.down, -1, 1))) < 1e-3
        placed = (points - inputs.centroid) @ candidate.rotation.T + candidate.position
        assert abs(placed[:, 2].min()) < 1e-3        # the sampled points decide the rest
        assert 0.0 <= candidate.score <= 1.0
    none = Pipeline(untrained, PredictConfig(hull_proposals=0))
    assert none.hull_candidates(inputs, poses) == []


def test_predict_keeps_hull_candidates_only_when_d_scores_them_above_the_threshold(
        untrained, box_cloud):
    """With the threshold at 0 (and no hull veto on the untrained G's outputs) every
    candidate D scored passes, hull ones included; at 1 none does (the proposals are
    candidates for D, not placements in their own right)."""
    generous = Pipeline(untrained, PredictConfig(noises=32, score_threshold=0.0,
                                                 hull_agreement_deg=0.0))
    origins = {p.origin for p in generous.predict(box_cloud).placements}
    assert origins == {"generator", "hull"}
    strict = Pipeline(untrained, PredictConfig(noises=32, score_threshold=1.0))
    prediction = strict.predict(box_cloud)
    assert prediction.placements == []
    from stableplace.geometry.stable_poses import cloud_hull_poses
    poses = cloud_hull_poses(box_cloud.points, box_cloud.points.mean(axis=0))
    assert sum(p.origin == "hull" for p in prediction.rejected) == len(poses) >= 6


def test_rescue_keeps_doubted_hull_rests_that_no_kept_placement_covers():
    from scipy.spatial.transform import Rotation

    from stableplace.predict import Placement, rescue_uncovered_hull_rests

    def placement(degrees, score, origin="hull"):
        rotation = Rotation.from_rotvec(np.deg2rad([degrees, 0, 0])).as_matrix()
        return Placement(rotation, np.zeros(3), score, -1, rotation, origin=origin)

    kept = [placement(0, 0.95, "generator")]
    covered = placement(5, 0.8)              # beside the kept one
    uncovered = placement(90, 0.7)           # a rest only the hull saw
    beside_rescued = placement(95, 0.6)      # covered by the one rescued before it
    too_doubtful = placement(180, 0.4)       # under the low threshold
    not_hull = placement(180, 0.8, "generator")
    candidates = [covered, beside_rescued, too_doubtful, not_hull, uncovered]
    assert rescue_uncovered_hull_rests(kept, candidates, 0.5, 0.92, 15.0) == [uncovered]
    # With the low threshold at the high one nothing is rescued.
    assert rescue_uncovered_hull_rests(kept, candidates, 0.92, 0.92, 15.0) == []
    # Nothing kept: the best doubted hull rest and the ones apart from it.
    assert rescue_uncovered_hull_rests([], candidates, 0.5, 0.92, 15.0) == [covered,
                                                                            uncovered]


def test_placements_near_a_marginal_hull_rest_are_dropped_and_the_rest_pass():
    from scipy.spatial.transform import Rotation

    from stableplace.geometry.stable_poses import HullPose
    from stableplace.predict import Placement, rests_with_margin

    def rotation(degrees):
        return Rotation.from_rotvec(np.deg2rad([degrees, 0, 0])).as_matrix()

    def pose(degrees, tip_deg):
        return HullPose(rotation(degrees), np.zeros(3), 0.5, np.eye(3), np.deg2rad(tip_deg))

    def placement(degrees):
        return Placement(rotation(degrees), np.zeros(3), 0.99, -1, rotation(degrees))

    poses = [pose(0, 30.0), pose(90, 1.0), pose(180, float("nan"))]
    near_steady, near_marginal, near_flat, far = (placement(4), placement(93),
                                                  placement(178), placement(135))
    candidates = [near_steady, near_marginal, near_flat, far]
    assert rests_with_margin(candidates, poses, 10.0, 2.0).tolist() == [True, False, True,
                                                                        True]
    assert rests_with_margin(candidates, poses, 10.0, 0.0).all()       # off
    assert rests_with_margin(candidates, [], 10.0, 2.0).all()          # no hull to judge by
    assert not rests_with_margin(candidates, poses, 10.0, 45.0)[:2].any()


def test_select_drops_marginal_rests_unless_nothing_else_is_kept(untrained, box_cloud):
    """The box cloud (2 × 3 × 5 cm) standing on its 2 × 3 cm end tips at atan(1 / 2.5),
    22°, lying on its 2 × 5 cm side at atan(1 / 1.5), 34°."""
    from scipy.spatial.transform import Rotation

    from stableplace.predict import Placement

    def placements(*degrees):
        rotations = [Rotation.from_rotvec(np.deg2rad([d, 0, 0])).as_matrix() for d in degrees]
        return [Placement(r, np.zeros(3), 0.99 - 0.01 * k, -1, r)
                for k, r in enumerate(rotations)]

    points, centroid = box_cloud.points, box_cloud.points.mean(axis=0)
    strict = Pipeline(untrained, PredictConfig(min_hull_tip_deg=28.0))
    kept = strict.select(placements(0, 90), centroid, points).placements
    assert [round(p.score, 2) for p in kept] == [0.98]             # lying, not standing
    assert len(Pipeline(untrained).select(placements(0, 90), centroid, points).placements) == 2
    # Both marginal: the veto keeps D's placements rather than none.
    stricter = Pipeline(untrained, PredictConfig(min_hull_tip_deg=40.0))
    assert len(stricter.select(placements(0, 90), centroid, points).placements) == 2


def test_noise_scale_sets_the_spread_of_the_generators_draws(untrained, box_cloud):
    """Scale 0 feeds G one noise vector K times (K equal outputs); scale 1 is the trained
    N(0, 1); the draws are the same numbers scaled, so a given seed explores along the
    same directions at every scale."""
    def outputs(scale):
        pipeline = Pipeline(untrained, PredictConfig(noises=16, noise_scale=scale))
        return pipeline.generate(pipeline.normalised_input(box_cloud).points)

    still, plain = outputs(0.0), outputs(1.0)
    assert torch.allclose(still, still[0].expand_as(still), atol=1e-6)
    assert (plain - plain[0]).abs().amax() > 1e-3
    default = Pipeline(untrained, PredictConfig(noises=16))
    assert torch.equal(default.generate(default.normalised_input(box_cloud).points), plain)
