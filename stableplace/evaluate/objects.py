"""Which objects an evaluation covers and their ground truth (drops, types, observations).

``--objects test`` means the catalog's unseen test split; a dataset folder (one written by
``stableplace dataset build``) is used as it is; mesh files and folders get their ground
truth built first, into the evaluation's own folder, with the same resumable builder.
"""

from __future__ import annotations

from pathlib import Path

from stableplace.dataset.build import Recipe, build_dataset, catalog_specs, object_specs
from stableplace.dataset.storage import MANIFEST, ObjectRecord, object_files, read_object
from stableplace.errors import StableplaceError
from stableplace.parallel import Executor

#: Ground truth of evaluated objects: the paper's 1000 drops, one observation (the initial
#: placement); no touching placements (only D's training needs them).
EVALUATION_RECIPE = Recipe(drops=1000, placements=0, observations=1, seed=0)


def ground_truth(objects: list[str], folder: Path, objects_per_category: int = 9,
                 recipe: Recipe = EVALUATION_RECIPE, executor: Executor = Executor(),
                 show_progress: bool = True) -> list[ObjectRecord]:
    """Records of the objects to evaluate, building what is missing into ``folder``.

    Args:
        objects: ``["test"]`` (catalog test split), one dataset folder, or object specs
            (:mod:`stableplace.objects.spec`): mesh/URDF files, category folders of meshes,
            ``category[:seed]`` catalog parts.
    """
    if objects == ["test"]:
        specs = catalog_specs("test", objects_per_category, None)
    elif len(objects) == 1 and (Path(objects[0]) / MANIFEST).is_file():
        records = [read_object(p) for p in object_files(Path(objects[0]))]
        records = [r for r in records if r.observation_count > 0]
        if not records:
            raise StableplaceError(f"{objects[0]}: no objects with an observation")
        return records
    else:
        from stableplace.objects.spec import resolve_objects
        specs = object_specs(resolve_objects(objects))
    build_dataset(folder, specs, recipe, executor, show_progress=show_progress)
    names = {s.name for s in specs}
    return [r for r in (read_object(p) for p in object_files(folder)) if r.obj.name in names]
