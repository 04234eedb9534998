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


