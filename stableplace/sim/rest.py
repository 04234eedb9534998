"""Rest detection in simulated time."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from stableplace.sim.world import Body, World


@dataclass(frozen=True)
class RestConfig:
    """When a simulated object counts as at rest.

    Over the last ``hold_time`` seconds the object's mean speeds must stay below both
    thresholds and its pose must have moved less than threshold × ``hold_time``. Averages
    over a window rather than instantaneous speeds, because a part standing on a finely
    tessellated face shows solver spikes of a few cm/s that never die out but move it by
    nothing. Rest is only accepted after ``min_time``; the paper's drops run at least
    10 s, which the windowed test makes unnecessary (docs/dataset.md).

    A body also rests when its pose stays put: over the last ``still_time`` seconds no
    sample lies farther than ``still_distance`` / ``still_angle`` from the latest. The
    speed test alone missed it on polygonal bodies of revolution: a lying test rivet sat
    within 0.2° of one pose for 3.5 s while the solver reported a steady 0.13–0.28 rad/s,
    and the 8 s ran out ("not settled", so unstable; docs/dataset.md, "Rest detection").
    """

    linear_threshold: float = 0.005   # m/s
    angular_threshold: float = 0.05   # rad/s
    hold_time: float = 0.25           # s
    min_time: float = 0.5             # s
    max_time: float = 8.0             # s
    check_every: int = 4              # steps between checks
    still_time: float = 1.0           # s
    still_distance: float = 5e-4      # m
    still_angle: float = 0.0087       # rad (0.5°)


def settle(world: World, body: Body, rest: RestConfig, on_step=None) -> tuple[bool, float]:
    """Step ``world`` until ``body`` rests or ``rest.max_time`` passes.

    Args:
        on_step: optional callback ``f(world, body)`` called after every checked block of
            steps (drops use it to remember the last airborne pose).

    Returns:
        (settled, simulated seconds).
    """
    start = world.sim_time
    window: deque = deque()
    span = max(rest.hold_time, rest.still_time)
    slack = 2 * rest.check_every * world.physics.timestep
    while world.sim_time - start < rest.max_time:
        world.step(rest.check_every)
        if on_step is not None:
            on_step(world, body)
        now = world.sim_time - start
        com_position, com_quat = world.com_state(body)
        window.append((now, *world.speed(body), com_position, com_quat))
        while window and now - window[0][0] > span + 1e-9:
            window.popleft()
        if now < rest.min_time:
            continue
        recent = [sample for sample in window if now - sample[0] <= rest.hold_time + 1e-9]
        if now - recent[0][0] >= rest.hold_time - slack and _calm(recent, rest):
            return True, now
        if now - window[0][0] >= rest.still_time - slack and _still(window, rest):
            return True, now
    return False, world.sim_time - start


def _calm(window, rest: RestConfig) -> bool:
    linear = np.mean([sample[1] for sample in window])
    angular = np.mean([sample[2] for sample in window])
    if linear >= rest.linear_threshold or angular >= rest.angular_threshold:
        return False
    first, last = window[0], window[-1]
    moved = np.linalg.norm(np.subtract(last[3], first[3]))
    # Angle between two unit quaternions: 2·acos|q1·q2|.
    turned = 2.0 * np.arccos(min(1.0, abs(float(np.dot(last[4], first[4])))))
    return (moved < rest.linear_threshold * rest.hold_time
            and turned < rest.angular_threshold * rest.hold_time)


def _still(window, rest: RestConfig) -> bool:
    """Whether every pose of the window lies near the latest one (speeds not consulted)."""
    positions = np.array([sample[3] for sample in window])
    quats = np.array([sample[4] for sample in window])
    if np.max(np.linalg.norm(positions - positions[-1], axis=1)) >= rest.still_distance:
        return False
    # Angle between unit quaternions: 2·acos|q1·q2|.
    turned = 2.0 * np.arccos(np.minimum(1.0, np.abs(quats @ quats[-1])))
    return bool(np.max(turned) < rest.still_angle)
