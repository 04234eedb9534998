"""The sections stableplace's HTML reports share (observation, placements, timings), built
on :mod:`stableplace.html_report`. Pictures go to a work folder first and are embedded, so
the report stays one file."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stableplace.geometry.pose import Pose
from stableplace.html_report import HtmlReport
from stableplace.render import render_cloud, render_placement


def observation_section(report: HtmlReport, cloud, images: Path, source: str) -> None:
    section = report.section("Observed point cloud", "observation")
    path = render_cloud(cloud.points, images / "observed.png",
                        title=f"{len(cloud)} points")
    section.paragraph(f"Input: {source}. The fused cloud of the simulated depth cameras "
                      "(world frame, coloured by height) is all the predictor sees.")
    section.figure(path, f"observed cloud, {len(cloud)} points")


def prediction_section(report: HtmlReport, prediction, images: Path, obj=None,
                       pose_in: Pose | None = None,
                       stable: list[bool] | None = None) -> None:
    """One picture per predicted type: its best placement, score and verification."""
    section = report.section("Predicted placement types", "placements")
    types = prediction.types()
    section.paragraph(f"{len(prediction.placements)} placements kept (score > threshold, on "
                      f"a stable pose of the cloud's hull, or a hull face D doubts that "
                      f"nothing else covers) in {len(types)} types; "
                      f"{len(prediction.rejected)} rejected.")
    verified = dict(zip(map(id, prediction.placements), stable)) if stable else {}
    rows = []
    for entry in types:
        members = [p for p in prediction.placements if p.type == entry["id"]]
        best = members[0]
        status = ""
        if verified:
            share = np.mean([verified[id(p)] for p in members])
            status = ("stable" if verified[id(best)] else "unstable") + \
                f" ({100 * share:.0f} % of the type verify)"
        caption = f"type {entry['id']}: score {best.score:.3f}, {len(members)} placements" + \
            (f", {status}" if status else "")
        image = images / f"type_{entry['id']:02d}.png"
        if obj is not None and pose_in is not None:
            placed = best.object_pose(pose_in)
            render_placement(obj, placed.rotation, placed.translation, image,
                             title=f"type {entry['id']}")
        else:
            render_cloud(_placed_cloud(best, prediction), image, title=f"type {entry['id']}")
        section.figure(image, caption)
        rows.append([entry["id"], len(members), f"{best.score:.3f}", status or "not verified"])
    section.table(["type", "placements", "best score", "verification"], rows)


def _placed_cloud(placement, prediction) -> np.ndarray:
    points = getattr(prediction, "input_points", None)
    if points is None:
        return np.zeros((1, 3))
    return (points - prediction.centroid) @ placement.rotation.T + placement.position


def timings_section(report: HtmlReport, timings: dict[str, float]) -> None:
    section = report.section("Timings", "timings")
    section.table(["step", "seconds"], [[k, f"{v:.2f}"] for k, v in timings.items()])
