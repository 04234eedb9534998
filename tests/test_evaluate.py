"""The evaluation protocol: metrics, the analytic baselines and the evaluate command."""

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stableplace.errors import StableplaceError
from stableplace.evaluate import hull, metrics
from stableplace.evaluate.methods import check_methods, random_rotations_euler, select_by_type
from stableplace.evaluate.report import summarise, table_latex, table_markdown
from stableplace.geometry.pose import Pose
from stableplace.predict import Placement
from stableplace.sim.stability import check_placements


def _placement(score, type_id):
    return Placement(np.eye(3), np.zeros(3), score, type_id, np.eye(3))


def test_diversity_counts_types_other_than_the_initial_one():
    assert metrics.diversity([0, 1, 1, -1], initial_type=0, type_count=3) == 0.5
    assert metrics.diversity([0, 0], initial_type=0, type_count=3) == 0.0
    assert metrics.diversity([1, 2], initial_type=0, type_count=3) == 1.0
    assert metrics.diversity([0], initial_type=0, type_count=1) is None
    assert metrics.accuracy([]) == 0.0 and metrics.accuracy([True, False]) == 0.5


def test_type_matching_uses_every_direction_of_a_symmetric_type():
    down = np.array([[0, 0, -1.0], [0, 0, 1.0], [1.0, 0, 0]])
    owner = np.array([0, 0, 1])          # type 0 is seen resting on ±z
    tilted = np.array([[0.0, np.sin(0.2), np.cos(0.2)]])   # 11.5° from +z
    assert metrics.matched_types(tilted, down, owner) == [0]
    assert metrics.matched_types(np.array([[0, 1.0, 0]]), down, owner) == [-1]


def test_d_to_is_zero_when_the_truth_is_generated():
    truth = np.eye(3)
    assert np.allclose(metrics.d_to(np.r_[truth, -truth], truth), 0.0)
    assert np.allclose(metrics.d_to(np.array([[0, 0, 1.0]]), np.array([[1.0, 0, 0]])),
                       np.pi / 2)


def test_selection_takes_the_best_of_each_type_in_turn():
    kept = [_placement(s, t) for s, t in [(0.99, 0), (0.98, 0), (0.97, 1), (0.95, 0),
                                          (0.94, 2)]]
    chosen = select_by_type(kept, 4)
    assert [(p.score, p.type) for p in chosen] == [(0.99, 0), (0.97, 1), (0.94, 2), (0.98, 0)]
    assert len(select_by_type(kept, 10)) == 5


def test_selection_puts_types_apart_from_those_chosen_first_within_each_round():
    """Three types whose best placements lie 0°, 8° and 60° from the vertical (the second
    one rest split in two, within the 15° the evaluation matches types by): two places go
    to the first and the third; the split type comes next, before any second best."""
    def tilted(score, type_id, degrees):
        rotation = Rotation.from_euler("x", degrees, degrees=True).as_matrix()
        return Placement(rotation, np.zeros(3), score, type_id, rotation)

    kept = [tilted(0.99, 0, 0.0), tilted(0.98, 0, 1.0), tilted(0.97, 1, 8.0),
            tilted(0.96, 2, 60.0)]
    assert [p.type for p in select_by_type(kept, 2)] == [0, 2]
    assert [p.type for p in select_by_type(kept, 4)] == [0, 2, 1, 0]
    assert [p.type for p in select_by_type(kept, 4, distinct_deg=5.0)] == [0, 1, 2, 0]
    for count in range(1, 6):
        chosen = select_by_type(kept, count)
        assert len(chosen) == min(count, len(kept))
        assert len({id(p) for p in chosen}) == len(chosen)


def test_random_generator_draws_proper_rotations():
    rotations = random_rotations_euler(50, np.random.default_rng(0))
    assert np.allclose(rotations @ rotations.transpose(0, 2, 1), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(rotations), 1.0)


def test_unknown_methods_are_refused():
    with pytest.raises(StableplaceError, match="unknown method"):
        check_methods(["ours", "magic"])


@pytest.mark.parametrize("source", ["mesh", "cloud"])
def test_a_box_has_three_hull_placements_and_all_of_them_are_stable(solids, source):
    """A box's hull is itself: three face pairs, every face stable (analytic invariant)."""
    from stableplace.observation import observe
    box = solids["box"]
    cloud, pose = observe(box, seed=3)
    rotation_in, position_in = pose.rotation, pose.translation
    centroid = cloud.points.mean(axis=0)
    if source == "mesh":
        to_object = (rotation_in.T, -rotation_in.T @ position_in)
        placements = hull.hull_placements(box.mesh, box.com, centroid, to_object)
        assert len(placements) == 6
    else:
        shape, com = hull.cloud_hull_and_com(cloud.points)
        placements = hull.hull_placements(shape, com, centroid)
        assert len(placements) >= 6   # a scanned box's hull has a few extra facets
    poses = [p.object_pose(Pose(rotation_in, position_in)) for p in placements[:6]]
    assert all(result.stable for result in check_placements(box, poses))
    down = np.stack([p.rotation.T @ [0, 0, -1.0] for p in placements[:6]]) @ rotation_in
    axes = np.abs(down @ np.eye(3)).max(axis=1)      # each along a box axis
    assert np.allclose(axes, 1.0, atol=0.05)


