"""The HTML sections of a regrasp: the plan step by step, rendered from the plan data."""

from __future__ import annotations

import tempfile
from pathlib import Path

from stableplace.html_report import HtmlReport
from stableplace.report_sections import observation_section, timings_section


def write_regrasp_report(path: Path, obj, cloud, data: dict, states=None) -> Path:
    """The HTML report of one regrasp: observed cloud, the types planned with, the plan
    (and, given the execution's recorded ``states``, its animation: :func:`regrasp_section`)."""
    report = HtmlReport(f"stableplace regrasp: {obj.name}")
    with tempfile.TemporaryDirectory() as images:
        observation_section(report, cloud, Path(images), str(data.get("input")))
        report.section("Placement types planned with", "types").table(
            ["type", "score", "gravity direction (object frame)"],
            [[t["id"], f"{t['score']:.3f}", " ".join(f"{v:+.2f}" for v in t["down"])]
             for t in data.get("types", [])])
        regrasp_section(report, obj, data, Path(images), states)
        timings_section(report, data.get("timings", {}))
        return report.write(path)


def regrasp_section(report, obj, result: dict, images: Path, states=None) -> None:
    """The plan step by step: an overview of the robot at the start, a close-up at each
    pick and each place, the final pose and the outcome; with ``states``
    (:class:`~stableplace.regrasp.recording.RecordedState` of the execution, the part's
    pose in ``obj``'s mesh frame) an animation of the execution after the overview.
    ``images``: a folder for the pictures while the report is written."""
    from stableplace.geometry.pose import Pose
    from stableplace.regrasp.animation import write_animation
    from stableplace.regrasp.frames import FrameRenderer
    from stableplace.sim.robot import HOME, MAX_OPENING
    section = report.section("Regrasp plan", "regrasp")
    one = result.get("one_step") or {}
    section.paragraph(f"Goal: flip (type {result.get('goal_type')}). One pick-and-place: "
                      f"{'possible' if one.get('possible') else 'impossible'}"
                      f"{' — ' + one['reason'] if one.get('reason') else ''}.")
    steps = result.get("executed") or (result.get("plan") or {}).get("steps", [])
    robot = result.get("robot") or {}
    base = Pose.from_dict(robot["base"]["table"]) if "base" in robot else None
    with FrameRenderer(obj, base=base) as frames:
        initial = result.get("initial")
        if initial:
            section.figure(frames.render(initial["rotation"], initial["position"], HOME,
                                         MAX_OPENING, images / "initial.png", close=False),
                           f"initial placement, type {initial['type']}: the robot beside "
                           "the table")
        if states:
            animation = write_animation(obj, states, images / "execution.gif", base=base)
            section.figure(animation.path, f"the execution, {animation.seconds:.0f} s of "
                                           f"simulated time played {animation.speedup:g}× "
                                           "faster (close-up following the part)")
        for index, step in enumerate(steps, 1):
            for phase in ("pick", "place"):
                node = step[phase]
                width = step["grasp"].get("width", 0.0) if isinstance(step["grasp"], dict) else 0.0
                image = frames.render(node["object_rotation"], node["object_position"],
                                      node["joints"]["q_grasp"], width,
                                      images / f"step{index}_{phase}.png")
                above = f" {node['drop_m'] * 100:.1f} cm above the table" \
                    if node.get("drop_m") else ""
                tilted = f", let go leaned {node['tilt_deg']:.0f}°{above} to fall onto it" \
                    if phase == "place" and node.get("tilt_deg") else ""
                section.figure(image, f"step {index}: {phase} in type {node['type']}{tilted}")
        if "final" in result:
            final = result["final"]
            section.figure(frames.render(final["rotation"], final["position"], HOME,
                                         MAX_OPENING, images / "final.png"),
                           f"final pose, type {final['type']}, "
                           f"{final['angle_to_goal_deg']:.0f}° from the goal type")
    pivot = (result.get("plan") or {}).get("pivot")
    if pivot:
        outcome = result.get("pivot_outcome")
        section.paragraph(f"First a pivot on the table: {pivot['angle_deg']:.0f}° about "
                          f"{[round(v, 2) for v in pivot['axis']]}, loose grip "
                          f"{pivot['grip_force']:.2f} N"
                          + ("" if outcome is None else
                             f"; executed: {'ok' if outcome['ok'] else outcome['reason']}"))
    if result.get("plan") is None:
        section.paragraph(f"No plan: {result.get('reason')}", "bad")
    elif "success" in result:
        section.paragraph("Flip executed: " + ("success" if result["success"] else
                                               f"failed — {result['reason']}"),
                          "ok" if result["success"] else "bad")
