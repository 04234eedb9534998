"""Every class of bad input is one ``error:`` line, exit status 2, and leaves no file behind.

The commands run in this process (``stableplace.cli.main`` with ``sys.argv`` set), which
is what the console script runs, so that the whole file takes seconds; the dataset lock
is tested with two real processes.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from stableplace import cli
from stableplace.weights import BUNDLED

CLI = [sys.executable, "-m", "stableplace"]


def files_under(folder: Path) -> set[str]:
    """Every file and folder under ``folder`` (hidden ones included), relative names."""
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def run_main(argv: list, capsys) -> tuple[int, str, str]:
    """Run the CLI's entry point in this process; (exit status, stdout, stderr)."""
    saved_argv, saved_term = sys.argv, signal.getsignal(signal.SIGTERM)
    sys.argv = ["stableplace", *map(str, argv)]
    try:
        cli.main()
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    finally:
        sys.argv = saved_argv
        signal.signal(signal.SIGTERM, saved_term)
    out, err = capsys.readouterr()
    return code, out, err


def write_ply(path: Path, points: np.ndarray) -> Path:
    header = ["ply", "format ascii 1.0", f"element vertex {len(points)}",
              "property double x", "property double y", "property double z", "end_header"]
    rows = [" ".join(repr(float(v)) for v in p) for p in points]
    path.write_text("\n".join(header + rows) + "\n")
    return path


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    """Cheap inputs: a small box cloud (and its ×1e160, ×1e300 copies), a box mesh,
    weight folders broken four ways, a plain file and an empty folder."""
    root = tmp_path_factory.mktemp("inputs")
    box = trimesh.creation.box((0.03, 0.02, 0.01))
    points = np.asarray(box.sample(200, seed=0))
    found = {"cloud": write_ply(root / "box.ply", points),
             "huge160": write_ply(root / "huge160.ply", points * 1e160),
             "huge300": write_ply(root / "huge300.ply", points * 1e300),
             "mesh": root / "box.obj", "file": root / "notes.txt", "empty": root / "empty",
             "pose": root / "pose.json", "sheared": root / "sheared.json"}
    found["pose"].write_text('{"matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}')
    found["sheared"].write_text('{"matrix": [[1,0.2,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}')
    box.export(found["mesh"])
    found["file"].write_text("not a folder\n")
    found.update(bad_scenes(root))
    found["empty"].mkdir()
    good = np.random.default_rng(0).bytes(4096)
    for name, damage in {"random": lambda g: g.write_bytes(good),
                         "truncated": lambda g: g.write_bytes(
                             (BUNDLED / "generator" / "model.pt").read_bytes()[:5000]),
                         "config": lambda g: (g.parent / "config.json").write_text("{oops"),
                         "stage": lambda g: shutil.copy(BUNDLED / "refiner" / "model.pt", g)
                         }.items():
        folder = root / f"weights_{name}"
        for stage in ("generator", "refiner", "discriminator"):
            shutil.copytree(BUNDLED / stage, folder / stage)
        damage(folder / "generator" / "model.pt")
        found[f"weights_{name}"] = folder
    found.update(camera_folders(root))
    return found


def camera_folders(root: Path) -> dict[str, Path]:
    """A valid camera folder (perception.frames) and copies broken one way each."""
    from stableplace.geometry.pose import Pose
    from stableplace.perception.frames import DepthFrame, PinholeIntrinsics, write_frames
    intrinsics = PinholeIntrinsics(8, 6, 10.0, 10.0, 3.5, 2.5)
    frame = DepthFrame(np.full((6, 8), 0.5), intrinsics, Pose.identity())
    good = root / "frames_good"
    write_frames(good, [frame])
    camera = json.loads((good / "camera.json").read_text())
    found = {"frames_good": good}

    def broken(name: str, change) -> None:
        folder = root / f"frames_{name}"
        shutil.copytree(good, folder)
        data = json.loads(json.dumps(camera))
        text = change(folder, data)
        (folder / "camera.json").write_text(text if text is not None else json.dumps(data))
        found[f"frames_{name}"] = folder

    broken("json", lambda folder, data: "{oops")
    broken("key", lambda folder, data: data.pop("fx") and None)
    broken("image", lambda folder, data: (folder / "depth_000.png").unlink())
    broken("8bit", lambda folder, data: Image.fromarray(np.zeros((6, 8), np.uint8)).save(
        folder / "depth_000.png"))
    broken("size", lambda folder, data: data.update(width=9))
    broken("scaled", lambda folder, data: data["frames"][0].update(
        camera_to_world=(2 * np.eye(4)).tolist()))
    return found


