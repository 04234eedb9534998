"""The animation of a recorded execution: an animated GIF of the part and the hand.

Any primitive that runs in a simulated :class:`~stableplace.sim.robot.Scene` (the
pick-and-place steps of :mod:`stableplace.regrasp.execute`, or another) is animated the same
way: record it with an :class:`~stableplace.regrasp.recording.ExecutionRecorder`, then
:func:`write_animation` renders the states kinematically (:class:`~stableplace.regrasp.
frames.FrameRenderer`) with a close-up camera that follows the part and turns smoothly to
look across the hand while the hand is at the part (:mod:`stableplace.regrasp.frames`).

Cost: TinyRenderer draws a 320×240 frame of the robot in ~50 ms of CPU time; at most
``max_frames`` (default 60) are drawn, so an animation costs a few seconds, and they are
written with one shared 64-colour palette (a few hundred kB for a two-step T-nut flip).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from stableplace.geometry.rotations import geodesic_distance
from stableplace.regrasp.frames import (
    HAND_SIZE,
    FrameRenderer,
    aimed_camera,
    away_from_base,
    hand_direction,
)

#: s: the camera follows the part's centre averaged over this much time either side.
_FOLLOW_S = 0.5
#: s: its view direction is averaged over this much time either side.
_TURN_S = 1.0
#: The animation's region is this many times the part (or the hand, if larger): the
#: fingers are in the picture as they approach.
_REGION_SCALE = 1.5


@dataclass(frozen=True)
class Animation:
    """What :func:`write_animation` wrote."""

    path: Path
    frames: int                   # states drawn (identical successive frames are merged)
    seconds: float                # s of simulated time from the first to the last
    speedup: float                # simulated seconds per second of playback


def write_animation(obj, states, path: Path, base=None, size: tuple[int, int] = (320, 240),
                    max_frames: int = 60, speedup: float = 3.0) -> Animation:
    """Write an animated GIF of recorded states to ``path`` (atomically).

    Args:
        obj: the part as it was simulated (its mesh is drawn).
        states: :class:`~stableplace.regrasp.recording.RecordedState` in time order, at
            least one; the part's pose is its mesh frame → world.
        base: the robot base pose (``panda_link0`` → world) it was recorded with; None:
            the default one.
        size: (width, height) of the frames, pixels.
        max_frames: at most this many states are drawn, the first and the last among
            them, chosen evenly along the motion (:func:`pick_states`): a pause gets few
            frames, a grasp or a fall many.
        speedup: the playback runs this many times faster than the simulation (every
            frame is shown for its time to the next one over ``speedup``; the last one
            for a second).

    Returns:
        What was written (:class:`Animation`).
    """
    states = list(states)
    if not states:
        raise ValueError("no recorded states to animate")
    if max_frames < 2 or speedup <= 0:
        raise ValueError("max_frames must be at least 2 and speedup positive")
    chosen = [states[i] for i in pick_states(states, max_frames)]
    width, height = size
    with FrameRenderer(obj, width, height, base=base) as frames:
        images = []
        for state, camera in zip(chosen, _cameras(frames, chosen)):
            frames.set_state(state.object_rotation, state.object_position, state.joints,
                             state.opening)
            images.append(frames.image(camera)[0])
    times = np.array([state.time for state in chosen])
    # Browsers show GIF frames shorter than 20 ms for 100 ms.
    durations = [max(20, int(round(1000.0 * gap / speedup))) for gap in np.diff(times)]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _write_gif(images, path, durations + [1000])
    return Animation(path, len(chosen), float(times[-1] - times[0]), float(speedup))


def pick_states(states, count: int) -> np.ndarray:
    """Indices (sorted, unique, the first and the last included) of at most ``count``
    states, evenly spaced along the motion: between two successive states the robot and
    the part move by the largest joint change (rad) + the part's displacement (in units
    of 5 cm) + its turn (rad) + the change of the finger opening (in units of 4 cm), and
    every interval counts at least a fifth of the mean motion, so pauses are shown too."""
    if len(states) <= count:
        return np.arange(len(states))
    joints = np.array([s.joints for s in states])
    positions = np.array([s.object_position for s in states])
    rotations = np.array([s.object_rotation for s in states])
    openings = np.array([s.opening for s in states])
    turns = geodesic_distance(rotations[:-1], rotations[1:])
    motion = (np.abs(np.diff(joints, axis=0)).max(axis=1)
              + np.linalg.norm(np.diff(positions, axis=0), axis=1) / 0.05 + turns
              + np.abs(np.diff(openings)) / 0.04)
    motion = np.maximum(motion, 0.2 * motion.mean())
    progress = np.concatenate([[0.0], np.cumsum(motion)])
    levels = np.linspace(0.0, progress[-1], count)
    picked = np.searchsorted(progress, levels).clip(0, len(states) - 1)
    picked[-1] = len(states) - 1
    return np.unique(picked)


def _cameras(frames: FrameRenderer, states) -> list:
    """A close-up per state that follows the part: aimed at its centre averaged over
    ±``_FOLLOW_S`` of simulated time (a steady camera, not one that shakes with every
    swing), the region large enough for the part and the fingers around it, the view
    turning smoothly (averaged over ±``_TURN_S``) towards :func:`~stableplace.regrasp.
    frames.hand_direction` while the hand is at the part, else from the side away from
    the base."""
    base = frames.scene.base_position
    centres, directions, defaults = [], [], []
    for state in states:
        frames.set_state(state.object_rotation, state.object_position, state.joints,
                         state.opening)
        centre = frames.part_centre()
        tcp_rotation, _ = frames.scene.tcp_pose()
        default = away_from_base(centre, base)
        directions.append(hand_direction(tcp_rotation, centre, base)
                          if frames.hand_at_part() else default)
        centres.append(centre)
        defaults.append(default)
    centres, directions = np.asarray(centres), np.asarray(directions)
    times = np.array([state.time for state in states])
    region = _REGION_SCALE * max(frames.part_size, HAND_SIZE)
    cameras = []
    for time, default in zip(times, defaults):
        follow = np.abs(times - time) <= _FOLLOW_S
        turn = np.abs(times - time) <= _TURN_S
        # The default direction weighs in: hand directions of opposite signs (the hand
        # turned past the side view) must not cancel out.
        direction = directions[turn].mean(axis=0) + 0.3 * default
        cameras.append(aimed_camera(centres[follow].mean(axis=0), region, direction))
    return cameras


def _write_gif(images: list[np.ndarray], path: Path, durations: list[int]) -> None:
    """One 64-colour palette for all frames (from a sample of them), no dithering: the
    static table and robot then stay identical from frame to frame, and Pillow writes
    only each frame's changed rectangle."""
    sample = images[:: max(1, len(images) // 8)]
    palette = Image.fromarray(np.concatenate(sample, axis=0)).quantize(
        64, method=Image.Quantize.MEDIANCUT)
    frames = [Image.fromarray(image).quantize(palette=palette, dither=Image.Dither.NONE)
              for image in images]
    tmp = path.with_name(path.name + ".part")
    frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:],
                   duration=durations, loop=0, optimize=False)
    tmp.replace(path)
