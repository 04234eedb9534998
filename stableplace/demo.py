"""The demo job (``make demo``): observe a part, predict its placements, flip it with a Panda.

Steps, each timed: make the part (catalog T-nut by default); find a *constrained* initial
placement (a random drop whose flip one pick-and-place cannot do, shown by the planner);
observe it with the simulated cameras; predict placements with the bundled weights and
verify them in simulation; plan the flip over the predicted types and execute it; write
``placements.json``, ``plan.json``, ``report.html`` (everything embedded, the executed
flip as an animation too) and ``summary.json``.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from stableplace.io import write_json_atomic
from stableplace.objects.spec import resolve_object

#: Initial placements tried until one is constrained (one pick-and-place cannot flip it).
MAX_TRIES = 6


def run_demo(out: Path, object_: str = "t_nut", seed: int = 0, noises: int = 1024,
             show_progress: bool = True) -> str:
    """Run the demo into ``out``; returns a short human-readable summary."""
    from stableplace.observation import initial_placement
    from stableplace.predict import Pipeline, verify
    from stableplace.regrasp.recording import ExecutionRecorder
    from stableplace.regrasp.task import regrasp_predict_config, run_regrasp, types_from_prediction
    from stableplace.sim.observe import ObservationConfig, observe_placement

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    bar = tqdm(total=4, desc="demo", unit="step", disable=not show_progress)

    def timed(name, start):
        timings[name] = round(time.perf_counter() - start, 2)
        bar.set_postfix_str(name)
        bar.update(1)

    start = time.perf_counter()
    obj = resolve_object(object_, default_seed=seed)
    pipeline = Pipeline(config=regrasp_predict_config(noises, seed))
    rng = np.random.default_rng(seed)
    tries = []
    for attempt in range(MAX_TRIES):
        pose_in = initial_placement(obj, rng)
        cloud = observe_placement(obj, pose_in, ObservationConfig(), rng)
        prediction = pipeline.predict(cloud)
        types = types_from_prediction(prediction, cloud, pose_in,
                                      score_threshold=pipeline.config.score_threshold)
        plan = (run_regrasp(obj, pose_in.to_local(cloud.points), types, pose_in, "flip",
                            np.random.default_rng(seed))
                if len(types) > 1 else {"plan": None, "reason": "fewer than two types"})
        tries.append({"attempt": attempt, "types": len(types),
                      "one_step": (plan.get("one_step") or {}).get("possible"),
                      "reason": plan.get("reason", "")})
        if plan.get("plan") is not None and not plan["one_step"]["possible"]:
            break
    # Without a constrained, plannable start the last attempt is reported with its reason.
    timed("observe, predict and plan", start)

    start = time.perf_counter()
    stable = verify(obj, prediction, pose_in)
    timed("verify placements", start)

    start = time.perf_counter()
    recorder = ExecutionRecorder()          # for the report's animation, not plan.json
    if len(types) > 1:
        result = run_regrasp(obj, pose_in.to_local(cloud.points), types, pose_in, "flip",
                             np.random.default_rng(seed), execute=True, recorder=recorder)
    else:
        result = {"plan": None, "one_step": None, "success": False,
                  "reason": "the predictor found fewer than two placement types",
                  "initial": None, "types": []}
    timed("execute the flip", start)

    start = time.perf_counter()
    placements = {"object": obj.name, "centroid": prediction.centroid.round(8).tolist(),
                  "placements": [{**p.to_dict(), "stable": bool(s)}
                                 for p, s in zip(prediction.placements, stable)],
                  "types": prediction.types()}
    write_json_atomic(out / "placements.json", placements)
    result["initial_attempts"] = tries
    write_json_atomic(out / "plan.json", result)
    report = _write_report(out / "report.html", obj, cloud, prediction, stable,
                           pose_in, result, timings, recorder.states)
    timed("report", start)
    bar.close()
    summary = {"object": obj.name, "types_predicted": len(prediction.types()),
               "placements_kept": len(prediction.placements),
               "placements_stable": int(np.sum(stable)),
               "one_step_possible": (result.get("one_step") or {}).get("possible"),
               "steps_executed": result.get("steps", 0), "success": result.get("success"),
               "reason": result.get("reason", ""), "timings": timings,
               "report": str(report)}
    write_json_atomic(out / "summary.json", summary)
    steps = summary["steps_executed"]
    outcome = (f"flipped in {steps} executed step{'s' if steps != 1 else ''}"
               if summary["success"] else f"flip failed: {summary['reason']}")
    constrained = {True: "one pick-and-place could flip it", False: "one pick-and-place "
                   "cannot flip it", None: "no plan"}[summary["one_step_possible"]]
    return "\n".join([
        f"{obj.name}: {summary['placements_kept']} placements in "
        f"{summary['types_predicted']} types, {summary['placements_stable']} verified stable",
        f"{constrained}; {outcome}",
        f"report: {report}"])


def _write_report(path: Path, obj, cloud, prediction, stable, pose_in, result, timings,
                  states) -> Path:
    from stableplace.html_report import HtmlReport
    from stableplace.regrasp.report import regrasp_section
    from stableplace.report_sections import observation_section, prediction_section, timings_section
    report = HtmlReport(f"stableplace demo: {obj.name}")
    with tempfile.TemporaryDirectory() as work:
        images = Path(work)
        observation_section(report, cloud, images, f"catalog part {obj.name}, observed in "
                                                   "a random initial placement")
        prediction_section(report, prediction, images, obj, pose_in, stable)
        regrasp_section(report, obj, result, images, states)
        timings_section(report, {**timings, **{f"regrasp: {k}": v for k, v in
                                               result.get("timings", {}).items()}})
        return report.write(path)
