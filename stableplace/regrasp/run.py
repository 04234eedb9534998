"""What the CLI's ``regrasp`` and ``evaluate-regrasp`` commands call."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stableplace.errors import StableplaceError
from stableplace.threads import use_threads


def regrasp_object(source, goal="flip", execute=False, gui=False, placements="predicted",
                   noises=1024, seed=0, scale=1.0, out: Path | None = None,
                   report: Path | None = None, convex_pieces: bool = True,
                   tilted_releases: bool = True, base=None, mesh: Path | None = None,
                   mesh_pose: Path | None = None, segment: bool = False, near=None,
                   threads: int = 0) -> dict:
    """``regrasp SOURCE``: a cloud file (:func:`~stableplace.geometry.cloud_io.
    is_cloud_file`) is planned from as it is (:func:`~stableplace.regrasp.cloud_plan.
    regrasp_cloud`; ``mesh`` and ``mesh_pose``, files, are the real part to execute
    with); anything else is an object, observed in simulation first. ``base``: (x, y,
    z, yaw in degrees) of the robot base in the input frame, or None. With ``segment``
    the cloud is a scene, cut down to its object first (``near``: a point (3,) near it,
    input frame; :func:`stableplace.predict.api.object_cloud`), and the plan's poses are
    written in the input frame too; without it, a cloud that still holds a table plane
    is refused. ``threads``: torch's CPU threads for the prediction (0: the cores free
    now, :func:`stableplace.threads.resolve_threads`)."""
    from stableplace.geometry.cloud_io import is_cloud_file, read_cloud
    from stableplace.io import write_json_atomic
    from stableplace.objects.spec import resolve_object
    from stableplace.observation import observe
    from stableplace.regrasp.cloud_plan import base_in_table, read_pose_file, regrasp_cloud
    from stableplace.regrasp.recording import ExecutionRecorder
    from stableplace.regrasp.task import (
        RegraspConfig,
        check_goal,
        check_placement_source,
        placement_types,
        run_regrasp,
    )
    # Argument errors first, before seconds of observing and predicting.
    check_placement_source(placements)
    check_goal(goal)
    # The cores free now by default: a second thread helps R and D, one that another job
    # holds costs more than it gives (stableplace.threads).
    use_threads(threads)
    recorder = None
    if is_cloud_file(source):
        if report is not None:
            raise StableplaceError("--report draws the part's mesh as the simulator "
                                   "observed it: it is for mesh and catalog-part inputs")
        pose = None if mesh_pose is None else read_pose_file(mesh_pose)
        obj = None if mesh is None else resolve_object(mesh, scale)
        data = regrasp_cloud(read_cloud(source), goal=goal, base=base, seed=seed,
                             noises=noises, placements=placements, mesh=obj, mesh_pose=pose,
                             segment=segment, near=near, hint="--segment",
                             execute=execute, gui=gui,
                             convex_pieces=convex_pieces, tilted_releases=tilted_releases)
    else:
        if segment or near is not None:
            raise StableplaceError("--segment and --near take a scene cloud, not a mesh")
        if mesh is not None or mesh_pose is not None:
            raise StableplaceError("--mesh and --mesh-pose go with a cloud input; a mesh "
                                   "input is observed in simulation and is the real part")
        obj = resolve_object(source, scale)
        cloud, pose_in = observe(obj, seed=seed)
        types = placement_types(placements, obj, cloud, pose_in, noises=noises, seed=seed)
        # The report's animation of the execution (the states stay out of the JSON).
        recorder = ExecutionRecorder() if execute and report is not None else None
        data = run_regrasp(obj, pose_in.to_local(cloud.points), types, pose_in, goal,
                           np.random.default_rng(seed), execute=execute, gui=gui,
                           config=RegraspConfig(noises=noises, convex_pieces=convex_pieces,
                                                tilted_releases=tilted_releases),
                           base=None if base is None else base_in_table(base),
                           recorder=recorder)
    data["input"] = str(source)
    data["placements"] = placements
    if data.get("plan") is None:
        data["summary"] = f"no plan: {data['reason']}"
    else:
        steps = len(data["plan"]["steps"])
        one = data["one_step"]
        pivot = "a pivot on the table, then " if data["plan"].get("pivot") else ""
        if data["plan"].get("before_pivot"):
            pivot = "a move within its placement type, " + pivot
        data["summary"] = (f"{pivot}{steps}-step plan to type {data['goal_type']} "
                           f"(one step {'possible' if one['possible'] else 'impossible'})")
        if execute:
            data["summary"] += (f"; executed {data.get('steps', 0)} steps: "
                                + ("success" if data.get("success") else
                                   f"failed ({data['reason']})"))
    if out is not None:
        write_json_atomic(out, data)
    if report is not None:
        from stableplace.regrasp.report import write_regrasp_report
        write_regrasp_report(report, obj, cloud, data,
                             recorder.states if recorder is not None else None)
    return data


def _one_thread() -> None:
    use_threads(1)


def _regrasp_tasks(obj, seed: list[int], config) -> list[dict]:
    from stableplace.regrasp.experiment import run_object
    return run_object(obj, np.random.default_rng(seed), config)


def evaluate_regrasp(objects="test", per_category=2, tasks=1, noises=1024, seed=0,
                     out: Path | None = None, executor=None, scale: float = 1.0,
                     placements: str = "predicted", convex_pieces: bool = True,
                     tilted_releases: bool = True) -> dict:
    """The flip experiment on every object, one worker task per object.

    ``placements="oracle"`` plans with the true mesh's placement types instead of the
    predicted ones: what the hand and the planner can do when the predictor is perfect.

    Each object's tasks are drawn with the seed (``seed``, its index in the list), so the
    result does not depend on the executor. With ``out``, the file is rewritten after
    every finished object and a rerun with the same settings skips the finished ones.
    """
    import json

    from stableplace.io import write_json_atomic
    from stableplace.parallel import Executor, run_tasks
    from stableplace.regrasp.experiment import ExperimentConfig, experiment_objects, summarize
    from stableplace.regrasp.task import RegraspConfig, check_placement_source
    if tasks < 1 or per_category < 1:
        raise StableplaceError("--tasks and --per-category must be at least 1")
    check_placement_source(placements)
    executor = executor or Executor()
    config = ExperimentConfig(tasks=tasks, source=placements,
                              regrasp=RegraspConfig(noises=noises,
                                                    convex_pieces=convex_pieces,
                                                    tilted_releases=tilted_releases))
    settings = {"objects": objects, "per_category": per_category, "tasks": tasks,
                "noises": noises, "seed": seed, "scale": scale, "placements": placements}
    # Written only when on: results files from before the pieces (hull runs) resume
    # with --hull, from before the tilted releases with --no-tilted-releases.
    if convex_pieces:
        settings["convex_pieces"] = True
    if tilted_releases:
        settings["tilted_releases"] = True
    parts = experiment_objects(objects, per_category, scale)
    finished: dict[str, list[dict]] = {}
    if out is not None and Path(out).is_file():
        try:
            previous = json.loads(Path(out).read_text())
        except ValueError:
            raise StableplaceError(f"{out}: not a results file of evaluate-regrasp "
                                   "(unreadable JSON)") from None
        if previous.get("settings") != settings:
            raise StableplaceError(f"{out} holds a run with other settings; use another -o "
                                   "or delete it")
        for record in previous["records"]:
            finished.setdefault(record["object"], []).append(record)

    def save() -> dict:
        records = [r for obj in parts for r in finished.get(obj.name, [])]
        data = {"settings": settings, "records": records, "summary": summarize(records)}
        if out is not None:
            write_json_atomic(out, data)
        return data

    todo = [(obj, [seed, index], config) for index, obj in enumerate(parts)
            if obj.name not in finished]
    for records in run_tasks(_regrasp_tasks, todo, executor, initializer=_one_thread):
        finished[records[0]["object"]] = records
        save()
    return save()
