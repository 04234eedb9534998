"""Recording an execution: the robot's and the part's state, sampled while the simulation runs.

The recorder only reads states (joint states, the part's base pose) from the world's
per-step observer (:attr:`stableplace.sim.world.World.on_step`); it never steps, resets or
changes anything, so an execution runs exactly as it would unrecorded. The states feed
:func:`stableplace.regrasp.animation.write_animation`; they are kept out of the plan JSON.

Frames: world (z up, table z = 0); the part's pose is that of the simulated body's mesh
frame (the frame of the ``obj`` it was loaded from) → world, which is what a renderer
loading the same ``obj`` needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stableplace.sim.robot import ARM_JOINTS, FINGER_JOINTS


@dataclass(frozen=True)
class RecordedState:
    """One sample: what a kinematic render of the scene needs."""

    time: float                   # s of simulated time since the recording began
    joints: np.ndarray            # (7,) arm joint angles, rad
    opening: float                # m between the finger pads
    object_rotation: np.ndarray   # (3, 3) mesh frame → world
    object_position: np.ndarray   # (3,) m, world


class ExecutionRecorder:
    """Samples a scene's state every ``interval`` s of simulated time.

    At most ``max_states`` are kept: when full, every other state is dropped and the
    interval doubles, so a long execution is still covered from start to end at a coarser
    rate (memory stays bounded, under 1 kB a state).
    """

    def __init__(self, interval: float = 0.1, max_states: int = 600):
        if interval <= 0 or max_states < 2:
            raise ValueError("interval must be positive and max_states at least 2")
        self.interval = float(interval)
        self.max_states = int(max_states)
        self.states: list[RecordedState] = []
        self._world = None
        self._offset = 0.0            # recording time at the world's sim time 0
        self._next = 0.0

    def attach(self, scene, body) -> None:
        """Start sampling ``scene`` (a :class:`~stableplace.sim.robot.Scene`) and its part
        ``body``: records the state now, then every ``interval`` s as the world steps.
        A second attach (another scene) continues the recording's clock."""
        self.detach()
        world = scene.world
        start = self.states[-1].time + self.interval if self.states else 0.0
        self._offset = start - world.sim_time
        self._world = world

        def observe(sim_time: float) -> None:
            now = sim_time + self._offset
            if now + 1e-9 >= self._next:
                self._sample(scene, body, now)

        self._sample(scene, body, start)
        world.on_step = observe

    def detach(self) -> None:
        """Stop sampling (the world is left without an observer)."""
        if self._world is not None:
            self._world.on_step = None
            self._world = None

    def _sample(self, scene, body, now: float) -> None:
        client = scene.client
        arm = client.getJointStates(scene.robot, ARM_JOINTS)
        fingers = client.getJointStates(scene.robot, FINGER_JOINTS)
        rotation, position = scene.world.pose(body)
        self.states.append(RecordedState(
            float(now), np.array([s[0] for s in arm]), float(sum(s[0] for s in fingers)),
            np.array(rotation, dtype=float), np.array(position, dtype=float)))
        if len(self.states) >= self.max_states:
            self.states = self.states[::2]
            self.interval *= 2.0
        self._next = self.states[-1].time + self.interval
