"""The demo job: what ``make demo`` runs on the bundled default part."""

from __future__ import annotations

from pathlib import Path

from stableplace.dataset.build import Recipe, build_record
from stableplace.dataset.storage import object_path, summarize, write_json_atomic, write_object
from stableplace.render import render_placement


def _load(object_: str, seed: int):
    path = Path(object_)
    if path.suffix:
        from stableplace.objects.meshio import load_object
        return load_object(path)
    from stableplace.objects.catalog import make_part
    return make_part(object_, seed, "test")


def run_demo(out: Path, object_: str = "t_nut", seed: int = 0, drops: int = 1000) -> str:
    """Build the ground truth of one part, render each placement type, write a summary.

    Returns:
        A short human-readable summary.
    """
    out = Path(out)
    obj = _load(object_, seed)
    record = build_record(obj, Recipe(drops=drops, placements=50, observations=1, seed=seed))
    path = object_path(out, obj.name)
    write_object(path, record)
    summary = summarize(record, path)
    lines = [f"{obj.name}: {record.drop_count} drops, {record.type_count} placement types"]
    for t in summary["types"]:
        image = render_placement(obj, record.type_rotation(t["id"]), record.types["position"][t["id"]],
                                 out / f"type_{t['id']:02d}.png",
                                 title=f"type {t['id']}: {100 * t['frequency']:.1f} % of drops")
        t["image"] = image.name
        lines.append(f"  type {t['id']}: {100 * t['frequency']:5.1f} % of drops -> {image}")
    write_json_atomic(out / "summary.json", summary)
    lines.append(f"summary: {out / 'summary.json'}")
    return "\n".join(lines)
