"""The ``regrasp`` and ``evaluate-regrasp`` commands, run as a user runs them.

Plan-only with the oracle placements (fast: no prediction, no execution); errors are one
``error:`` line and exit status 2 (stableplace.errors).
"""

import json
import subprocess
import sys

import pytest
from browser import render_in_chromium

CLI = [sys.executable, "-m", "stableplace"]


def run(*args):
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True)


@pytest.fixture(scope="module")
def t_nut_mesh(tmp_path_factory):
    out = tmp_path_factory.mktemp("regrasp") / "t_nut.stl"
    result = run("objects", "make", "t_nut", "--split", "test", "-o", out)
    assert result.returncode == 0, result.stderr
    return out


def test_regrasp_plan_json_lists_grasps_poses_joints_and_intermediate_placements(
        t_nut_mesh, tmp_path):
    out = tmp_path / "plan.json"
    report = tmp_path / "regrasp.html"
    result = run("regrasp", t_nut_mesh, "--placements", "oracle", "-o", out, "--report", report)
    assert result.returncode == 0, result.stderr
    assert "2-step plan" in result.stdout and "one step impossible" in result.stdout
    data = json.loads(out.read_text())
    assert data["format"] == "stableplace-regrasp-plan/2"
    assert data["placements"] == "oracle"
    assert data["one_step"]["possible"] is False
    plan = data["plan"]
    assert len(plan["steps"]) >= 2 and plan["type_sequence"][-1] == data["goal_type"]
    for step in plan["steps"]:
        grasp = step["grasp"]
        assert len(grasp["pose"]) == 4 and len(grasp["contacts"]) == 2
        for end in ("pick", "place"):
            assert len(step[end]["object_rotation"]) == 3
            assert len(step[end]["object_position"]) == 3
            for joints in ("q_approach", "q_grasp", "q_lift"):
                assert len(step[end]["joints"][joints]) == 7
    middle = plan["intermediate_placements"]
    assert len(middle) == len(plan["steps"]) - 1
    assert middle[0]["node"] == plan["steps"][0]["place"]["node"] \
        == plan["steps"][1]["pick"]["node"]
    assert "success" not in data and "executed" not in data     # not executed
    seen = render_in_chromium(report, tmp_path)
    assert seen["sections"] == ["observation", "types", "regrasp", "timings"]
    # the cloud, the initial placement and a pick and a place frame per planned step
    assert len(seen["images"]) == 2 + 2 * len(plan["steps"]) and all(seen["images"])
    assert "data:image/gif" not in report.read_text()      # no animation without execution


@pytest.mark.parametrize("args, message", [
    (("no_such_part",), "no_such_part"),
    (("t_nut", "--placements", "guessed"), "'guessed' is not one of 'predicted', 'oracle'"),
    (("t_nut", "--goal", "upside", "--placements", "oracle"), "goal"),
    (("t_nut", "--threads", "-1"), "--threads"),
])
def test_regrasp_bad_input_is_one_error_line(tmp_path, args, message):
    result = run("regrasp", *args, "-o", tmp_path / "plan.json")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and message in lines[0]
    assert not (tmp_path / "plan.json").exists()


@pytest.mark.parametrize("args, message", [
    (("--tasks", "0"), "--tasks"),
    (("--objects", "no_such_part"), "no_such_part"),
    (("--objects", "t_nut:0", "--scale", "-2"), "scale"),
    (("--objects", "t_nut:0", "--placements", "guessed"), "placements"),
    (("--objects", "t_nut:0,parts/missing.obj"), "no such file or folder: parts/missing.obj"),
])
def test_evaluate_regrasp_argument_errors(args, message):
    result = run("evaluate-regrasp", *args)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and message in lines[0]


def test_evaluate_regrasp_resumes_finished_objects_and_refuses_other_settings(tmp_path):
    out = tmp_path / "results.json"
    settings = {"objects": "t_nut:0,key:1", "per_category": 2, "tasks": 1, "noises": 64,
                "seed": 0, "scale": 1.0, "placements": "predicted", "convex_pieces": True,
                "tilted_releases": True}
    # A run killed after both objects: their records are kept as they are, not recomputed
    # (a recomputation would take minutes and replace the marker reasons).
    finished = [{"object": name, "category": name.split("-")[0], "task": 0, "success": True,
                 "steps": 2, "time": 1.0, "reason": f"marker {name}",
                 "unconstrained_draws": 0}
                for name in ("t_nut-test-0000", "key-test-0001")]
    out.write_text(json.dumps({"settings": settings, "records": finished}))
    result = run("evaluate-regrasp", "--objects", "t_nut:0,key:1", "--noises", 64, "-o", out,
                 "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert [r["reason"] for r in data["records"]] == ["marker t_nut-test-0000",
                                                      "marker key-test-0001"]
    assert data["summary"]["successes"] == 2
    other = run("evaluate-regrasp", "--objects", "t_nut:0,key:1", "--noises", 128, "-o", out)
    assert other.returncode == 2 and "other settings" in other.stderr
    oracle = run("evaluate-regrasp", "--objects", "t_nut:0,key:1", "--noises", 64,
                 "--placements", "oracle", "-o", out)
    assert oracle.returncode == 2 and "other settings" in oracle.stderr
    hull = run("evaluate-regrasp", "--objects", "t_nut:0,key:1", "--noises", 64, "--hull",
               "-o", out)
    assert hull.returncode == 2 and "other settings" in hull.stderr
    untilted = run("evaluate-regrasp", "--objects", "t_nut:0,key:1", "--noises", 64,
                   "--no-tilted-releases", "-o", out)
    assert untilted.returncode == 2 and "other settings" in untilted.stderr


