"""Dataset building end to end through the CLI: meshes, info, resume, determinism."""

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import trimesh

from kill_resume import kill_midway_and_rerun

from stableplace.dataset.storage import object_files

CLI = [sys.executable, "-m", "stableplace"]


def run_cli(*args, check=True):
    result = subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True)
    if check:
        assert result.returncode == 0, result.stderr
    return result


def h5_contents(path: Path) -> dict:
    out = {}
    with h5py.File(path, "r") as f:
        out.update({f"@{k}": f.attrs[k] for k in f.attrs})
        f.visititems(lambda name, node: out.__setitem__(name, node[()])
                     if isinstance(node, h5py.Dataset) else None)
    return out


def test_build_from_mesh_folder_and_info_json(mesh_folder, tmp_path):
    out = tmp_path / "ds"
    run_cli("dataset", "build", "--meshes", mesh_folder, "--drops", 120, "--touching", 10,
            "--observations", 1, "-o", out, "--quiet")
    info = json.loads(run_cli("dataset", "info", out, "--json").stdout)
    by_name = {o["name"]: o for o in info["objects"]}
    assert set(by_name) == {"blocks/brick", "blocks/tile", "rods/rod", "rods/hexdisc"}
    assert by_name["rods/rod"]["category"] == "rods"
    for entry in info["objects"]:
        assert entry["drops"] == 120 and entry["split"] == "custom"
        for t in entry["types"]:
            assert {"id", "frequency", "down"} <= set(t)
            assert np.allclose(np.linalg.norm(t["down"], axis=1), 1.0, atol=1e-3)
    # A 20 x 30 x 50 mm brick has three types, a square tile two, a hex disc two.
    assert len(by_name["blocks/brick"]["types"]) == 3
    assert len(by_name["blocks/tile"]["types"]) == 2
    assert len(by_name["rods/hexdisc"]["types"]) == 2
    manifest = json.loads((out / "manifest.json").read_text())
    assert [o["name"] for o in manifest["objects"]] == [o["name"] for o in info["objects"]]


def test_two_builds_with_one_seed_write_identical_data(mesh_folder, tmp_path):
    for name in ("a", "b"):
        run_cli("dataset", "build", "--meshes", mesh_folder / "rods", "--drops", 40,
                "--touching", 6, "--observations", 1, "--seed", 3, "-o", tmp_path / name,
                "--quiet",
                "--workers", 1 if name == "a" else 2)
    files_a, files_b = object_files(tmp_path / "a"), object_files(tmp_path / "b")
    assert [f.name for f in files_a] == [f.name for f in files_b] and files_a
    for fa, fb in zip(files_a, files_b):
        a, b = h5_contents(fa), h5_contents(fb)
        assert a.keys() == b.keys()
        for key in a:
            assert np.array_equal(a[key], b[key]), key
    # A different seed gives different drops.
    run_cli("dataset", "build", "--meshes", mesh_folder / "rods", "--drops", 40,
            "--touching", 6, "--observations", 1, "--seed", 4, "-o", tmp_path / "c",
            "--quiet")
    c = h5_contents(object_files(tmp_path / "c")[0])
    assert not np.array_equal(c["drops/stable_quat"],
                              h5_contents(files_a[0])["drops/stable_quat"])


def test_killed_build_loses_no_finished_object(mesh_folder, tmp_path):
    out = tmp_path / "ds"
    args = [*CLI, "dataset", "build", "--meshes", str(mesh_folder), "--drops", "150",
            "--touching", "10", "-o", str(out), "--quiet"]
    kill_midway_and_rerun(args, out, objects=4, timeout=120)


def test_rebuild_with_another_recipe_is_refused(mesh_folder, tmp_path):
    out = tmp_path / "ds"
    base = ["dataset", "build", "--meshes", mesh_folder / "blocks" / "tile.obj",
            "--touching", 4, "-o", out, "--quiet"]
    run_cli(*base, "--drops", 30)
    refused = run_cli(*base, "--drops", 31, check=False)
    assert refused.returncode == 2
    assert refused.stderr.startswith("error:") and refused.stderr.count("\n") == 1


def test_a_second_build_into_a_folder_keeps_the_first_listed(mesh_folder, tmp_path):
    out = tmp_path / "ds"
    for folder in ("rods", "blocks"):
        run_cli("dataset", "build", "--meshes", mesh_folder / folder, "--drops", 30,
                "--touching", 4, "--observations", 1, "-o", out, "--quiet")
    listed = [o["name"] for o in json.loads((out / "manifest.json").read_text())["objects"]]
    assert sorted(listed) == ["blocks/brick", "blocks/tile", "rods/hexdisc", "rods/rod"]
    assert len(listed) == len(object_files(out))


def _write_bad_inputs(tmp_path: Path) -> dict[str, list]:
    mm_box = tmp_path / "mm_box.obj"
    trimesh.creation.box((20.0, 30.0, 50.0)).export(mm_box)
    empty = tmp_path / "empty.obj"
    empty.write_text("")
    text = tmp_path / "notes.stl"
    text.write_text("these are my notes, not a mesh\n")
    return {
        "missing file": ["dataset", "build", "--meshes", tmp_path / "nope.obj"],
        "millimetre mesh": ["dataset", "build", "--meshes", mm_box],
        "empty mesh": ["dataset", "build", "--meshes", empty],
        "text file as mesh": ["dataset", "build", "--meshes", text],
        "unknown category": ["dataset", "build", "--categories", "flux_capacitor"],
        "unknown category to make": ["objects", "make", "flux_capacitor", "-o",
                                     tmp_path / "x.obj"],
        "missing dataset": ["dataset", "info", tmp_path / "nowhere"],
        "corrupt dataset file": ["dataset", "info", text],
    }


def test_bad_inputs_give_one_line_errors(tmp_path):
    for label, args in _write_bad_inputs(tmp_path).items():
        out_args = ["-o", tmp_path / "out"] if args[1] == "build" else []
        result = run_cli(*args, *out_args, check=False)
        assert result.returncode == 2, label
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error:"), (label, result.stderr)
        assert not (tmp_path / "out" / "objects").exists() or not list(
            (tmp_path / "out" / "objects").glob("*.h5")), label


def test_an_unreadable_mesh_stops_the_build_or_is_skipped_and_named(mesh_folder, tmp_path):
    """An empty OBJ among good ones (as pybullet_data's ``random_urdfs/168``): the build
    stops at it with a one-line error and writes nothing, or with ``--skip-unreadable``
    names it on stderr and builds the others."""
    folder = tmp_path / "meshes"
    (folder / "rods").mkdir(parents=True)
    (folder / "rods" / "rod.obj").write_bytes((mesh_folder / "rods" / "rod.obj").read_bytes())
    (folder / "rods" / "empty.obj").write_text("")
    args = ["dataset", "build", "--meshes", folder, "--drops", 30, "--touching", 4,
            "--observations", 1, "--quiet"]
    stopped = run_cli(*args, "-o", tmp_path / "a", check=False)
    assert stopped.returncode == 2 and stopped.stderr.count("\n") == 1
    assert "empty.obj" in stopped.stderr and not (tmp_path / "a").exists()
    skipped = run_cli(*args, "-o", tmp_path / "b", "--skip-unreadable")
    assert "empty.obj" in skipped.stderr
    listed = [o["name"] for o in json.loads((tmp_path / "b" / "manifest.json").read_text())
              ["objects"]]
    assert listed == ["rods/rod"]
