"""The flipping experiment (paper Sec. V-B): constrained flip tasks on unseen objects.

A task: the object rests in a random initial placement (a drop, then a random yaw and a
random xy in front of the robot); the goal is the predicted type farthest from it ("flip").
It counts as *constrained* when the planner finds no single pick-and-place that solves it;
unconstrained draws are redrawn (up to ``draws`` times) and counted. The robot plans with
the predicted placements and executes in simulation.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from stableplace.errors import StableplaceError
from stableplace.geometry.pose import Pose
from stableplace.geometry.rotations import rotation_about_z
from stableplace.objects.catalog import catalog_entries, make_part
from stableplace.objects.spec import resolve_objects
from stableplace.observation import observe
from stableplace.regrasp.task import RegraspConfig, placement_types, run_regrasp


@dataclass(frozen=True)
class ExperimentConfig:
    tasks: int = 1                   # constrained tasks per object
    draws: int = 4                   # initial placements tried per task
    xy_range: float = 0.05           # m, half-width of the initial xy square
    source: str = "predicted"
    regrasp: RegraspConfig = field(default_factory=RegraspConfig)


def experiment_objects(objects: str, per_category: int = 2, scale: float = 1.0) -> list:
    """The parts of a flip experiment. ``"test"``: ``per_category`` unseen parts of every
    test category; else a comma list of object specs (:func:`resolve_objects`):
    ``category[:seed]`` (a test part, ``scale`` times its catalog size) or mesh/URDF files
    and folders of meshes (their coordinates times ``scale``, as ``dataset build --scale``;
    a folder's parts are named ``folder/stem``)."""
    if objects == "test":
        parts = [make_part(c, s, "test") for c, _, s in catalog_entries("test", per_category)]
        return parts if scale == 1.0 else [part.scaled(scale) for part in parts]
    return resolve_objects(objects, scale)


def draw_task(obj, rng: np.random.Generator, xy_range: float, observe_seed: int):
    """The object at a random placement (a drop, random yaw and xy): its world-frame
    cloud, that cloud in the object frame, and the object's pose."""
    cloud, pose = observe(obj, seed=observe_seed)
    yaw = rotation_about_z(rng.uniform(-np.pi, np.pi))
    shift = np.array([*rng.uniform(-xy_range, xy_range, 2), 0.0])
    # Moving the object and its cloud together is observing it there.
    moved = Pose(yaw @ pose.rotation, yaw @ pose.translation + shift)
    world = cloud.transformed(yaw, shift)
    return world, pose.to_local(cloud.points), moved       # the points: object frame


def run_object(obj, rng: np.random.Generator, config: ExperimentConfig) -> list[dict]:
    results = []
    for task in range(config.tasks):
        record = {"object": obj.name, "category": obj.category, "task": task,
                  "unconstrained_draws": 0}
        for draw in range(config.draws):
            start = time.perf_counter()
            cloud, points, pose = draw_task(obj, rng, config.xy_range,
                                            observe_seed=int(rng.integers(2**31)))
            try:
                types = placement_types(config.source, obj, cloud, pose,
                                        noises=config.regrasp.noises)
            except StableplaceError as error:
                record.update(success=False, reason=str(error), steps=0,
                              time=round(time.perf_counter() - start, 2))
                break
            result = run_regrasp(obj, points, types, pose, "flip", rng,
                                 execute=True, config=config.regrasp, only_constrained=True,
                                 trajectories=False)
            if result.get("one_step") and result["one_step"]["possible"]:
                record["unconstrained_draws"] += 1
                continue
            record.update(task_outcome(result), types=len(types),
                          time=round(time.perf_counter() - start, 2))
            break
        else:
            record.update(success=None, reason="every draw was solvable in one step",
                          steps=0)
        results.append(record)
    return results


def task_outcome(result: dict) -> dict:
    """The fields of a task's record that say how :func:`run_regrasp` ended it."""
    executed = result.get("executed", [])
    last = executed[-1] if executed else None
    return dict(success=bool(result.get("success")), reason=result.get("reason", ""),
                steps=result.get("steps", 0),
                tipped_placements=result.get("tipped_placements", 0),
                knocked=result.get("knocked", 0),
                # the goal reached by a placement that tipped over into it: luck
                ended_by_tip=last is not None and bool(last["outcome"]["tipped"]),
                # the goal reached by a tilted release (regrasp.tilts): planned
                tilted_release=last is not None and last["place"]["tilt_deg"] > 0,
                # ... let go above the table (regrasp.tilts drop_heights)
                dropped_release=last is not None and last["place"]["drop_m"] > 0,
                # the plan began with a pivot on the table (regrasp.pivot_plan)
                pivoted=bool((result.get("plan") or {}).get("pivot")),
                # ... after a move within the part's type (regrasp.pivot_plan)
                moved_before_pivot=bool((result.get("plan") or {}).get("before_pivot")),
                # transits that found no checked way and went via HOME blind
                unchecked_transits=sum(e["outcome"]["unchecked_transits"] for e in executed),
                planned_steps=len(result["plan"]["steps"]) if result.get("plan") else None,
                timings=result["timings"])


def summarize(records: list[dict]) -> dict:
    counted = [r for r in records if r.get("success") is not None]
    done = [r for r in counted if r["success"]]
    return {"tasks": len(counted), "successes": len(done),
            "successes_ended_by_tip": sum(bool(r.get("ended_by_tip")) for r in done),
            "successes_by_tilted_release": sum(bool(r.get("tilted_release")) for r in done),
            "successes_by_dropped_release": sum(bool(r.get("dropped_release")) for r in done),
            "successes_with_pivot": sum(bool(r.get("pivoted")) for r in done),
            "successes_moved_before_pivot": sum(bool(r.get("moved_before_pivot"))
                                                for r in done),
            "unchecked_transits": sum(r.get("unchecked_transits", 0) for r in counted),
            "success_rate": round(len(done) / len(counted), 4) if counted else None,
            "mean_steps": round(float(np.mean([r["steps"] for r in done])), 3) if done else None,
            "mean_time_s": round(float(np.mean([r["time"] for r in counted])), 2)
            if counted else None,
            "failures": sorted({r["reason"] for r in counted if not r["success"]}),
            "by_category": category_counts(records)}


def category_counts(records: list[dict]) -> dict[str, dict[str, int]]:
    """Per category (a record without one counts under its object's name): ``tasks``
    (constrained tasks), ``successes`` and ``skips`` (parts whose every draw was solvable
    in one step), categories in the order they first appear."""
    counts: dict[str, dict[str, int]] = {}
    for record in records:
        row = counts.setdefault(record.get("category") or record.get("object", ""),
                                {"tasks": 0, "successes": 0, "skips": 0})
        if record.get("success") is None:
            row["skips"] += 1
        else:
            row["tasks"] += 1
            row["successes"] += bool(record["success"])
    return counts