def bad_scenes(root: Path) -> dict[str, Path]:
    """Scene clouds segment must refuse: no plane (a noisy blob), a table with nothing on
    it, two equal boxes on a table (which one?)."""
    rng = np.random.default_rng(0)
    grid = np.stack(np.meshgrid(*[np.arange(-0.1, 0.1, 0.003)] * 2), -1).reshape(-1, 2)
    table = np.column_stack([grid, rng.normal(0, 3e-4, len(grid))])
    box = np.asarray(trimesh.creation.box((0.03, 0.02, 0.02)).sample(1500, seed=0)) + [0, 0, 0.01]
    boxes = np.concatenate([table[np.abs(table[:, 0] - 0.0) > 0.05], box - [0.03, 0, 0],
                            box + [0.03, 0, 0]])
    return {"blob": write_ply(root / "blob.ply", rng.normal(0, 0.02, (2000, 3))),
            "bare_table": write_ply(root / "bare_table.ply", table),
            "two_boxes": write_ply(root / "two_boxes.ply", boxes)}


#: (label, arguments with {placeholders} for the inputs and for the output folder "out",
#: a word the one error line must hold).
BAD = [
    ("cloud x1e160", ["predict", "{huge160}", "--noises", "8"], "from the origin"),
    ("cloud x1e300", ["predict", "{huge300}", "--noises", "8"], "from the origin"),
    ("random-bytes model.pt", ["predict", "{cloud}", "--noises", "8", "--weights",
                               "{weights_random}"], "not a readable PyTorch file"),
    ("truncated model.pt", ["predict", "{cloud}", "--noises", "8", "--weights",
                            "{weights_truncated}"], "not a readable PyTorch file"),
    ("invalid config.json", ["predict", "{cloud}", "--noises", "8", "--weights",
                             "{weights_config}"], "not a stableplace training config"),
    ("another stage's model.pt", ["predict", "{cloud}", "--noises", "8", "--weights",
                                  "{weights_stage}"], "does not match"),
    ("--noises 0", ["predict", "{cloud}", "--noises", "0"], "--noises"),
    ("--noises -3", ["predict", "{cloud}", "--noises", "-3"], "--noises"),
    ("predict -o a folder", ["predict", "{cloud}", "--noises", "8", "-o", "{out}"],
     "is a folder"),
    ("predict -o /proc", ["predict", "{cloud}", "--noises", "8", "-o", "/proc/x.json"],
     "cannot write"),
    ("predict --report under a file", ["predict", "{cloud}", "--noises", "8", "--report",
                                       "{file}/r.html"], "not a folder"),
    ("regrasp -o a folder", ["regrasp", "{mesh}", "--noises", "8", "-o", "{out}"],
     "is a folder"),
    ("regrasp without -o or --json", ["regrasp", "{mesh}", "--noises", "8"], "--json"),
    ("regrasp --execute a cloud without --mesh", ["regrasp", "{cloud}", "--execute", "-o",
                                                  "{out}/plan.json"], "--mesh-pose"),
    ("regrasp --mesh-pose unreadable", ["regrasp", "{cloud}", "--execute", "--mesh", "{mesh}",
                                        "--mesh-pose", "{file}", "-o", "{out}/plan.json"],
     "not a pose file"),
    ("regrasp --mesh-pose missing", ["regrasp", "{cloud}", "--execute", "--mesh", "{mesh}",
                                     "--mesh-pose", "{out}/none.json", "-o",
                                     "{out}/plan.json"], "cannot read"),
    ("regrasp --mesh-pose not rigid", ["regrasp", "{cloud}", "--execute", "--mesh", "{mesh}",
                                       "--mesh-pose", "{sheared}", "-o", "{out}/plan.json"],
     "not rigid"),
    ("regrasp oracle from a cloud without --mesh", ["regrasp", "{cloud}", "--placements",
                                                    "oracle", "-o", "{out}/plan.json"],
     "--placements oracle"),
    ("regrasp --mesh with a mesh input", ["regrasp", "{mesh}", "--mesh", "{mesh}",
                                          "--mesh-pose", "{pose}", "-o", "{out}/plan.json"],
     "go with a cloud"),
    ("regrasp --base malformed", ["regrasp", "{cloud}", "--base", "1,2", "-o",
                                  "{out}/plan.json"], "X,Y,Z,YAW"),
    ("build -o unwritable", ["dataset", "build", "--meshes", "{mesh}", "-o", "/proc/ds"],
     "cannot write"),
    ("build -o under a file", ["dataset", "build", "--meshes", "{mesh}", "-o", "{file}/ds"],
     "not a folder"),
    ("build -o an existing file", ["dataset", "build", "--meshes", "{mesh}", "-o",
                                   "{file}"], "is a file"),
    ("build --per-category 0", ["dataset", "build", "--per-category", "0", "-o",
                                "{out}/ds"], "--per-category"),
    ("info on a folder without a dataset", ["dataset", "info", "{empty}"],
     "not a stableplace dataset folder"),
    ("a bad choice", ["dataset", "build", "--split", "everything", "-o", "{out}/ds"],
     "'everything' is not one of"),
    ("an unknown option", ["predict", "{cloud}", "--nosies", "8"], "No such option"),
    ("segment: no plane", ["segment", "{blob}", "-o", "{out}/o.ply"], "no support plane"),
    ("segment: an object-only cloud", ["segment", "{cloud}", "-o", "{out}/o.ply"],
     "no support plane"),
    ("segment: nothing on the table", ["segment", "{bare_table}", "-o", "{out}/o.ply"],
     "nothing stands on the support plane"),
    ("segment: two equal objects", ["segment", "{two_boxes}", "-o", "{out}/o.ply",
                                    "--table-out", "{out}/t.json"], "--near"),
    ("segment --near not a point", ["segment", "{two_boxes}", "-o", "{out}/o.ply", "--near",
                                    "1,2"], "--near must be X,Y,Z"),
    ("segment -o not a cloud", ["segment", "{two_boxes}", "-o", "{out}/o.json"],
     "unsupported cloud format"),
    ("fuse a folder without camera.json", ["fuse", "{empty}", "-o", "{out}/s.ply"],
     "camera.json: no such file"),
    ("fuse a missing folder", ["fuse", "{out}/nothing", "-o", "{out}/s.ply"], "no such folder"),
    ("fuse bad JSON", ["fuse", "{frames_json}", "-o", "{out}/s.ply"], "not valid JSON"),
    ("fuse a missing key", ["fuse", "{frames_key}", "-o", "{out}/s.ply"], "missing key 'fx'"),
    ("fuse a missing image", ["fuse", "{frames_image}", "-o", "{out}/s.ply"], "no such image"),
    ("fuse 8-bit depth", ["fuse", "{frames_8bit}", "-o", "{out}/s.ply"], "16-bit depth PNG"),
    ("fuse a wrong image size", ["fuse", "{frames_size}", "-o", "{out}/s.ply"],
     "camera.json says 9"),
    ("fuse a scaled camera_to_world", ["fuse", "{frames_scaled}", "-o", "{out}/s.ply"],
     "not a rigid transform"),
    ("fuse -o a bad suffix", ["fuse", "{frames_good}", "-o", "{out}/s.txt"],
     "unsupported cloud format"),
    ("fuse --voxel-size 0", ["fuse", "{frames_good}", "-o", "{out}/s.ply", "--voxel-size",
                             "0"], "voxel_size must be a positive"),
    ("observe without -o or --frames", ["observe", "{mesh}"], "--frames"),
    ("observe --beside without --frames", ["observe", "{mesh}", "-o", "{out}/c.ply",
                                           "--beside", "{mesh}"], "need --frames"),
    ("observe --table-pose of 3 numbers", ["observe", "{mesh}", "--frames", "{out}/f",
                                           "--table-pose", "1,2,3"], "6 comma-separated"),
    ("observe --frames a file", ["observe", "{mesh}", "--frames", "{file}"], "is a file"),
]