def test_evaluate_regrasp_takes_mesh_files_beside_catalog_parts(t_nut_mesh, tmp_path):
    """A mesh file in ``--objects`` is one more part, named by its stem: the finished
    record of that name is resumed (nothing recomputed), so the file was loaded."""
    out = tmp_path / "results.json"
    objects = f"{t_nut_mesh},key:1"
    settings = {"objects": objects, "per_category": 2, "tasks": 1, "noises": 64, "seed": 0,
                "scale": 1.0, "placements": "predicted", "convex_pieces": True,
                "tilted_releases": True}
    finished = [{"object": name, "category": "x", "task": 0, "success": False, "steps": 0,
                 "time": 1.0, "reason": f"marker {name}", "unconstrained_draws": 0}
                for name in ("t_nut", "key-test-0001")]
    out.write_text(json.dumps({"settings": settings, "records": finished}))
    result = run("evaluate-regrasp", "--objects", objects, "--noises", 64, "-o", out, "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert [r["object"] for r in data["records"]] == ["t_nut", "key-test-0001"]


def test_the_summary_counts_the_successes_a_tip_into_the_goal_made():
    from stableplace.regrasp.experiment import summarize
    records = [{"success": True, "ended_by_tip": True, "steps": 3, "time": 1.0, "reason": ""},
               {"success": True, "ended_by_tip": False, "steps": 2, "time": 1.0, "reason": ""},
               {"success": True, "ended_by_tip": False, "tilted_release": True, "steps": 1,
                "time": 1.0, "reason": ""},
               {"success": True, "ended_by_tip": False, "tilted_release": True,
                "dropped_release": True, "steps": 1, "time": 1.0, "reason": "",
                "unchecked_transits": 1},
               {"success": False, "ended_by_tip": True, "steps": 6, "time": 1.0,
                "reason": "tipped", "unchecked_transits": 2},
               {"success": True, "ended_by_tip": False, "pivoted": True, "steps": 0,
                "time": 1.0, "reason": ""},
               {"success": True, "pivoted": True, "moved_before_pivot": True, "steps": 1,
                "time": 1.0, "reason": ""},
               {"success": False, "pivoted": True, "moved_before_pivot": True, "steps": 1,
                "time": 1.0, "reason": "no plan"},
               {"success": None, "steps": 0, "reason": "every draw was solvable in one step"}]
    summary = summarize(records)
    assert (summary["tasks"], summary["successes"], summary["successes_ended_by_tip"],
            summary["successes_by_tilted_release"],
            summary["successes_by_dropped_release"],
            summary["successes_with_pivot"],
            summary["successes_moved_before_pivot"]) == (8, 6, 1, 2, 1, 2, 1)
    assert summary["unchecked_transits"] == 3


def test_the_summary_counts_tasks_successes_and_skips_per_category():
    from stableplace.regrasp.experiment import summarize
    records = [{"object": "key-test-0000", "category": "key", "success": True, "steps": 2,
                "time": 1.0, "reason": ""},
               {"object": "key-test-0001", "category": "key", "success": False, "steps": 0,
                "time": 1.0, "reason": "no plan"},
               {"object": "pin-test-0000", "category": "pin", "success": None, "steps": 0,
                "reason": "every draw was solvable in one step"},
               {"object": "random/005", "success": True, "steps": 1, "time": 1.0,
                "reason": ""}]
    by_category = summarize(records)["by_category"]
    assert by_category == {"key": {"tasks": 2, "successes": 1, "skips": 0},
                           "pin": {"tasks": 0, "successes": 0, "skips": 1},
                           "random/005": {"tasks": 1, "successes": 1, "skips": 0}}
    assert sum(row["tasks"] for row in by_category.values()) == summarize(records)["tasks"]


def test_a_task_record_reads_how_the_last_executed_step_ended():
    from stableplace.regrasp.experiment import task_outcome

    def step(tipped, tilt_deg, drop_m, unchecked):
        return {"outcome": {"tipped": tipped, "unchecked_transits": unchecked},
                "place": {"tilt_deg": tilt_deg, "drop_m": drop_m}}
    result = {"success": True, "steps": 2, "plan": {"steps": [{}, {}]}, "timings": {},
              "executed": [step(True, 0.0, 0.0, 1), step(False, 20.0, 0.015, 2)]}
    record = task_outcome(result)
    assert (record["ended_by_tip"], record["tilted_release"], record["dropped_release"]) \
        == (False, True, True)
    assert record["unchecked_transits"] == 3 and record["planned_steps"] == 2
    result["executed"] = [step(True, 0.0, 0.0, 0)]
    record = task_outcome(result)
    assert (record["ended_by_tip"], record["tilted_release"], record["dropped_release"]) \
        == (True, False, False)
    # No plan, nothing executed: a type-level failure.
    record = task_outcome({"success": False, "reason": "no sequence", "timings": {}})
    assert record["success"] is False and record["planned_steps"] is None
    assert not (record["ended_by_tip"] or record["tilted_release"] or record["steps"])
