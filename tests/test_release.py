"""The release's relax (:meth:`Executor._relax_if_stalled`): fingers that stopped on a part
short of their opening are held where they stopped, lightly, instead of pressing on."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from stableplace.objects.rigid import RigidObject
from stableplace.regrasp.execute import ExecutionConfig, Executor
from stableplace.sim.robot import FINGER_JOINTS, MAX_OPENING, Scene

SIDE = 0.03                           # m, a cube the fingers close on
TOP_DOWN = np.diag([1.0, -1.0, -1.0])  # TCP approach axis (its z) pointing down


def finger_force(scene: Scene, body) -> float:
    """N: normal force of the fingers' contacts on the part."""
    return float(sum(point[9] for point in scene.client.getContactPoints(body.uid, scene.robot)
                     if point[4] in FINGER_JOINTS))


@pytest.fixture
def gripped():
    """A cube on the table between the Panda's fingers, gripped at the grip force."""
    with Scene() as scene:
        obj = RigidObject(name="cube", category="custom", mesh=trimesh.creation.box((SIDE,) * 3))
        body = scene.world.add_object(obj)
        scene.world.set_pose(body, np.eye(3), [0.0, 0.0, SIDE / 2])
        q = scene.solve_ik(TOP_DOWN, np.array([0.0, 0.0, SIDE / 2]), np.random.default_rng(0))
        assert q is not None
        scene.set_arm(q)
        scene.set_fingers(MAX_OPENING)
        executor = Executor(scene, body, scene, config=ExecutionConfig())
        executor._fingers(0.0, executor.config.grip_force)
        executor.wait(0.5)
        yield scene, body, executor


def test_fingers_jammed_on_a_part_are_relaxed_where_they_stopped(gripped):
    scene, body, executor = gripped
    gripping = finger_force(scene, body)
    stopped = scene.opening()
    # Squeezing the cube: the fingers stand at its width, pressing with about the grip force.
    assert abs(stopped - SIDE) < 0.003
    assert gripping > 0.5 * executor.config.grip_force
    executor._relax_if_stalled(MAX_OPENING)
    executor.wait(0.2)
    # Near where they stopped (not flung open: the part's contacts push them back out a
    # little, by 2.6 mm in all measured), pressing with no more than the relax force per
    # finger (two fingers, contact forces noisy by a fraction of a newton).
    assert stopped - 0.001 < scene.opening() < stopped + 0.005
    assert finger_force(scene, body) < 2 * executor.config.relax_force + 1.0
    assert finger_force(scene, body) < 0.2 * gripping


def test_open_fingers_are_left_alone(gripped):
    scene, body, executor = gripped
    executor._fingers(MAX_OPENING, executor.config.grip_force)
    executor.wait(0.5)
    assert finger_force(scene, body) == 0.0
    executor._relax_if_stalled(MAX_OPENING)
    executor.wait(0.2)
    assert scene.opening() > MAX_OPENING - 0.002
