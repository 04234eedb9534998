"""The catalog commands, run as a user runs them (the demo: tests/test_demo.py)."""

import json
import subprocess
import sys

from stableplace.objects.meshio import load_object

CLI = [sys.executable, "-m", "stableplace"]


def run(*args):
    result = subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    return result.stdout


def test_objects_list_json_covers_the_paper_categories():
    categories = json.loads(run("objects", "list", "--json"))["categories"]
    names = {c["name"] for c in categories}
    assert len(names) >= 25
    assert {"square_nut", "t_nut", "key", "clamp", "locknut"} <= names
    held_out = [c["name"] for c in categories if c["held_out"]]
    assert len(held_out) >= 3
    assert all(c["splits"] == ["test"] for c in categories if c["held_out"])


def test_objects_make_writes_a_mesh_in_metres(tmp_path):
    out = tmp_path / "t_nut.stl"
    run("objects", "make", "t_nut", "--seed", 3, "--split", "test", "-o", out)
    part = load_object(out)
    assert part.mesh.is_watertight
    assert 0.005 < part.extent < 0.2




def test_version_is_the_package_version():
    """One version string (stableplace/version.py): the CLI, the package and the installed
    metadata, which pyproject.toml reads from that file, agree."""
    from importlib.metadata import version

    from stableplace import __version__
    assert run("--version").strip() == f"stableplace {__version__}"
    assert version("stableplace") == __version__


def test_help_shows_choices_flags_and_brackets():
    build = run("dataset", "build", "--help")
    assert "<train|test|all>" in build and "<process|ray>" in build
    assert "stableplace[ray]" in build                # not eaten as rich markup
    assert "--overwrite / --no-overwrite" in build and "<bool>" not in build
    assert "--touching" in build and "--per-category" in build
    assert "--objects-per-category" not in build and "--placements" not in build  # hidden
    assert "<predicted|oracle>" in run("regrasp", "--help")
    assert "<generator|refiner|discriminator>" in run("train", "--help")
    assert "--depth-noise" in run("observe", "--help")


def test_an_old_option_spelling_still_works():
    """Hidden aliases: the old spelling reaches the new option (here, its check)."""
    result = subprocess.run([*CLI, "dataset", "build", "--objects-per-category", "0",
                             "-o", "unused"], capture_output=True, text=True)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "error: --per-category must be a positive integer, got 0"]


def test_predict_without_out_prints_the_result(tmp_path):
    import numpy as np
    import trimesh
    from stableplace.geometry.cloud_io import write_cloud
    from stableplace.geometry.pointcloud import PointCloud
    cloud = tmp_path / "box.npy"
    box = trimesh.creation.box((0.03, 0.02, 0.01))
    write_cloud(PointCloud(np.asarray(box.sample(300, seed=1))), cloud)
    table = run("predict", cloud, "--noises", 8).splitlines()
    assert table[0].split()[:3] == ["type", "count", "score"]
    assert table[-1].endswith("types") and len(table) >= 3
    data = json.loads(run("predict", cloud, "--noises", 8, "--json"))
    assert data["placements"] and {t["id"] for t in data["types"]} == {
        p["type"] for p in data["placements"]}
    assert list(tmp_path.iterdir()) == [cloud]          # printed, nothing written
