"""The main job end to end: ``stableplace demo`` flips the bundled T-nut and its report renders."""

import json
import subprocess
import sys

from browser import render_in_chromium


def test_demo_flips_the_t_nut_and_writes_a_report_that_renders(tmp_path):
    out = tmp_path / "demo"
    result = subprocess.run([sys.executable, "-m", "stableplace", "demo", "-o", str(out),
                             "--quiet"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert f"report: {out / 'report.html'}" in result.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["one_step_possible"] is False        # a constrained start
    assert summary["success"] is True and summary["steps_executed"] >= 2
    plan = json.loads((out / "plan.json").read_text())
    assert plan["success"] and len(plan["executed"]) == summary["steps_executed"]
    last = plan["executed"][-1]                        # flipped by a placement, not a tip
    assert last["place"]["type"] == plan["goal_type"] and not last["outcome"]["tipped"]
    for step in plan["executed"]:
        assert {"grasp", "pick", "place"} <= set(step)
        assert len(step["pick"]["joints"]["q_grasp"]) == 7
    placements = json.loads((out / "placements.json").read_text())
    assert placements["placements"] and all("stable" in p for p in placements["placements"])
    seen = render_in_chromium(out / "report.html", tmp_path)
    assert seen["sections"] == ["observation", "placements", "regrasp", "timings"]
    # observed cloud + one picture per type + initial, two per step and the final pose
    assert len(seen["images"]) >= 1 + summary["types_predicted"] + 2 * summary[
        "steps_executed"] + 2
    assert all(seen["images"])
