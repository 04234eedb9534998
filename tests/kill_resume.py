"""Kill a dataset build midway, rerun it, and check no finished object was lost (test helper)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

from stableplace.dataset.storage import read_object


def kill_midway_and_rerun(args: list[str], out: Path, objects: int, timeout: float,
                          kill_group: bool = False) -> None:
    """Run ``args`` (a ``dataset build`` writing ``out``) until its first object file
    appears, SIGKILL it (with ``kill_group``, its whole process group: driver and the
    workers it started), then rerun it and check the finished files survived untouched."""
    process = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               start_new_session=kill_group)
    deadline = time.time() + timeout
    while time.time() < deadline and not list((out / "objects").glob("*.h5")):
        time.sleep(0.05)
    if kill_group:
        os.killpg(process.pid, signal.SIGKILL)
    else:
        os.kill(process.pid, signal.SIGKILL)
    process.wait()
    finished = {p.name: p.stat().st_mtime_ns for p in (out / "objects").glob("*.h5")}
    assert 1 <= len(finished) < objects
    for path in (out / "objects").glob("*.h5"):
        read_object(path)  # every final-named file is complete
    manifest = json.loads((out / "manifest.json").read_text())
    assert {o["file"] for o in manifest["objects"]} <= set(finished)
    rerun = subprocess.run(args, capture_output=True, text=True)
    assert rerun.returncode == 0, rerun.stderr
    after = {p.name: p.stat().st_mtime_ns for p in (out / "objects").glob("*.h5")}
    assert len(after) == objects
    assert all(after[name] == mtime for name, mtime in finished.items())
    assert not list((out / "objects").glob(".*.tmp"))
    assert len(json.loads((out / "manifest.json").read_text())["objects"]) == objects