@pytest.mark.parametrize("label, args, message", BAD, ids=[b[0] for b in BAD])
def test_bad_input_is_one_error_line_and_leaves_nothing(inputs, tmp_path, capsys, label,
                                                        args, message):
    out = tmp_path / "out"
    out.mkdir()
    names = {**{k: str(v) for k, v in inputs.items()}, "out": str(out)}
    watched = [tmp_path, inputs["cloud"].parent]
    before = [files_under(folder) for folder in watched]
    code, _, err = run_main([a.format(**names) for a in args], capsys)
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("error:"), err
    assert message in lines[0]
    assert "Traceback" not in err
    assert [files_under(folder) for folder in watched] == before   # no .*.tmp either


# -- the folder lock: two real processes ------------------------------------------------------
HOLD_LOCK = """
import sys, time
from stableplace.io import folder_lock
with folder_lock(sys.argv[1], "built"):
    print("locked", flush=True)
    time.sleep(60)
"""


def test_a_second_build_of_a_folder_is_refused_while_the_first_runs(inputs, tmp_path):
    """The lock is the one ``dataset build`` takes: while another process holds it, a
    build says so (naming the pid) and touches nothing; afterwards it builds."""
    out = tmp_path / "ds"
    build = [*CLI, "dataset", "build", "--meshes", str(inputs["mesh"]), "--drops", "20",
             "--touching", "2", "--observations", "1", "-o", str(out), "--quiet"]
    holder = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(out)],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        refused = subprocess.run(build, capture_output=True, text=True)
        assert refused.returncode == 2, refused.stderr
        assert refused.stderr.strip().splitlines() == [
            f"error: {out} is being built by another process (pid {holder.pid}); wait for "
            "it or use another folder"]
        assert files_under(out) == {".lock"}
    finally:
        holder.kill()
        holder.wait()
    built = subprocess.run(build, capture_output=True, text=True)
    assert built.returncode == 0, built.stderr
    assert "1 objects" in built.stdout


