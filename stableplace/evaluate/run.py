"""One object through every method, and many objects, resumably, in worker processes.

Per object: start from one of its stored observations (a stable initial placement, chosen
with the object's seed), run the methods, re-simulate every selected placement (10° / 2 cm)
and score it with :mod:`.metrics`. Each finished object is written atomically to
``OUT/objects/<name>.json``; a rerun skips finished objects (and methods), so a killed
evaluation loses no finished work.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from stableplace.dataset.storage import ObjectRecord, safe_name
from stableplace.evaluate import metrics
from stableplace.evaluate.methods import MethodRunner, prediction_config
from stableplace.io import write_json_atomic
from stableplace.parallel import Executor, run_tasks
from stableplace.seeding import object_rng
from stableplace.threads import resolve_threads, use_threads

#: Labelled refined placements per object for the precision–recall curves of D and D_PN2
#: (the paper uses 2,000 over 99 objects).
PR_SAMPLES = 20


@dataclass(frozen=True)
class EvaluationConfig:
    methods: tuple[str, ...]
    select: int = 10          # placements selected per object and method
    noises: int = 1024
    seed: int = 0
    weights: str | None = None
    hull_proposals: int | None = None   # None: the pipeline's default (PredictConfig)


def evaluate_object(record: ObjectRecord, config: EvaluationConfig,
                    runner: MethodRunner | None = None, methods: list[str] | None = None) -> dict:
    """Accuracy, diversity, d_to and labelled placements of one object (JSON-able)."""
    from stableplace.sim.stability import check_placements
    methods = list(methods or config.methods)
    runner = runner or MethodRunner(methods, _weights(config), prediction_config(
        config.noises, config.seed, config.hull_proposals), config.select)
    rng = object_rng(config.seed, record.obj.name)
    index = int(rng.integers(record.observation_count))
    cloud, pose_in = record.observation(index)
    initial_type = int(record.observations["type"][index])
    type_down, type_owner = record.types["down"], record.types["down_type"]
    start = time.perf_counter()
    outputs = runner.run(cloud, pose_in, record.obj, rng, methods)
    predict_seconds = time.perf_counter() - start
    result = {"name": record.obj.name, "category": record.obj.category,
              "type_count": record.type_count, "initial_type": initial_type,
              "observation": index, "methods": {}, "d_to": {}}
    # What is simulated: every method's selection, then the precision–recall sample.
    checked = {method: output.selected for method, output in outputs.items()}
    if "ours" in outputs and "d_pn2" in outputs:
        ours, pn2 = outputs["ours"].extra["all"], outputs["d_pn2"].extra["all"]
        pick = rng.permutation(len(ours))[:PR_SAMPLES]
        checked["pr"] = [ours[i] for i in pick]
    poses = {method: [p.object_pose(pose_in) for p in placements]
             for method, placements in checked.items()}
    outcomes = iter(check_placements(record.obj, [p for ps in poses.values() for p in ps]))
    for method in checked:
        stable, types = [], []
        for pose in poses[method]:
            stable.append(bool(next(outcomes).stable))
            down = pose.rotation.T @ np.array([0.0, 0.0, -1.0])
            types.append(metrics.matched_types(down, type_down, type_owner)[0])
        if method == "pr":
            result["pr"] = {"stable": stable,
                            "d": [round(ours[i].score, 5) for i in pick],
                            "d_pn2": [round(pn2[i].score, 5) for i in pick]}
            continue
        output = outputs[method]
        found = [t for s, t in zip(stable, types) if s]
        result["methods"][method] = {
            "selected": len(stable), "stable": stable, "types": types,
            "scores": [round(p.score, 5) for p in output.selected],
            "accuracy": metrics.accuracy(stable),
            "diversity": metrics.diversity(found, initial_type, record.type_count),
            "candidates": output.extra.get("candidates")}
        if output.generated_down is not None and method in ("ours", "g_random", "g_cd",
                                                              "g_l2g"):
            result["d_to"][method] = np.round(
                metrics.d_to(output.generated_down, type_down), 5).tolist()
    result["seconds"] = {"predict": round(predict_seconds, 3),
                         "total": round(time.perf_counter() - start, 3)}
    return result


def _weights(config: EvaluationConfig) -> Path | None:
    return Path(config.weights) if config.weights else None


def result_path(out: Path, name: str) -> Path:
    return Path(out) / "objects" / f"{safe_name(name)}.json"


def _missing_methods(out: Path, name: str, methods: tuple[str, ...]) -> list[str]:
    path = result_path(out, name)
    if not path.is_file():
        return list(methods)
    done = json.loads(path.read_text())["methods"]
    return [m for m in methods if m not in done]


_WORKER: dict = {}


def _worker_init(config: EvaluationConfig, threads: int = 1) -> None:
    use_threads(threads)
    _WORKER["runner"] = MethodRunner(list(config.methods), _weights(config),
                                     prediction_config(config.noises, config.seed,
                                                       config.hull_proposals),
                                     config.select)


def _evaluate_in_worker(record: ObjectRecord, config: EvaluationConfig,
                       methods: list[str]) -> dict:
    return evaluate_object(record, config, _WORKER.get("runner"), methods)


def _save_result(out: Path, result: dict) -> None:
    path = result_path(out, result["name"])
    if path.is_file():      # methods added to an earlier run: keep the finished ones
        old = json.loads(path.read_text())
        old["methods"].update(result["methods"])
        old["d_to"].update(result["d_to"])
        old.setdefault("pr", result.get("pr"))
        result = old
    write_json_atomic(path, result)


def evaluate_objects(records: list[ObjectRecord], config: EvaluationConfig, out: Path,
                     executor: Executor = Executor(), show_progress: bool = True,
                     threads: int = 1) -> list[dict]:
    """Evaluate every record not yet finished in ``out``; return all per-object results.

    Workers (:mod:`stableplace.parallel`) predict and simulate; this process writes each
    object's result file atomically as it arrives. ``threads``: torch's threads in each
    worker (0: the free cores shared among the workers, :func:`stableplace.threads.
    resolve_threads`; one for Ray tasks, which ask for one CPU each).
    """
    threads = (1 if executor.kind == "ray" and threads == 0
               else resolve_threads(threads, executor.workers))
    out = Path(out)
    (out / "objects").mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "config.json", asdict(config))
    todo = [(r, config, m) for r in records
            if (m := _missing_methods(out, r.obj.name, config.methods))]
    bar = tqdm(total=len(records), initial=len(records) - len(todo), unit="object",
               desc="evaluate", disable=not show_progress)
    try:
        for result in run_tasks(_evaluate_in_worker, todo, executor,
                                initializer=_worker_init, initargs=(config, threads)):
            _save_result(out, result)
            bar.update(1)
    finally:
        bar.close()
    return [json.loads(result_path(out, r.obj.name).read_text()) for r in records]
