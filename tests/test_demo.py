"""The main job end to end: ``stableplace demo`` plans the flip of the bundled T-nut from
a constrained start, executes it, and writes files that agree with each other and a
report that renders.

Whether the demo's one seeded flip succeeds is a per-machine result (docs/regrasp.md,
"Known weaknesses"), so it is not asserted here; what its files say about it must hold
on every machine (tests/plans.py). That T-nut flips do succeed is asserted as a rate in
tests/test_regrasp.py."""

import base64
import io
import json
import re
import subprocess
import sys

from browser import render_in_chromium
from plans import check_regrasp_record
from PIL import Image

from stableplace.demo import MAX_TRIES


def test_demo_plans_a_constrained_flip_and_writes_a_consistent_report(tmp_path):
    out = tmp_path / "demo"
    result = subprocess.run([sys.executable, "-m", "stableplace", "demo", "-o", str(out),
                             "--quiet"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert f"report: {out / 'report.html'}" in result.stdout
    summary = json.loads((out / "summary.json").read_text())
    plan = json.loads((out / "plan.json").read_text())
    # A constrained start: the T-nut flat on a face cannot be turned over by one
    # pick-and-place (no grasp is steep enough from above in both), so the demo stops at
    # the first start it could plan, and executes that plan.
    attempts = plan["initial_attempts"]
    assert 1 <= len(attempts) <= MAX_TRIES
    assert summary["one_step_possible"] is False and attempts[-1]["one_step"] is False
    assert all(a["one_step"] is not False for a in attempts[:-1])
    check_regrasp_record(plan)
    assert len(plan["plan"]["steps"]) >= 2
    # The summary says what the plan says.
    assert summary["success"] == plan["success"]
    assert summary["steps_executed"] == plan["steps"] == len(plan["executed"])
    assert summary["reason"] == plan["reason"]
    assert summary["object"] == plan["object"]
    outcome = "flipped in" if summary["success"] else "flip failed"
    assert outcome in result.stdout
    placements = json.loads((out / "placements.json").read_text())
    assert len(placements["placements"]) == summary["placements_kept"] >= 2
    assert sum(p["stable"] for p in placements["placements"]) == summary["placements_stable"]
    assert summary["types_predicted"] == len(placements["types"]) >= 2
    assert all(0.0 <= p["score"] <= 1.0 for p in placements["placements"])
    seen = render_in_chromium(out / "report.html", tmp_path)
    assert seen["sections"] == ["observation", "placements", "regrasp", "timings"]
    # observed cloud + one picture per type + initial, the animation, two per step and the
    # final pose
    assert len(seen["images"]) >= 1 + summary["types_predicted"] + 2 * summary[
        "steps_executed"] + 3
    assert all(seen["images"])
    # The executed flip as an animated GIF, its frames at the size the docs give.
    gifs = re.findall(r'src="data:image/gif;base64,([^"]+)"', (out / "report.html").read_text())
    assert len(gifs) == 1
    with Image.open(io.BytesIO(base64.b64decode(gifs[0]))) as gif:
        assert gif.is_animated and gif.n_frames > 10 and gif.size == (320, 240)