def test_two_concurrent_builds_lose_nothing(inputs, tmp_path):
    """Started together on one folder, one build runs and the other is refused at once;
    the manifest lists what the one that ran built."""
    import json
    out = tmp_path / "ds"
    build = [*CLI, "dataset", "build", "--meshes", str(inputs["mesh"]), "--drops", "40",
             "--touching", "2", "--observations", "1", "-o", str(out), "--quiet"]
    runs = [subprocess.Popen(build, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True) for _ in range(2)]
    results = [(run.wait(), run.stderr.read()) for run in runs]
    for run in runs:
        run.stdout.close()
        run.stderr.close()
    codes = sorted(code for code, _ in results)
    assert codes in ([0, 0], [0, 2]), results
    for code, err in results:
        assert code == 0 or "is being built by another process" in err, err
    manifest = json.loads((out / "manifest.json").read_text())
    assert [o["name"] for o in manifest["objects"]] == ["box"]
    assert not [p for p in files_under(out) if p.endswith(".tmp")]


def test_a_killed_holder_leaves_the_folder_unlocked(tmp_path):
    """flock dies with its process: a killed build never leaves a folder locked for good."""
    from stableplace.io import folder_lock
    holder = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(tmp_path)],
                              stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "locked"
    os.kill(holder.pid, signal.SIGKILL)
    holder.wait()
    holder.stdout.close()
    deadline = time.monotonic() + 10
    while True:
        try:
            with folder_lock(tmp_path):
                break
        except Exception:
            assert time.monotonic() < deadline
            time.sleep(0.1)