def test_tables_have_the_papers_layout():
    results = [{"name": f"o{i}", "category": c, "methods": {
        "ours": {"accuracy": a, "diversity": d, "selected": 10},
        "g_random": {"accuracy": a / 2, "diversity": None, "selected": 10}}}
        for i, (c, a, d) in enumerate([("bush", 1.0, 0.5), ("bush", 0.5, None),
                                       ("t_nut", 0.8, 1.0)])]
    summary = summarise(results, ["ours", "g_random"])
    ours = summary["methods"]["ours"]
    assert ours["per_category"]["bush"]["accuracy"] == 0.75
    assert ours["accuracy"] == pytest.approx((0.75 + 0.8) / 2)
    assert ours["diversity"] == pytest.approx((0.5 + 1.0) / 2)
    assert summary["methods"]["g_random"]["diversity"] is None
    markdown = table_markdown(summary, "accuracy")
    assert markdown.splitlines()[0].startswith("| method | bush | t nut |")
    assert "0.775" in markdown and "0.388" in markdown
    assert r"\begin{tabular}" in table_latex(summary, "diversity", "Diversity")
    # One block (G's), not ours again in the blocks of R, D and the hulls that have no
    # method of theirs here.
    assert [line.split(" | ")[0] for line in markdown.splitlines()[2:]] == [
        "| G_random + R + D", "| **ours: G + R + D**"]
    assert table_latex(summary, "accuracy", "Accuracy").count(r"G_{ours}+R_{ours}+D_{ours}") == 1
    alone = table_markdown(summarise(results, ["ours"]), "accuracy")
    assert len(alone.splitlines()) == 3


def test_evaluate_cli_writes_metrics_tables_and_figures(tiny_dataset, weights_folder, tmp_path):
    out = tmp_path / "eval"
    command = [sys.executable, "-m", "stableplace", "evaluate", "--objects", str(tiny_dataset),
               "-o", str(out), "--weights", str(weights_folder), "--noises", "16",
               "--methods", "ours,no_refine,d_random,hull_cloud,hull_mesh", "--select", "3",
               "--quiet", "--json"]
    result = subprocess.run(command, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    printed = json.loads(result.stdout)
    assert printed["objects"] == 2
    data = json.loads((out / "metrics.json").read_text())
    assert set(data["methods"]) == {"ours", "no_refine", "d_random", "hull_cloud", "hull_mesh"}
    for method in data["methods"].values():
        assert 0.0 <= method["accuracy"] <= 1.0
        assert len(method["per_object"]) == 2
    # The oracle rests a box and a hex nut on their hull faces: always stable.
    assert data["methods"]["hull_mesh"]["accuracy"] == 1.0
    assert (out / "tables.md").read_text().count("| hull of the mesh (oracle) |") == 2
    assert (out / "tables.tex").is_file() and (out / "d_to.png").is_file()
    # A rerun finds every object done and rewrites the same report.
    again = subprocess.run(command, capture_output=True, text=True)
    assert again.returncode == 0 and json.loads(again.stdout) == printed
    # A method added later is computed alone; the finished ones stay as they were (a
    # marker in a finished entry survives, it would not if the entry were recomputed).
    before = {}
    for path in (out / "objects").glob("*.json"):
        data = json.loads(path.read_text())
        data["methods"]["ours"]["marker"] = True
        path.write_text(json.dumps(data))
        before[path.name] = data
    more = [*command[:command.index("--methods") + 1], "ours,g_random",
            *command[command.index("--methods") + 2:]]
    added = subprocess.run(more, capture_output=True, text=True)
    assert added.returncode == 0, added.stderr
    for name, old in before.items():
        new = json.loads((out / "objects" / name).read_text())
        assert set(new["methods"]) == set(old["methods"]) | {"g_random"}
        assert new["methods"]["ours"] == old["methods"]["ours"]


def test_evaluate_cli_rejects_unknown_methods_and_missing_objects(tmp_path):
    base = [sys.executable, "-m", "stableplace", "evaluate", "-o", str(tmp_path / "e")]
    for extra, message in [(["--methods", "ours,nope"], "unknown method"),
                           (["--objects", str(tmp_path / "missing.obj")], "no such file"),
                           (["--hull-proposals", "-1"], "--hull-proposals")]:
        result = subprocess.run(base + extra, capture_output=True, text=True)
        assert result.returncode == 2 and message in result.stderr
        assert len(result.stderr.strip().splitlines()) == 1
